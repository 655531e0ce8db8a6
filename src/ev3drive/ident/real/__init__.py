"""Real EV3 logs: per-direction Km, Tm, dead zone and dead time, and what the data cannot support.

:func:`analyse_log` takes any informative test (square waves, single steps, step sequences with
braked or coasting pauses, sines, chirps, PRBS) and fits, per wheel, a Hammerstein model: a
static dead zone per direction followed by the handout's linear block,

.. math::

    u_e = \\begin{cases} K_m^+ (u - u_0^+) & u > u_0^+ \\\\ K_m^- (u + u_0^-) & u < -u_0^- \\\\
    0 & \\text{otherwise} \\end{cases}, \\qquad
    \\theta(s) = \\frac{e^{-s T_d}}{s (T_m s + 1)} u_e(s),

so ``Km+``/``Km-`` are the gains per direction in deg/(s %), ``u0+``/``u0-`` the running dead
zone per direction in % (|command|; negative when the firmware's duty offset outweighs
friction), ``Tm`` the time constant and ``Td`` the dead time. For fixed ``Tm``, ``Td`` and dead
zones the angle is linear in the gains and the encoder offsets, so a grid with those profiled out
starts a bounded least-squares refinement; intervals are 95 % Student t with Newey-West standard
errors (as :mod:`ev3drive.ident.fit`).

A dead zone is fitted only in a direction with command levels that differ (a single level cannot
separate ``Km`` from ``u0``: ``Km (u - u0)`` is one number). Each constant-command segment of at
least :data:`MIN_SEGMENT_S` is also fitted on its own (``Km``, ``Tm``, with the dead time of the
whole fit), and the **breakaway** command (what starts the wheel from rest) is bracketed by the
data: the smallest |command| that started it from rest, and the largest |command| held without a
start.

Whatever the data cannot support is a :class:`Flag`, with its numbers: a parameter at a fitter
bound (named with the bound, never as a value with an interval), an interval that includes zero
(or cannot be computed), a stuck encoder while the speed column moves (that segment is left out
of the fit, with a fresh encoder offset after it), a saturated sensor, a direction whose command
never leaves the dead zone, and a dead-zone interval through zero where that direction's Km is
not supported either. ``ev3drive identify --log --strict`` exits 1 on any flag.

Two findings are **notes** (same form, in ``notes``, never failing ``--strict``), because no
estimate is wrong for them:

* too few reversals (fewer than 2, e.g. a -100..100 sweep that reverses once): the model has no
  reversal term (backlash, friction changing sign), so no estimate depends on the count; it only
  says what the test cannot show;
* gear play (``gear_play``), or not (``not_gear_play``): the lag of the angle behind this
  model after each reversal against after each start that keeps the direction, per new
  direction (:class:`ReversalLag`). Friction, fitted in each direction, and static friction lag
  every start alike; only a reversal lag beyond the starts' (by more than one encoder count and
  twice its standard error) is credited to gear play, with its size;
* a running dead zone whose interval changes sign while its direction's Km is supported (its
  interval excludes zero): the dead zone is then consistent with none, i.e. friction and the
  firmware's duty offset cancel to within the interval, and Km holds either way.

The package, one concept per module (this one re-exports the public names):

* :mod:`~ev3drive.ident.real.results`: what the analysis reports, and :class:`Flag`;
* :mod:`~ev3drive.ident.real.evidence`: what the log shows before any fit;
* :mod:`~ev3drive.ident.real.hammerstein`: the model, its bounds, profile intervals, segment fits;
* :mod:`~ev3drive.ident.real.flags`: the rules that flag an estimate, and :func:`headline_flags`;
* :mod:`~ev3drive.ident.real.analysis`: :func:`analyse_log`, wheel by wheel.
"""

from __future__ import annotations

from ev3drive.ident.data import MIN_SEGMENT_S, STUCK_SPEED_DEG_S
from ev3drive.ident.real.analysis import analyse_log
from ev3drive.ident.real.flags import headline_flags, linear_fit_flags
from ev3drive.ident.real.hammerstein import TM_BOUNDS_S, U0_BOUNDS_PCT
from ev3drive.ident.real.results import (
    DirectionFit,
    Flag,
    LogAnalysis,
    ReversalLag,
    SegmentFit,
    WheelAnalysis,
)

__all__ = ["Flag", "SegmentFit", "DirectionFit", "WheelAnalysis", "LogAnalysis", "ReversalLag",
           "analyse_log",
           "linear_fit_flags", "headline_flags",
           "MIN_SEGMENT_S", "TM_BOUNDS_S", "U0_BOUNDS_PCT", "STUCK_SPEED_DEG_S"]
