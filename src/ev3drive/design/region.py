"""The feasible region of a two-parameter controller family over the box.

:func:`feasible_region` certifies a family design (:func:`~ev3drive.design.certify.certify`,
specs 1-3 over the box's grid) at every point of a grid of two of its parameters and keeps,
per point, the smallest normalised headroom and the spec that binds there. The region where
the headroom is positive is where every spec holds over the whole box; along its edge the
binding spec of the neighbouring infeasible points says which spec closes the region there
(the edge the optimiser of :mod:`ev3drive.design.optimise` would run into).

The two parameters of each family (:data:`REGION_AXES`; the others keep the rule's values):

* lead, lag: the zero ``zero_rad_s`` (x) and the DC gain ``k`` (y); the pole moves with the
  zero so that ``pole/zero`` (the phase the network adds or takes) stays the rule's;
* pi, pid: the integral time ``ti_s`` (x) and the proportional gain ``kp`` (y);
* 2dof: the feedforward roll-off ``to_s`` (x) and the feedback gain ``kc`` (y).

Both axes are log-spaced from ``1/span`` to ``span`` times the rule's value, ``span`` per
axis from :data:`REGION_SPANS` (the gains' spans are narrower: the ramp and saturation specs
leave only a factor of about 1.3 on a P gain); for 2DOF the roll-off stays above ``1.05 Ts``.
By default each point is certified on the box's 5 x 5 grid without the interior search
(``refine=False``; the search costs 10-20 times the grid);
:func:`~ev3drive.design.certify.certify` with its defaults then certifies a point chosen from
the map in full.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.design.certify import HEADROOM_SPECS, certify_box
from ev3drive.design.families import FamilyDesign, LeadLagDesign, TwoDOFDesign
from ev3drive.display import Item, PlotMixin, Summary, num
from ev3drive.encoding import finite_or_none as _fin
from ev3drive.errors import ParameterError
from ev3drive.model.params import FeedbackSpecs, ModelRanges

__all__ = ["REGION_AXES", "REGION_SPANS", "AXIS_LABELS", "FeasibleRegion", "feasible_region",
           "design_at"]

#: Family -> (x parameter, y parameter) of its feasible-region map.
REGION_AXES: dict[str, tuple[str, str]] = {
    "lead": ("zero_rad_s", "k"),
    "lag": ("zero_rad_s", "k"),
    "pi": ("ti_s", "kp"),
    "pid": ("ti_s", "kp"),
    "2dof": ("to_s", "kc"),
}
#: Family -> default (x span, y span) of the map around the rule's values.
REGION_SPANS: dict[str, tuple[float, float]] = {
    "lead": (4.0, 1.6), "lag": (4.0, 1.6), "pi": (4.0, 2.0), "pid": (4.0, 2.0),
    "2dof": (4.0, 4.0),
}
#: Axis labels for the figure and the tables.
AXIS_LABELS: dict[str, str] = {
    "zero_rad_s": "zero wz (rad/s)", "k": "DC gain K (%/deg)", "ti_s": "integral time Ti (s)",
    "kp": "proportional gain Kp (%/deg)", "to_s": "feedforward roll-off To (s)",
    "kc": "feedback gain Kc (%/deg)",
}


def _family_name(design: FamilyDesign) -> str:
    return str(getattr(design, "kind", design.family))


def design_at(base: FamilyDesign, x_name: str, x: float, y_name: str, y: float
              ) -> FamilyDesign:
    """``base`` with its two map parameters set to ``x`` and ``y``.

    For lead and lag the pole follows the zero (``pole/zero`` kept), so a point of the map is
    always the same kind of network.
    """
    changes: dict[str, float] = {x_name: float(x), y_name: float(y)}
    if isinstance(base, LeadLagDesign) and x_name == "zero_rad_s":
        changes["pole_rad_s"] = float(x) * base.pole_rad_s / base.zero_rad_s
    if isinstance(base, LeadLagDesign) and base.prewarp_rad_s is not None:
        # the rule prewarps at the crossover: move it with the network's centre frequency
        scale = float(x) / base.zero_rad_s if x_name == "zero_rad_s" else 1.0
        base = dataclasses.replace(base, prewarp_rad_s=base.prewarp_rad_s * scale)
    return base.with_params(**changes)


@dataclass(frozen=True, repr=False)
class FeasibleRegion(PlotMixin, Summary):
    """Headroom and binding spec of a family over a grid of two parameters.

    ``region.plot()`` draws the map (:func:`ev3drive.plots.region.fig_feasible_region`).

    Attributes
    ----------
    family : str
        ``lead``, ``lag``, ``pi``, ``pid`` or ``2dof``.
    base : FamilyDesign
        The design the grid varies (the family's rule); its other parameters stay.
    x_name, y_name : str
        The parameters on the axes (:data:`REGION_AXES`).
    x, y : ndarray
        Their grid values (``nx``, ``ny``).
    headroom : ndarray
        ``(ny, nx)``: the smallest normalised headroom over the box and the three specs
        (positive: every spec holds everywhere on the box).
    binding : ndarray
        ``(ny, nx)`` of str: the spec with that smallest headroom.
    spec_headroom : dict
        Per spec, its own ``(ny, nx)`` smallest headroom over the box.
    ranges : ModelRanges
    specs : FeedbackSpecs
    refine : bool
        Whether each point included the interior search.
    """

    family: str
    base: FamilyDesign
    x_name: str
    y_name: str
    x: np.ndarray
    y: np.ndarray
    headroom: np.ndarray
    binding: np.ndarray
    spec_headroom: dict[str, np.ndarray]
    ranges: ModelRanges
    specs: FeedbackSpecs
    refine: bool = False

    @property
    def feasible(self) -> np.ndarray:
        """``(ny, nx)`` bool: every spec holds over the box there."""
        return self.headroom > 0.0

    @property
    def base_xy(self) -> tuple[float, float]:
        """The rule's values of the two parameters."""
        return (float(_param(self.base, self.x_name)), float(_param(self.base, self.y_name)))

    def edges(self) -> dict[str, list[tuple[int, int, int, int]]]:
        """Per spec, the grid edges where the region ends because of it.

        An edge joins a feasible point ``(i, j)`` (row, column) to an infeasible neighbour
        ``(i2, j2)``; it is the spec binding at the infeasible neighbour that closes the region
        there. Returns ``{spec: [(i, j, i2, j2), ...]}``.
        """
        out: dict[str, list[tuple[int, int, int, int]]] = {s: [] for s in HEADROOM_SPECS}
        ok = self.feasible
        ny, nx = ok.shape
        for i in range(ny):
            for j in range(nx):
                if not ok[i, j]:
                    continue
                for i2, j2 in ((i - 1, j), (i + 1, j), (i, j - 1), (i, j + 1)):
                    if 0 <= i2 < ny and 0 <= j2 < nx and not ok[i2, j2]:
                        out[str(self.binding[i2, j2])].append((i, j, i2, j2))
        return out

    def best(self) -> tuple[float, float, float]:
        """``(x, y, headroom)`` of the grid point with the largest smallest headroom."""
        i, j = np.unravel_index(int(np.argmax(self.headroom)), self.headroom.shape)
        return float(self.x[j]), float(self.y[i]), float(self.headroom[i, j])

    def _summary_items(self) -> list[Item]:
        bx, by, bh = self.best()
        ok = self.feasible
        edges = {s: len(e) for s, e in self.edges().items() if e}
        return [Item("family", self.family, False),
                Item("axes", f"{self.x_name} x {self.y_name}, {self.x.size} x {self.y.size}"),
                Item("feasible", f"{int(ok.sum())} of {ok.size} points"),
                Item("best", f"{self.x_name} {num(bx, 4)}, {self.y_name} {num(by, 4)}: "
                             f"{num(100 * bh)} %"),
                Item("edges", ", ".join(f"{s} {n}" for s, n in edges.items()) or "none")]

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-ready dict: axes, grids (rows = y), edges per spec, the best point."""
        bx, by, bh = self.best()
        return {
            "family": self.family, "base": self.base.to_dict(),
            "x": {"name": self.x_name, "label": AXIS_LABELS[self.x_name],
                  "values": self.x.tolist(), "base": self.base_xy[0]},
            "y": {"name": self.y_name, "label": AXIS_LABELS[self.y_name],
                  "values": self.y.tolist(), "base": self.base_xy[1]},
            "headroom": [[_fin(float(v)) for v in row] for row in self.headroom],
            "binding": self.binding.tolist(),
            "spec_headroom": {s: [[_fin(float(v)) for v in row] for row in h]
                              for s, h in self.spec_headroom.items()},
            "feasible_points": int(self.feasible.sum()), "points": int(self.feasible.size),
            "edges": {s: [list(e) for e in es] for s, es in self.edges().items()},
            "best": {self.x_name: bx, self.y_name: by, "headroom": _fin(bh)},
            "ranges": {k: getattr(self.ranges, k) for k in
                       ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s")},
            "specs": self.specs.to_dict(), "refine": self.refine,
            "scope": "smallest normalised headroom of specs 1-3 over the (Km, Tm) box on the "
                     "linear sampled-data model, at each grid point of the two parameters",
        }


def _param(design: FamilyDesign, name: str) -> float:
    if isinstance(design, TwoDOFDesign) and name == "kc":
        return design.kc
    return float(getattr(design, name))


def feasible_region(base: FamilyDesign, ranges: ModelRanges, specs: FeedbackSpecs, *,
                    grid: int = 12, span: float | tuple[float, float] | None = None,
                    refine: bool = False,
                    x_values: Any = None, y_values: Any = None) -> FeasibleRegion:
    """Certify ``base`` over a grid of its two map parameters (see the module docstring).

    Parameters
    ----------
    base : FamilyDesign
        The family design (lead, lag, pi, pid or 2dof); usually its rule's.
    ranges : ModelRanges
        The box.
    specs : FeedbackSpecs
        Specs, Ts and delay (``base.ts_s`` must equal ``specs.ts_s``).
    grid : int
        Points per axis (2 to 60).
    span : float or (float, float), optional
        Each axis runs log-spaced from ``value / span`` to ``value * span`` (> 1); one for
        both axes or ``(x, y)``; default :data:`REGION_SPANS` of the family.
    refine : bool
        Include certify_box()'s interior search at every point (about ten times slower).
    x_values, y_values : array_like, optional
        Explicit grid values instead of ``grid`` and ``span``.

    Returns
    -------
    FeasibleRegion

    Raises
    ------
    ParameterError
        For a family with fewer than two parameters (p: its region is the feasible Kc
        interval), a bad grid or span.
    """
    fam = base.family
    if fam not in REGION_AXES:
        raise ParameterError("--controller", fam, "has one free parameter: its feasible "
                             "region is the Kc interval `ev3drive design` prints; --region "
                             f"maps {', '.join(sorted(REGION_AXES))}")
    if isinstance(grid, bool) or not isinstance(grid, int) or not 2 <= grid <= 60:
        raise ParameterError("--grid", grid, "must be a whole number from 2 to 60")
    spans = REGION_SPANS[fam] if span is None else (
        (span, span) if isinstance(span, (int, float)) else tuple(span))
    if len(spans) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 1.0
                                  for v in spans):
        raise ParameterError("span", span, "must be one or two finite numbers > 1")
    if not math.isclose(base.ts_s, specs.ts_s):
        raise ParameterError("ts_s", base.ts_s, f"the design's Ts differs from the specs' "
                             f"{specs.ts_s} s")
    xn, yn = REGION_AXES[fam]
    x0, y0 = _param(base, xn), _param(base, yn)

    def axis(v0: float, given: Any, name: str, sp: float) -> np.ndarray:
        if given is not None:
            v = np.asarray(given, dtype=float)
            if v.ndim != 1 or v.size < 2 or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ParameterError(name, given, "must be two or more finite values > 0")
            return v
        lo = v0 / sp
        if name == "to_s":  # the roll-off must stay above the sampling period
            lo = max(lo, 1.05 * base.ts_s)
        return np.geomspace(lo, v0 * sp, grid)

    x, y = axis(x0, x_values, xn, spans[0]), axis(y0, y_values, yn, spans[1])
    head = np.empty((y.size, x.size))
    binding = np.empty((y.size, x.size), dtype=object)
    per = {s: np.empty((y.size, x.size)) for s in HEADROOM_SPECS}
    for i, yv in enumerate(y):
        for j, xv in enumerate(x):
            cert = certify_box(design_at(base, xn, xv, yn, yv), ranges, specs, refine=refine,
                               metrics=False)
            head[i, j] = cert.min_headroom
            binding[i, j] = cert.binding
            for s in HEADROOM_SPECS:
                per[s][i, j] = cert.headroom(s)[0]
    return FeasibleRegion(_family_name(base), base, xn, yn, x, y, head,
                          binding.astype(str), per, ranges, specs, refine)
