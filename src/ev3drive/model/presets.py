"""Named robots with the source of every number: ``lab`` (today's) and ``bench``.

``lab``
    The built-in :class:`~ev3drive.model.params.RobotParams`: it reproduces the lab's
    protected model (Km0 6.95, Tm0 0.095 s; ``shared/reference.md`` section 2) and the
    published Large Motor figures. Every issue-17 effect is off, so its runs are those of the
    engine before them (``tests/test_physics_presets.py`` holds the traces).
``bench``
    The motors of the public bench logs of free EV3 Large Motors (issue 17's table: ev3dev
    step tests at every percent, step sequences, sine commands; Pybricks' motor model):
    mechanical time constant 0.05-0.08 s, breakaway command 6-7 %, speed per percent at 10 %
    0.69-0.73 of that at 100 %, forward/reverse asymmetry 2-6.5 %. The changes from ``lab``
    and the figure each one sets (measured by :func:`ev3drive.ident.bench.bench_figures`,
    ``benchmarks/bench_presets.py``):

    * ``inertia_kg_m2`` 1.6e-3 / 1.55e-3 (lab 2.5e-3 / 2.4e-3): the time constant,
      ``J / (b + eta Ke^2 / R)``;
    * ``coulomb_n_m`` 0.030 / 0.031 (lab 0.018 / 0.016): the running dead zone of about 3 %
      (half the breakaway, issue 17), and with it the low-command gain ratio;
    * ``static_friction_n_m`` 0.040 / 0.040 (lab 0: off): the breakaway command;
    * ``reverse_gain`` 0.96 / 0.975 (lab 1): the asymmetry.

    Battery, firmware, body and the other motor constants are the lab's.
"""

from __future__ import annotations

import dataclasses

from ev3drive.errors import ParameterError
from ev3drive.model.params import RobotParams

__all__ = ["PRESETS", "PROVENANCE", "preset"]


def _bench() -> RobotParams:
    lab = RobotParams()
    return dataclasses.replace(
        lab,
        left=dataclasses.replace(lab.left, inertia_kg_m2=1.6e-3, coulomb_n_m=0.030,
                                 static_friction_n_m=0.040, reverse_gain=0.96),
        right=dataclasses.replace(lab.right, inertia_kg_m2=1.55e-3, coulomb_n_m=0.031,
                                  static_friction_n_m=0.040, reverse_gain=0.975))


#: The preset names, each with the function that builds it.
PRESETS = {"lab": RobotParams, "bench": _bench}

#: Where each preset's numbers come from (shown by the CLI, written into sidecars).
PROVENANCE: dict[str, str] = {
    "lab": "the built-in robot: the lab's protected model (Km0 6.95, Tm0 0.095 s) and the "
           "published EV3 Large Motor figures (shared/reference.md section 2); issue-17 "
           "effects off",
    "bench": "public bench logs of free EV3 Large Motors (issue 17): time constant "
             "0.05-0.08 s, breakaway 6-7 %, gain at 10 % over 100 % 0.69-0.73, asymmetry "
             "2-6.5 %; inertia, Coulomb and static friction and reverse gain set to them "
             "(model/presets.py)",
}


def preset(name: str) -> RobotParams:
    """Return the robot of preset ``name`` (``lab`` or ``bench``).

    Raises
    ------
    ParameterError
        For an unknown name, listing the known ones.
    """
    try:
        return PRESETS[name]()
    except KeyError:
        raise ParameterError("robot.preset", name,
                             f"unknown preset (known: {', '.join(PRESETS)})") from None
