"""Optimise a controller family's parameters within the certificate.

:func:`optimise_family` searches the family's free parameters (``FamilyDesign.free``, in log
scale so every parameter stays positive) for the best *worst-case* value of a metric over the box,
subject to the three specs holding everywhere with at least ``min_headroom`` of normalised
headroom (:mod:`ev3drive.design.certify`), under every timing condition given (for example
Ts = 5 ms without delay and Ts = 10 ms with one sample of delay: the same continuous
controller, discretised at each). The search is Nelder-Mead from the family's rule
(``from_box``) on the box's corners and centre (3 x 3 grid, no refinement, so one evaluation
costs a few tens of milliseconds); the optimum is then certified on the full 5 x 5 grid with
the interior search, and once more with one more sample of delay (how robust it is to it).

Metrics (:data:`OPTIMISE_METRICS`): ``tracking_rms`` (worst RMS of ``r - y`` along the
triangle, minimised), ``push`` (worst peak deviation after the largest SW5 push, minimised),
``margin`` (the smallest normalised spec headroom, maximised).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from ev3drive._deprecated import aliases
from ev3drive.design.certify import Certificate, certify_box
from ev3drive.design.families import FamilyDesign, family_from_box
from ev3drive.display import Item, Summary, num
from ev3drive.errors import ParameterError
from ev3drive.model.params import FeedbackSpecs, ModelRanges

__all__ = ["OPTIMISE_METRICS", "Optimum", "optimise_family", "metric_value"]

#: ``--optimise`` names -> (certificate metric, sense).
OPTIMISE_METRICS: dict[str, tuple[str, str]] = {
    "tracking_rms": ("tracking_rms_deg", "min"),
    "push": ("push_peak_deg", "min"),
    "margin": ("min_headroom", "max"),
}
#: The certificate metrics each search needs (certify's ``only``): the search's certificates
#: skip the others (the margins alone took a quarter of compare-designs), the optimum's are full.
_SEARCH_GROUPS: dict[str, tuple[str, ...]] = {
    "tracking_rms": ("tracking",), "push": ("push",), "margin": (),
}


def metric_value(cert: Certificate, metric: str) -> float:
    """The worst-case value of ``metric`` (an :data:`OPTIMISE_METRICS` name) over the box."""
    name, _ = OPTIMISE_METRICS[metric]
    return cert.min_headroom if name == "min_headroom" else cert.worst_metric(name)[0]


@dataclass(frozen=True, repr=False)
class Optimum(Summary):
    """The best design found and its certificates.

    Attributes
    ----------
    metric : str
    design : FamilyDesign
        The optimum, at the first condition's sampling period.
    start : FamilyDesign
        The family's rule, where the search began.
    certificates : tuple of Certificate
        The optimum under each condition (full grid and refinement).
    delayed : tuple of Certificate
        The same with one more sample of delay than each condition.
    value : float
        The metric's worst case over the box and the conditions.
    feasible : bool
        Every spec met with ``min_headroom`` under every condition.
    evaluations : int
        Certificates computed by the search.
    min_headroom : float
        The constraint.
    """

    metric: str
    design: FamilyDesign
    start: FamilyDesign
    certificates: tuple[Certificate, ...]
    delayed: tuple[Certificate, ...]
    value: float
    feasible: bool
    evaluations: int
    min_headroom: float

    @property
    def binding(self) -> list[str]:
        """Each condition's binding spec and where: ``"saturation at corner (...)"``."""
        return [f"{c.binding} at {c.worst.where}" for c in self.certificates]

    def _summary_items(self) -> list[Item]:
        c = self.certificates[0]
        unit = "" if self.metric == "margin" else (" deg")
        return [Item("family", getattr(self.design, "kind", self.design.family), False),
                Item("", self.design.describe(), False),
                Item(f"worst {self.metric}", f"{num(self.value)}{unit}"),
                Item("feasible", "yes" if self.feasible else "no", False),
                Item("binding", f"{c.binding} ({num(100 * c.min_headroom)} %)", False),
                Item("+1 delay", "passes" if all(d.passed for d in self.delayed)
                     else "fails", False)]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict."""
        return {"metric": self.metric, "value": self.value, "feasible": self.feasible,
                "min_headroom_required": self.min_headroom, "evaluations": self.evaluations,
                "design": self.design.to_dict(), "start": self.start.to_dict(),
                "binding": self.binding,
                "certificates": [{"ts_s": c.specs.ts_s, "delay_samples": c.specs.delay_samples,
                                  **c.summary()} for c in self.certificates],
                "one_more_delay": [{"ts_s": c.specs.ts_s,
                                    "delay_samples": c.specs.delay_samples, **c.summary()}
                                   for c in self.delayed]}


def optimise_family(family: str | FamilyDesign, ranges: ModelRanges,
                    conditions: Sequence[FeedbackSpecs] = (FeedbackSpecs(),), *,
                    metric: str = "tracking_rms", min_headroom: float = 0.05,
                    max_evals: int = 120) -> Optimum:
    """Search ``family``'s free parameters for the best worst case of ``metric``.

    Parameters
    ----------
    family : str or FamilyDesign
        A family name (:data:`~ev3drive.design.families.FAMILIES`; the search starts from its
        rule) or a design to start from.
    ranges : ModelRanges
        The box.
    conditions : sequence of FeedbackSpecs
        Timing conditions that must all hold (the design is rediscretised at each ``ts_s``).
    metric : {"tracking_rms", "push", "margin"}
    min_headroom : float
        Required smallest normalised headroom (0.05: 5 % from every limit everywhere).
    max_evals : int
        Budget of the search (certificates on the 3 x 3 grid).

    Returns
    -------
    Optimum
    """
    if metric not in OPTIMISE_METRICS:
        raise ParameterError("metric", metric, f"must be one of {list(OPTIMISE_METRICS)}")
    if not conditions:
        raise ParameterError("conditions", conditions, "needs at least one timing condition")
    first = conditions[0]
    start = (family_from_box(family, ranges, first) if isinstance(family, str) else family)
    start = start.at_ts(first.ts_s)
    names = start.free
    base = start.parameters()
    x0 = np.log([base[f"fb.{n}"] if f"fb.{n}" in base else base[n] if n in base
                 else _own(start, n) for n in names])
    sense = OPTIMISE_METRICS[metric][1]
    count = 0

    def build(x: np.ndarray) -> FamilyDesign | None:
        try:
            return start.with_params(**dict(zip(names, np.exp(x).tolist(), strict=True)))
        except Exception:  # noqa: BLE001 - an invalid parameter set is just a bad point
            return None

    def score(d: FamilyDesign, n: int, refine: bool, only: Any = None
              ) -> tuple[float, float, list[Certificate]]:
        certs = [certify_box(d.at_ts(sp.ts_s), ranges, sp, n=n, refine=refine, only=only)
                 for sp in conditions]
        worst_h = min(c.min_headroom for c in certs)
        vals = [metric_value(c, metric) for c in certs]
        v = min(vals) if sense == "max" else max(vals)
        return v, worst_h, certs

    def objective(x: np.ndarray) -> float:
        nonlocal count
        d = build(x)
        if d is None:
            return 1e9
        try:
            count += 1
            v, h, _ = score(d, 3, False, _SEARCH_GROUPS[metric])
        except Exception:  # noqa: BLE001 - e.g. an order the simulator cannot hold
            return 1e9
        if not math.isfinite(h):
            return 1e8
        pen = 0.0 if h >= min_headroom else 1e3 * (min_headroom - h) + 100.0
        if not math.isfinite(v):
            return 1e7 + pen
        return (-v if sense == "max" else v) + pen

    res = minimize(objective, x0, method="Nelder-Mead",
                   options={"maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-4})
    best = build(res.x) if res.fun <= objective(x0) else start
    best = best if best is not None else start
    v, h, certs = score(best, 5, True)
    delayed = [certify_box(best.at_ts(sp.ts_s), ranges,
                           dataclasses.replace(sp, delay_samples=sp.delay_samples + 1))
               for sp in conditions]
    return Optimum(metric, best, start, tuple(certs), tuple(delayed), float(v),
                   bool(h >= min_headroom and all(c.passed for c in certs)), count,
                   float(min_headroom))


def _own(d: FamilyDesign, name: str) -> float:
    # a 2DOF's "kc" is its feedback's gain
    return float(getattr(d, name))


# the module's old function name, for one release
__getattr__ = aliases(__name__, {"optimise": "design.optimise:optimise_family"})
