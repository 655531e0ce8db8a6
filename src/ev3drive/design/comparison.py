"""The controller families side by side over one box, and the comparison's verdict.

Every family is held to the same two timings (:func:`comparison_timings`): the lab's ``Ts``
without delay, and :data:`SLOW_TS_S` (the EV3's loop at 10 ms) with one sample of delay, the
same continuous controller discretised at each. P is the yardstick: the best Kc
(:meth:`~ev3drive.design.families.ProportionalDesign.from_box`, the max-min recommendation) at
each timing on its own; every other family is optimised over the box
(:func:`~ev3drive.design.optimise.optimise_family`). Each row carries its box certificates,
and, once :func:`ev3drive.validate.comparison.compare_designs` has run them, its detailed
robots.

The verdict (:attr:`Comparison.headline`): a design beats the best Kc when it passes the box at
both timings, keeps more headroom and tracks the triangle better than the best Kc at the first
timing, and keeps positive headroom at the second.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from ev3drive.design.certify import Certificate, certify_box
from ev3drive.design.families import FamilyDesign, ProportionalDesign
from ev3drive.design.optimise import Optimum, optimise_family
from ev3drive.display import Item, Summary
from ev3drive.model.params import FeedbackSpecs, ModelRanges

__all__ = ["SLOW_TS_S", "ComparedDesign", "Comparison", "comparison_timings",
           "compare_families", "headline"]

#: The second timing every design must survive: the EV3's loop at 10 ms, one sample late.
SLOW_TS_S = 0.010


def comparison_timings(specs: FeedbackSpecs) -> tuple[FeedbackSpecs, FeedbackSpecs]:
    """The two timings of a comparison: ``specs``' Ts without delay, and :data:`SLOW_TS_S`
    with one sample of delay (the rest of ``specs`` unchanged)."""
    return (dataclasses.replace(specs, delay_samples=0),
            dataclasses.replace(specs, ts_s=SLOW_TS_S, delay_samples=1))


def _cert_rows(certs: Sequence[Certificate]) -> list[dict[str, Any]]:
    return [{"ts_s": c.specs.ts_s, "delay_samples": c.specs.delay_samples, **c.summary()}
            for c in certs]


@dataclass(frozen=True)
class ComparedDesign:
    """One family of the comparison: its design and certificates at each timing.

    Attributes
    ----------
    family : str
        The family (a 2DOF design's kind, e.g. ``2dof``).
    designs : tuple of FamilyDesign
        The design at each timing (the continuous controller rediscretised; for P, the best Kc
        of each timing).
    certificates : tuple of Certificate
        The box certificate at each timing.
    delayed : tuple of Certificate
        The same with one more sample of delay.
    optimum : Optimum or None
        The search behind an optimised family; ``None`` for P (the recommendation).
    detailed : tuple of dict or None
        The detailed robot at each timing (:func:`ev3drive.validate.comparison.detailed_check`),
        ``None`` until it has run.
    """

    family: str
    designs: tuple[FamilyDesign, ...]
    certificates: tuple[Certificate, ...]
    delayed: tuple[Certificate, ...]
    optimum: Optimum | None = None
    detailed: tuple[dict[str, Any], ...] | None = None

    @functools.cached_property
    def _optimum_dict(self) -> dict[str, Any]:
        if self.optimum is not None:
            return self.optimum.to_dict()
        return {"metric": None, "design": self.designs[0].to_dict(),
                "designs_per_timing": [d.to_dict() for d in self.designs],
                "certificates": _cert_rows(self.certificates),
                "one_more_delay": _cert_rows(self.delayed)}

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict: ``family``, ``optimum`` (the search, or for P the
        recommendation at each timing, with the certificates) and ``detailed`` once run."""
        out: dict[str, Any] = {"family": self.family, "optimum": self._optimum_dict}
        if self.detailed is not None:
            out["detailed"] = list(self.detailed)
        return out


def _wins(rows: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    """``(family, why)`` of each design that beats the best Kc (the P row, first in ``rows``
    named ``p``): it passes the box at both timings, keeps more headroom and tracks better
    than the best Kc at the first, and keeps positive headroom at the second."""
    p = next(r for r in rows if r["family"] == "p")
    pc = p["optimum"]["certificates"]
    ph, pt = pc[0]["min_headroom"], pc[0]["tracking_rms_deg"]
    wins = []
    for r in rows:
        if r is p:
            continue
        cs = r["optimum"]["certificates"]
        if (all(c["passed"] for c in cs) and cs[0]["min_headroom"] > ph
                and cs[0]["tracking_rms_deg"] < pt and cs[1]["min_headroom"] > 0):
            p1 = pc[1]["min_headroom"]
            robot = "" if "detailed" not in r else "; detailed robot: " + ", ".join(
                ("nominal pass" if d["nominal_passed"] else "nominal FAIL")
                + (f" {d['robots_failed']}/{d['robots']} failed" if "robots" in d else "")
                for d in r["detailed"])
            wins.append((r["family"],
                         f"{r['family']} (headroom {100 * cs[0]['min_headroom']:.1f} % vs "
                         f"{100 * ph:.1f} %, tracking RMS {cs[0]['tracking_rms_deg']:.2f} vs "
                         f"{pt:.2f} deg; at 10 ms with a delay headroom "
                         f"{100 * cs[1]['min_headroom']:.1f} % vs "
                         + ("no feasible Kc" if p1 is None or p1 < 0 else f"{100 * p1:.1f} %")
                         + robot + ")"))
    return wins


def headline(rows: Sequence[dict[str, Any]]) -> str:
    """Which designs beat the best Kc on margin and tracking, feasible at both timings.

    Parameters
    ----------
    rows : sequence of dict
        :meth:`ComparedDesign.to_dict` of each row; the detailed robot's results are quoted for
        each winner where a row has them.
    """
    p = next((r for r in rows if r["family"] == "p"), None)
    if p is None:
        return "no P design in the comparison: nothing to measure the others against"
    wins = _wins(rows)
    if not wins:
        pc = p["optimum"]["certificates"]
        return (f"no design beats the best Kc (headroom {100 * pc[0]['min_headroom']:.1f} %, "
                f"tracking RMS {pc[0]['tracking_rms_deg']:.2f} deg) on margin and tracking "
                "while feasible at both timings")
    return "beats the best Kc on the box (linear certificate): " + "; ".join(w for _, w in wins)


@dataclass(frozen=True, repr=False)
class Comparison(Summary):
    """The families side by side over one box, and the verdict.

    Attributes
    ----------
    ranges : ModelRanges
        The box.
    timings : tuple of FeedbackSpecs
        The conditions every design is certified under (:func:`comparison_timings`).
    metric : str
        What the families were optimised for.
    min_headroom : float
        The headroom each search had to keep under every timing.
    rows : tuple of ComparedDesign
        One per family, in the order asked for.
    """

    ranges: ModelRanges
    timings: tuple[FeedbackSpecs, ...]
    metric: str
    min_headroom: float
    rows: tuple[ComparedDesign, ...]

    @property
    def best_kc(self) -> ComparedDesign | None:
        """The P row, the yardstick (``None`` if P was not compared)."""
        return next((r for r in self.rows if r.family == "p"), None)

    @functools.cached_property
    def headline(self) -> str:
        """The verdict in one line (:func:`headline`)."""
        return headline([r.to_dict() for r in self.rows])

    @property
    def winners(self) -> tuple[str, ...]:
        """The families that beat the best Kc (the rule of :func:`headline`)."""
        if self.best_kc is None:
            return ()
        return tuple(f for f, _ in _wins([r.to_dict() for r in self.rows]))

    def _summary_items(self) -> list[Item]:
        w = self.winners
        return [Item("families", ", ".join(r.family for r in self.rows)),
                Item("verdict", "no P design to measure against" if self.best_kc is None
                     else f"{', '.join(w)} beat the best Kc" if w
                     else "no design beats the best Kc", False)]

    def _detail_items(self) -> list[Item]:
        return [Item("headline", self.headline)]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict (the body of ``compare.json``)."""
        return {"metric": self.metric, "min_headroom": self.min_headroom,
                "ranges": {k: getattr(self.ranges, k) for k in
                           ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s")},
                "timings": [{"ts_s": c.ts_s, "delay_samples": c.delay_samples}
                            for c in self.timings],
                "designs": [r.to_dict() for r in self.rows], "headline": self.headline}


def _best_kc(ranges: ModelRanges, timings: Sequence[FeedbackSpecs]) -> ComparedDesign:
    # the yardstick: the best Kc (max-min headroom) at each timing on its own, not one gain
    # for both (that would hand P a handicap the others do not have)
    designs = tuple(ProportionalDesign.from_box(ranges, sp) for sp in timings)
    certs = tuple(certify_box(d, ranges, sp) for d, sp in zip(designs, timings, strict=True))
    later = tuple(certify_box(d, ranges,
                              dataclasses.replace(sp, delay_samples=sp.delay_samples + 1))
                  for d, sp in zip(designs, timings, strict=True))
    return ComparedDesign("p", designs, certs, later)


def compare_families(
    ranges: ModelRanges, timings: Sequence[FeedbackSpecs], families: Sequence[str], *,
    metric: str = "tracking_rms", min_headroom: float = 0.05, max_evals: int = 120,
    progress: Callable[[str], None] | None = None,
) -> Comparison:
    """Put ``families`` side by side over ``ranges`` under every timing (box certificates).

    Parameters
    ----------
    ranges : ModelRanges
        The box.
    timings : sequence of FeedbackSpecs
        Usually :func:`comparison_timings`; :attr:`Comparison.headline` reads the first two.
    families : sequence of str
        Names from :data:`~ev3drive.design.families.FAMILIES`; ``p`` is the best Kc at each
        timing, every other family is optimised for ``metric``.
    metric, min_headroom, max_evals
        As :func:`~ev3drive.design.optimise.optimise_family`.
    progress : callable, optional
        Called with a line before each search (the CLI prints it on stderr).

    Returns
    -------
    Comparison
        Without the detailed robot (:func:`ev3drive.validate.comparison.compare_designs` adds
        it).
    """
    timings = tuple(timings)
    rows = []
    for name in families:
        if name == "p":
            rows.append(_best_kc(ranges, timings))
            continue
        if progress is not None:
            progress(f"optimising {name} ...")
        opt = optimise_family(name, ranges, timings, metric=metric, min_headroom=min_headroom,
                              max_evals=max_evals)
        rows.append(ComparedDesign(getattr(opt.design, "kind", name),
                                   tuple(opt.design.at_ts(sp.ts_s) for sp in timings),
                                   opt.certificates, opt.delayed, opt))
    return Comparison(ranges, timings, metric, min_headroom, tuple(rows))
