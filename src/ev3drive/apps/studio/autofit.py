"""Auto-fit of the identification view: Km and Tm from the detailed robot's square-wave test.

:func:`identify_view` runs the test, fits it with :func:`ev3drive.ident.identify` (per-wheel
least squares with confidence intervals) and then finds the pair the page sets
(:func:`ev3drive.analysis.scope_fit.best_scope_pair`): the one whose green model block, started
from rest as on the lab's scope, matches the worse wheel best -- so the fit figures the view
shows after an auto-fit are the best the scope can show.
"""

from __future__ import annotations

from typing import Any

from ev3drive.analysis.scope_fit import best_scope_pair
from ev3drive.apps.studio.controls import Controls
from ev3drive.apps.studio.payload import num as _num
from ev3drive.apps.studio.views import ident_run
from ev3drive.errors import Ev3DriveError

__all__ = ["identify_view"]


def identify_view(c: Controls) -> dict[str, Any]:
    """Run the square-wave test on the detailed robot and fit G(s) to it.

    Two fits: :func:`ev3drive.ident.identify` (per-wheel least squares with an initial-angle
    offset and a delay, 95 % intervals, and its shared minimax pair), and the pair the page sets,
    ``km``/``tm_s``: the one whose green block, started from rest as on the lab's scope, matches
    the worse wheel best (:func:`ev3drive.analysis.scope_fit.best_scope_pair`, started from
    ``identify``'s shared pair). The two differ by the backlash: ``identify`` absorbs it in the
    offset, the scope cannot.
    """
    from ev3drive.ident.fit import identify
    from ev3drive.ident.logs import IdentData
    from ev3drive.ident.response import fit_percent, simulate_model

    res = ident_run(c)
    data = IdentData.from_sim(res, source="studio: detailed robot, square-wave test")
    fit = identify(data)
    shared = fit.shared
    if shared is None:  # pragma: no cover - the robot always has two wheels
        raise Ev3DriveError("identification needs both wheels")
    km, tm = best_scope_pair(res, shared.tm_s)
    y = res.angle_deg
    scope = {w: _num(fit_percent(y[:, i], simulate_model(res.time_s, res.command_pct[:, i],
                                                         km, tm)), 4)
             for i, w in enumerate(("left", "right"))}
    wheels = {w.wheel: {"km": _num(w.km), "tm_s": _num(w.tm_s), "delay_s": _num(w.delay_s),
                        "offset_deg": _num(w.offset_deg, 4),
                        "km_ci95": [_num(v) for v in w.km_ci95],
                        "tm_ci95_s": [_num(v) for v in w.tm_ci95_s],
                        "fit_pct": _num(w.fit_pct, 4)} for w in fit.wheels}
    return {"km": _num(km), "tm_s": _num(tm), "fit_pct": scope,
            "criterion": "the green block from rest, as on the scope: maximise the worse "
                         "wheel's fit figure",
            "ident": {"km": _num(shared.km), "tm_s": _num(shared.tm_s),
                      "criterion": shared.criterion,
                      "fit_pct": {w: _num(f, 4) for w, f in zip(shared.wheels, shared.fit_pct,
                                                                strict=True)}},
            "wheels": wheels, "vm_pct": c.vm_pct, "duration_s": _num(float(res.time_s[-1]))}
