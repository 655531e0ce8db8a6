"""No legend covers what a figure marks: its plotted poles and points, or the feasible segment.

One check (:func:`covered_marks`) for every figure whose legend shares the figure with marked
points: the root locus, the Bode/margins family, the feasible-region map, the pass-rate map and
the identification fit. A marked point is a vertex of a ``Line2D`` drawn with a marker (the
poles, the phase-margin dot, the rule's star, the best grid point, the design's star), inside
its axes; the root locus adds its feasible segment.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ev3drive.analysis.locus import root_locus
from ev3drive.design.proportional import feasible_kc_interval
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs, LabParams, ModelRanges

#: The legend's window extent grows by this many pixels before the test: a mark touching the
#: frame reads as covered.
PAD_PX = 3
_NO_MARKER = (None, "", " ", "None", "none")
# an identified box (the workshop's): the feasible segment and the poles sit where the report
# draws them
BOX = ModelRanges(7.41, 0.101, 6.10, 7.90, 0.0756, 0.108)


def _drawn(fig: Figure):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def marked_points(fig: Figure) -> list[tuple[str, float, float]]:
    """The display position of every marked point inside its axes: each vertex of a visible
    ``Line2D`` drawn with a marker, named by the line's label (the figure drawn first: a
    constrained layout places the axes on drawing)."""
    _drawn(fig)
    out = []
    for ax in fig.axes:
        box = ax.get_window_extent()
        for line in ax.get_lines():
            if not line.get_visible() or line.get_marker() in _NO_MARKER:
                continue
            xy = np.column_stack([np.ravel(line.get_xdata()), np.ravel(line.get_ydata())])
            for x, y in line.get_transform().transform(xy.astype(float)):
                if box.x0 <= x <= box.x1 and box.y0 <= y <= box.y1:
                    out.append((line.get_label(), float(x), float(y)))
    return out


def covered_marks(fig: Figure, extra: Iterable[tuple[object, Sequence[complex]]] = ()
                  ) -> list[tuple[str, float, float]]:
    """Draw ``fig`` and return the marked points some legend's padded window extent
    contains (empty: no legend covers a mark).

    Parameters
    ----------
    fig : Figure
        The figure, not drawn yet.
    extra : iterable of (axes, points)
        More points to keep clear, in the data coordinates of ``axes`` (``x + 1j y``): the
        root locus's feasible segment.
    """
    points = marked_points(fig)
    renderer = fig.canvas.get_renderer()
    legends = _legends(fig)
    for ax, pts in extra:
        z = np.asarray(pts, dtype=complex)
        for x, y in ax.transData.transform(np.column_stack([z.real, z.imag])):
            points.append(("extra", float(x), float(y)))
    hits = []
    for lg in legends:
        frame = lg.get_window_extent(renderer).padded(PAD_PX)
        hits += [p for p in points if frame.contains(p[1], p[2])]
    return hits


def _legends(fig: Figure) -> list:
    return [lg for lg in (*fig.legends, *(ax.get_legend() for ax in fig.axes)) if lg is not None]


def test_the_check_sees_a_covered_point() -> None:
    # a marker under an upper-right legend is reported; moved away it is not
    fig = Figure(figsize=(3, 2))
    ax = fig.subplots()
    ax.plot([0, 10], [0, 10], "-", label="a line with a long label")
    ax.plot([9.8], [9.8], "o", label="covered")
    ax.legend(loc="upper right")
    assert [h[0] for h in covered_marks(fig)] == ["covered"]
    fig = Figure(figsize=(3, 2))
    ax = fig.subplots()
    ax.plot([0, 10], [0, 10], "-", label="a line with a long label")
    ax.plot([0.2], [0.2], "o", label="clear")
    ax.legend(loc="upper right")
    assert covered_marks(fig) == []


@pytest.mark.parametrize("kc", [None, 2.0])
def test_root_locus_legend_covers_no_pole_nor_the_feasible_segment(kc: float | None) -> None:
    from ev3drive.plots.paper import paper_root_locus

    iv = feasible_kc_interval(BOX, FeedbackSpecs.from_lab(LabParams()))
    rl = root_locus(BOX.km0, BOX.tm0_s, kc or iv.recommended_kc, interval=iv)
    fig = paper_root_locus(rl)
    ax = fig.axes[0]
    seg = (rl.gains >= iv.kc_min) & (rl.gains <= iv.kc_max)
    assert _legends(fig)
    assert covered_marks(fig, [(ax, np.ravel(rl.loci[seg]))]) == []
    # every pole and the whole segment is on the axes (none left off to keep it clear)
    box_px = ax.get_window_extent()
    marked = [*np.ravel(rl.poles), 0.0, -1 / rl.tm_s, *np.ravel(rl.loci[seg])]
    for p in marked:
        x, y = ax.transData.transform((complex(p).real, complex(p).imag))
        assert box_px.x0 < x < box_px.x1 and box_px.y0 < y < box_px.y1, p
    assert len(marked_points(fig)) == 2 + len(np.ravel(rl.poles))
    # the axes are fitted to the poles: the chosen poles are not squeezed into a corner
    xr, yr = ax.get_xlim(), ax.get_ylim()
    spread = max(abs(complex(p).imag) for p in rl.poles) or abs(xr[0])
    assert (yr[1] - yr[0]) < 4 * (2 * spread + 1e-9) or spread < 1e-9
    assert xr[1] - xr[0] <= 1.5 * (max(1 / rl.tm_s, *(abs(complex(p)) for p in marked)))


@pytest.mark.parametrize("box", [BOX, LAB_MODEL_BOX], ids=["identified", "handout"])
def test_bode_legend_covers_no_margin_point(box: ModelRanges) -> None:
    from ev3drive.model.loop import analyze_feedback
    from ev3drive.plots.paper import paper_bode

    lab = LabParams()
    kc = feasible_kc_interval(box, FeedbackSpecs.from_lab(lab)).recommended_kc
    family = [analyze_feedback(k, box.km0, box.tm0_s, lab.ts_s)
              for k in sorted({1.0, 2.0, kc, 2 * kc})]
    fig = paper_bode(family, kc)
    assert _legends(fig) and [p[0] for p in marked_points(fig)]  # the PM dot is drawn
    assert covered_marks(fig) == []


def test_feasible_region_legend_covers_neither_the_rule_nor_the_best_point() -> None:
    from ev3drive.design.families import family_from_box
    from ev3drive.design.region import feasible_region
    from ev3drive.plots.region import fig_feasible_region

    specs = FeedbackSpecs()
    base = family_from_box("lead", LAB_MODEL_BOX, specs)
    # a 4 x 4 grid around the lead rule's design, crossing the ramp and saturation edges
    region = feasible_region(base, LAB_MODEL_BOX, specs, x_values=[6.0, 12.0, 24.0, 35.0],
                             y_values=[2.9, 3.3, 3.8, 4.6])
    fig = fig_feasible_region(region)
    assert _legends(fig) and len(marked_points(fig)) == 2  # the star and the circle
    assert covered_marks(fig) == []


@pytest.mark.parametrize("delays", [[0], [0, 1]])
def test_pass_rate_map_marks_are_clear_of_any_legend(delays: list[int]) -> None:
    from ev3drive.plots.certmap import plot_pass_rate_map
    from ev3drive.plots.paper import paper_pass_rate_map
    from ev3drive.validate.passmap import PassRateMap

    ts_s = [0.005, 0.01]
    failed = [[[4, 0, 1, 0], [4, 0, 0, 2]], [[4, 0, 4, 4], [4, 4, 4, 4]]][:len(delays)]
    worst = [[[0.5] * 4 for _ in ts_s] for _ in delays]
    m = PassRateMap.from_dict({
        "kind": "ev3drive.map", "kc": [3.0, 3.5, 4.0, 4.5], "ts_s": ts_s, "delays": delays,
        "robots": 4, "seed": 3, "failed": failed,
        "worst": {s: worst for s in ("stable", "ramp_error", "no_saturation")},
        "limits": {"stable": 4.0, "ramp_error": 10.5, "no_saturation": 100.0},
        "population": {"description": "class robots", "parameters": [
            {"name": "battery_v", "law": "uniform", "low": 7.0, "high": 8.0}]}}, "m.json")
    paper = paper_pass_rate_map(m, kc=3.5, ts_s=0.005)
    assert len(marked_points(paper)) == len(delays)  # the design's star, in every panel
    assert covered_marks(paper) == []
    assert covered_marks(plot_pass_rate_map(m)) == []


def test_fit_legend_covers_no_marked_point() -> None:
    from ev3drive.ident.data import IdentData
    from ev3drive.ident.fit import identify
    from ev3drive.plots.paper import paper_fit
    from ev3drive.sim.config import SimConfig
    from ev3drive.sim.run import simulate

    fit = identify(IdentData.from_sim(simulate(SimConfig(mode="identify"))), fit_delay=False)
    fig = paper_fit(fit)
    assert _legends(fig)
    assert covered_marks(fig) == []
    # the legend names what is drawn: both wheels measured and the fitted model
    labels = [t.get_text() for lg in _legends(fig) for t in lg.get_texts()]
    assert labels == ["left, measured", "right, measured", "fitted G(s)"]


def test_every_marked_line_is_a_line2d() -> None:
    # what the check reads: markers of plotted lines, not of legend handles
    fig = Figure()
    ax = fig.subplots()
    ax.legend(handles=[Line2D([], [], marker="*", ls="none", label="handle only")])
    _drawn(fig)
    assert marked_points(fig) == []
