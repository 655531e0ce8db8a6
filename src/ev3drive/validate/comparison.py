"""The comparison of controller families with their detailed robots: one call for it all.

:func:`compare_designs` runs the box comparison
(:func:`ev3drive.design.comparison.compare_families`) and then, for every design at every
timing, the nominal detailed robot and, unless ``robots`` is 0, that many sampled robots
(:func:`detailed_check`). The verdict is the :class:`~ev3drive.design.comparison.Comparison`'s
headline, which quotes the detailed robots of each winner.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

from ev3drive.design.comparison import Comparison, compare_families
from ev3drive.design.families import FamilyDesign
from ev3drive.model.params import FeedbackSpecs, LabParams, ModelRanges, RobotParams

__all__ = ["compare_designs", "detailed_check"]


def detailed_check(design: FamilyDesign, specs: FeedbackSpecs, robots: int,
                   preset: str | None = None, robot: RobotParams | None = None
                   ) -> dict[str, Any]:
    """The design on the detailed robot under ``specs``' timing.

    Parameters
    ----------
    design : FamilyDesign
        Rediscretised at ``specs.ts_s``.
    specs : FeedbackSpecs
        The timing, the reference speed and frequency.
    robots : int
        Sampled robots to run as well (0: the nominal one only).
    preset : str, optional
        The preset whose population the sampled robots come from (the lab's by default).
    robot : RobotParams, optional
        The nominal robot (default: the preset's).

    Returns
    -------
    dict
        ``nominal_passed`` and ``nominal`` (the checks); with ``robots``, ``robots`` and
        ``robots_failed``.
    """
    from ev3drive.model.presets import preset as named_robot
    from ev3drive.validate.population import robustness_population
    from ev3drive.validate.verify import verify_controller, verify_robustness

    robot = robot if robot is not None else named_robot(preset or "lab")
    # the lab's sampled robots are sample_robots' own; another preset's come from its
    # population (bench: the motor speed spread)
    pop = robustness_population(preset)

    lab = dataclasses.replace(LabParams(), ts_s=specs.ts_s,
                              sq_wave_freq_hz=specs.sq_wave_freq_hz,
                              thdot_ref_deg_s=specs.speed_deg_s)
    c = design.at_ts(specs.ts_s).controller()
    v = verify_controller("closed-loop", robot=robot, lab=lab, controller=c,
                          delay_samples=specs.delay_samples)
    out: dict[str, Any] = {"nominal_passed": v.passed,
                           "nominal": [ch.to_dict() for ch in v.checks]}
    if robots:
        r = verify_robustness("closed-loop", n_robots=robots, seed=0, robot=robot, lab=lab,
                              controller=c, delay_samples=specs.delay_samples,
                              population=pop)
        out |= {"robots": len(r.variants), "robots_failed": r.n_failed}
    return out


def compare_designs(
    ranges: ModelRanges, timings: Sequence[FeedbackSpecs], families: Sequence[str], *,
    metric: str = "tracking_rms", min_headroom: float = 0.05, max_evals: int = 120,
    robots: int = 200, preset: str | None = None, robot: RobotParams | None = None,
    progress: Callable[[str], None] | None = None,
) -> Comparison:
    """The families side by side: box certificates, detailed robots and the headline.

    Parameters
    ----------
    ranges, timings, families, metric, min_headroom, max_evals, progress
        As :func:`ev3drive.design.comparison.compare_families` (``timings`` usually
        :func:`~ev3drive.design.comparison.comparison_timings`).
    robots, preset, robot
        As :func:`detailed_check`, for every design at every timing.

    Returns
    -------
    Comparison
        Every row with its ``detailed`` results.
    """
    cmp = compare_families(ranges, timings, families, metric=metric,
                           min_headroom=min_headroom, max_evals=max_evals, progress=progress)
    rows = tuple(dataclasses.replace(r, detailed=tuple(
        detailed_check(d, sp, robots, preset, robot)
        for d, sp in zip(r.designs, cmp.timings, strict=True))) for r in cmp.rows)
    return dataclasses.replace(cmp, rows=rows)
