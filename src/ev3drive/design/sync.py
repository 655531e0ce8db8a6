"""Drive straight: cross-coupled control of the wheels' error difference.

Each wheel's feedback follows its own reference; a push on one wheel or motors a few per cent
apart leave the two angles unequal for a while, and the robot turns. The synchronisation layer
adds ``v = kp e_d + ki Ts sum(e_d)`` with ``e_d = e_L - e_R`` to the left command and takes it
from the right (:mod:`ev3drive.sim.engine`, ``SimConfig.sync_kp`` / ``sync_ki``), so the
difference mode sees the controller ``C + 2 C_s`` while the common mode (the forward motion)
is untouched when the motors are equal. Under a timing model (:mod:`ev3drive.sim.timing`) the
engine's running integral sums ``e_d`` times the actual interval since the last sample, as a
program on the brick that reads its clock does, rather than the nominal Ts (the design below
stays at the nominal Ts). With pushes and loop passes of 8 +/- 2 ms (the program then runs every
second or third sample) the RMS heading error over 10 s is 0.3656-0.3885 deg, against 0.3638 at
fixed Ts (``tests/test_timing.py``, seeds 0-9).

:func:`design_sync` places ``kp`` by the rule: the difference loop ``C + 2 kp`` keeps the
stability headroom over the box of at least ``stability_headroom``, and ``kp`` is the largest
such gain up to ``kp_max_factor`` times the feedback's own gain; ``ki`` is 0 by default (the
type-1 wheel loops already return the difference to 0 after a push). :func:`certify_sync`
certifies the difference loop over the box (stability) and measures the straight-run path error
with and without the layer on the linear two-wheel loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.design.certify import certify_box
from ev3drive.design.kc_check import box_points
from ev3drive.display import Item, Summary, num
from ev3drive.errors import check_positive
from ev3drive.model._roots import brentq
from ev3drive.model.controllers import DiscreteController
from ev3drive.model.loop import SampledLoop
from ev3drive.model.params import FeedbackSpecs, ModelRanges

__all__ = ["SyncDesign", "difference_controller", "design_sync", "certify_sync"]


@dataclass(frozen=True, repr=False)
class SyncDesign(Summary):
    """The synchronisation gains and what they do over the box.

    Attributes
    ----------
    kp : float
        %/deg on the error difference.
    ki : float
        %/(deg s) on its running integral.
    stability_headroom : float
        Smallest stability headroom of the difference loop ``C + 2 C_s`` over the box.
    path_error_mm : tuple of float
        Worst straight-run path error over the box without and with the layer, mm.
    mismatch : float
        The straight run's Km difference between the wheels.
    """

    kp: float
    ki: float
    stability_headroom: float
    path_error_mm: tuple[float, float]
    mismatch: float

    def _summary_items(self) -> list[Item]:
        return [Item("kp", f"{num(self.kp, 4)} %/deg"),
                Item("ki", f"{num(self.ki, 4)} %/(deg s)"),
                Item("difference-loop stability headroom",
                     f"{num(100 * self.stability_headroom)} %"),
                Item("path error", f"{num(self.path_error_mm[0])} -> "
                                   f"{num(self.path_error_mm[1])} mm")]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {"kp": self.kp, "ki": self.ki, "stability_headroom": self.stability_headroom,
                "path_error_mm_without": self.path_error_mm[0],
                "path_error_mm_with": self.path_error_mm[1], "mismatch": self.mismatch}


def difference_controller(controller: DiscreteController, kp: float, ki: float, ts_s: float
                          ) -> DiscreteController:
    """``C + 2 C_s`` on the error: the law the difference mode ``e_L - e_R`` sees.

    ``C_s = kp + ki Ts / (1 - z^-1)`` (the engine's running sum includes the current sample);
    the feedforward does not act on the difference (both wheels get the same reference).
    """
    n, d = np.asarray(controller.num, float), np.asarray(controller.den, float)
    if ki:
        ns, ds = np.array([kp + ki * ts_s, -kp]), np.array([1.0, -1.0])
    else:
        ns, ds = np.array([kp]), np.array([1.0])
    num = np.polyadd(np.convolve(n, ds)[::-1], 2.0 * np.convolve(ns, d)[::-1])[::-1]
    den = np.convolve(d, ds)
    m = max(num.size, den.size)
    num = np.concatenate([num, np.zeros(m - num.size)])
    return DiscreteController(tuple(num.tolist()), tuple(np.concatenate(
        [den, np.zeros(m - den.size)]).tolist()), "error")


def _diff_headroom(controller: DiscreteController, kp: float, ki: float, ranges: ModelRanges,
                   specs: FeedbackSpecs) -> float:
    c = difference_controller(controller, kp, ki, specs.ts_s)
    worst = math.inf
    for _, km, tm in box_points(ranges, 3):
        loop = SampledLoop(c, km, tm, specs.ts_s, specs.delay_samples)
        g = loop.gain_limit
        worst = min(worst, (1.0 - 1.0 / g) if loop.stable and g > 0 else -math.inf)
    return worst


def certify_sync(controller: DiscreteController, kp: float, ki: float, ranges: ModelRanges,
                 specs: FeedbackSpecs, *, mismatch: float = 0.05) -> SyncDesign:
    """The difference loop's stability headroom and the path error without and with the layer."""
    check_positive("kp", kp, allow_zero=True)
    check_positive("ki", ki, allow_zero=True)
    h = _diff_headroom(controller, kp, ki, ranges, specs)
    without = certify_box(controller, ranges, specs, n=2, refine=False, mismatch=mismatch)
    with_ = certify_box(controller, ranges, specs, n=2, refine=False, mismatch=mismatch,
                        sync=(kp, ki))
    return SyncDesign(float(kp), float(ki), h, (without.worst_metric("path_error_mm")[0],
                                                 with_.worst_metric("path_error_mm")[0]),
                      float(mismatch))


def design_sync(controller: DiscreteController, ranges: ModelRanges, specs: FeedbackSpecs, *,
                stability_headroom: float = 0.3, kp_max_factor: float = 1.0, ki: float = 0.0,
                mismatch: float = 0.05) -> SyncDesign:
    """The rule of the module docstring: the largest ``kp`` keeping the difference loop's
    stability headroom at ``stability_headroom``, capped at ``kp_max_factor`` x the
    controller's ``num[0]`` (its gain on the current error)."""
    cap = kp_max_factor * abs(controller.num[0])

    def gap(kp: float) -> float:
        return _diff_headroom(controller, kp, ki, ranges, specs) - stability_headroom

    if gap(0.0) < 0:
        kp = 0.0
    elif gap(cap) >= 0:
        kp = cap
    else:
        kp = float(brentq(gap, 0.0, cap, xtol=1e-6))
    return certify_sync(controller, kp, ki, ranges, specs, mismatch=mismatch)
