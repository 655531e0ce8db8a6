"""The sampled-data loop at several sampling periods and delays (the EV3 loops miss 5 ms).

:func:`ts_study` gives the margins, the stability limit and the peak command of one gain on one
plant at each ``(Ts, delay)``, and with a box the feasible interval's upper end at each.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from ev3drive.design.kc_interval import FeasibleInterval, feasible_kc_interval
from ev3drive.display import Item, Summary, ms, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.model.loop import Margins, analyze_feedback
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.model.proportional_loop import trusted_peak_command_pct

__all__ = ["TsStudyRow", "ts_study"]


@dataclass(frozen=True, repr=False)
class TsStudyRow(Summary):
    """The sampled-data loop at one sampling period and delay.

    Attributes
    ----------
    ts_s : float
    delay_samples : int
    margins : Margins
        Of ``Kc z^-d Gd(z)``.
    stability_limit_kc : float
        Largest stable gain, %/deg.
    peak_u_pct : float
        ``max |u|`` on the triangle reference at ``Kc`` (``inf`` if unstable).
    kc_max_box : float or None
        Upper end of the feasible interval over the box at this ``Ts`` and delay (if a box
        was given).
    kc_max_where : str or None
        Its binding spec and point.
    """

    ts_s: float
    delay_samples: int
    margins: Margins
    stability_limit_kc: float
    peak_u_pct: float
    kc_max_box: float | None = None
    kc_max_where: str | None = None

    def _summary_items(self) -> list[Item]:
        m = self.margins
        items = [Item("Ts", ms(self.ts_s)), Item("delay", str(self.delay_samples)),
                 Item("GM", f"{num(m.gain_margin_db)} dB"),
                 Item("PM", f"{num(m.phase_margin_deg)} deg"),
                 Item("stable up to Kc", num(self.stability_limit_kc)),
                 Item("peak", f"{num(self.peak_u_pct, 4)} %")]
        if self.kc_max_box is not None:
            items.append(Item("box Kc_max", num(self.kc_max_box)))
        return items

    def _detail_items(self) -> list[Item]:
        return [] if self.kc_max_where is None else [Item("box bound", self.kc_max_where)]

    def to_dict(self) -> dict[str, object]:
        """Return a JSON-ready dict."""
        return {"ts_s": self.ts_s, "delay_samples": self.delay_samples,
                "margins": self.margins.to_dict(),
                "stability_limit_kc": _fin(self.stability_limit_kc),
                "peak_u_pct": _fin(self.peak_u_pct),
                "kc_max_box": None if self.kc_max_box is None else _fin(self.kc_max_box),
                "kc_max_where": self.kc_max_where}


def ts_study(
    kc: float, km: float, tm_s: float, ts_values: Sequence[float] = (0.005, 0.008, 0.010),
    delays: Sequence[int] = (0, 1), specs: FeedbackSpecs | None = None,
    ranges: ModelRanges | None = None, intervals: Sequence[FeasibleInterval] = (),
) -> tuple[TsStudyRow, ...]:
    """Margins of the sampled-data loop at several sampling periods (EV3 loops miss 5 ms).

    Parameters
    ----------
    kc, km, tm_s : float
        Gain and plant.
    ts_values : sequence of float
        Sampling periods, s.
    delays : sequence of int
        Controller delays, samples.
    specs : FeedbackSpecs, optional
        Reference for the peak command; its ``ts_s`` and ``delay_samples`` are replaced.
    ranges : ModelRanges, optional
        If given, the feasible interval's upper end over this box is added to each row.
    intervals : sequence of FeasibleInterval
        Intervals already computed for ``ranges``; a row whose ``(Ts, delay)`` matches one reuses
        it instead of certifying the box again.
    """
    specs = specs or FeedbackSpecs()
    known = {(iv.specs.ts_s, iv.specs.delay_samples): iv for iv in intervals
             if iv.ranges == ranges}
    rows = []
    for ts in ts_values:
        for d in delays:
            sp = dataclasses.replace(specs, ts_s=float(ts), delay_samples=int(d))
            a = analyze_feedback(kc, km, tm_s, ts, d, sp.speed_deg_s)
            peak = trusted_peak_command_pct(kc, km, tm_s, sp) if a.stable_d else math.inf
            top = where = None
            if ranges is not None:
                iv = known.get((sp.ts_s, sp.delay_samples)) or feasible_kc_interval(ranges, sp)
                up = iv.upper
                top, where = up.kc, f"{up.spec}, {up.where}"
            rows.append(TsStudyRow(float(ts), int(d), a.margins_d, a.stability_limit_kc, peak,
                                   top, where))
    return tuple(rows)
