"""Drive straight on the detailed robot: the same run with and without the synchronisation layer.

:func:`sync_gain` turns the command line's ``--sync GAIN|auto`` into the layer's ``kp``:
``auto`` is :func:`ev3drive.design.sync.design_sync`'s rule for the run's feedback law over the
handout's default box (:data:`~ev3drive.model.params.LAB_MODEL_BOX`), at the run's Ts and
delay. :func:`sync_comparison` runs a configuration twice on the detailed robot, without the
layer and with it, and measures the path error of each: the largest lateral deviation of the
robot's path from the straight line it starts on (``max |y|``; the robot starts at the origin
heading along x), in mm, and the final heading. The built-in robot's motors are a few per cent
apart (left ``Ke`` 0.476 V s/rad and ``R`` 5.6 ohm, right 0.465 and 5.4), so even without the
SW5 pushes the wheels drift apart; with the pushes one wheel is held back and the robot turns.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.errors import ParameterError
from ev3drive.sim.config import SimConfig
from ev3drive.sim.results import SimResult
from ev3drive.sim.run import simulate

__all__ = ["SyncComparison", "path_error_mm", "sync_gain", "sync_comparison"]


def path_error_mm(result: SimResult) -> float:
    """Largest lateral deviation ``max |y|`` of a run's path, mm (``inf`` if it diverged)."""
    y = np.asarray(result.y_m, dtype=float)
    if not np.all(np.isfinite(y)):
        return math.inf
    return 1e3 * float(np.max(np.abs(y)))


def sync_gain(text: str | float, config: SimConfig, option: str = "--sync"
              ) -> tuple[float, Any]:
    """``kp`` of ``--sync GAIN|auto`` for ``config``'s feedback law.

    Returns
    -------
    kp : float
        %/deg on the wheels' error difference.
    design : SyncDesign or None
        For ``auto``: the rule's design (its stability headroom and the linear straight run's
        path error without and with the layer, motors 5 % apart), else None.

    Raises
    ------
    ParameterError
        Naming ``option`` for a value that is neither ``auto`` nor a finite number >= 0, or a
        run without feedback on both wheels.
    """
    if config.mode != "closed-loop" or any(c.input != "error" for c in config.controllers()):
        raise ParameterError(option, text, "the synchronisation layer acts on the wheels' "
                             "errors: it needs --mode closed-loop (feedback on both wheels)")
    if isinstance(text, str) and text.strip().lower() == "auto":
        from ev3drive.design.sync import design_sync
        from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs

        specs = FeedbackSpecs(ts_s=config.lab.ts_s, delay_samples=config.delay_samples)
        d = design_sync(config.controllers()[0], LAB_MODEL_BOX, specs)
        return float(d.kp), d
    try:
        kp = float(text)
    except (TypeError, ValueError):
        raise ParameterError(option, text, "must be a gain in %/deg (>= 0) or 'auto'"
                             ) from None
    if not math.isfinite(kp) or kp < 0:
        raise ParameterError(option, text, "must be a gain in %/deg (>= 0) or 'auto'")
    return kp, None


@dataclass(frozen=True)
class SyncComparison:
    """One configuration run without and with the synchronisation layer.

    Attributes
    ----------
    without, with_sync : SimResult
        The two runs (identical but for ``sync_kp`` / ``sync_ki``).
    kp, ki : float
        The layer's gains in the second run.
    """

    without: SimResult
    with_sync: SimResult
    kp: float
    ki: float

    @property
    def path_error_mm(self) -> tuple[float, float]:
        """``max |y|`` without and with the layer, mm."""
        return path_error_mm(self.without), path_error_mm(self.with_sync)

    @property
    def final_heading_deg(self) -> tuple[float, float]:
        """Heading at the end of each run, deg."""
        return float(self.without.heading_deg[-1]), float(self.with_sync.heading_deg[-1])

    @property
    def max_angle_difference_deg(self) -> tuple[float, float]:
        """Largest ``|theta_L - theta_R|`` of each run, deg."""
        return tuple(float(np.max(np.abs(r.angle_deg[:, 0] - r.angle_deg[:, 1])))
                     for r in (self.without, self.with_sync))  # type: ignore[return-value]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict of the comparison's numbers."""
        pe, hd, ad = self.path_error_mm, self.final_heading_deg, self.max_angle_difference_deg
        return {"kp": self.kp, "ki": self.ki,
                "path_error_mm": {"without": pe[0], "with": pe[1]},
                "final_heading_deg": {"without": hd[0], "with": hd[1]},
                "max_angle_difference_deg": {"without": ad[0], "with": ad[1]},
                "disturbance": self.without.config.disturbance}


def sync_comparison(config: SimConfig, kp: float, ki: float = 0.0) -> SyncComparison:
    """Run ``config`` without the layer and with ``kp``/``ki`` (the second run is returned as
    ``with_sync``; ``config``'s own sync gains are replaced in both)."""
    without = simulate(dataclasses.replace(config, sync_kp=0.0, sync_ki=0.0))
    with_sync = simulate(dataclasses.replace(config, sync_kp=float(kp), sync_ki=float(ki)))
    return SyncComparison(without, with_sync, float(kp), float(ki))
