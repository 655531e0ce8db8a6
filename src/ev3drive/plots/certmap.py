"""The pass-rate map of ``ev3drive map``: a heat map per delay with the feasible region outlined."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ev3drive.plots.common import new_figure
from ev3drive.validate.passmap import PassRateMap

__all__ = ["plot_pass_rate_map", "feasible_outline", "cell_edges", "cell_index",
           "PASS_RATE_CMAP",
           "pass_rate_colors", "pass_rate_scale"]

#: The colour map of pass rates 0 to 1 (map.png and the studio's map).
PASS_RATE_CMAP = "viridis"


def pass_rate_colors(rate: np.ndarray) -> list[list[str]]:
    """The ``#rrggbb`` colour of each pass rate of a 2-D array, as map.png paints it."""
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    cmap = colormaps[PASS_RATE_CMAP]
    return [[to_hex(cmap(float(v))) for v in row] for row in np.atleast_2d(rate)]


def pass_rate_scale(n: int = 11) -> list[tuple[float, str]]:
    """The colour scale of the pass rate: ``n`` stops ``(rate, #rrggbb)`` from 0 to 1 (the
    colour bar of map.png, for a page to draw)."""
    rates = np.linspace(0.0, 1.0, n)
    return [(float(r), c) for r, c in zip(rates, pass_rate_colors(rates[None, :])[0],
                                          strict=True)]


def cell_edges(v: np.ndarray) -> np.ndarray:
    """Cell edges around centres ``v`` (midpoints; half a step beyond the ends; a single
    centre gets +/-10 %, or +/-0.5 at 0). The studio draws the map on the same cells."""
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5]) if v[0] == 0 else v[0] * np.array([0.9, 1.1])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def cell_index(edges: np.ndarray, v: float) -> int | None:
    """The cell between ``edges`` (:func:`cell_edges`) that holds ``v``, or None outside them
    (a value on an inner edge is in the cell above it, the last edge in the last cell)."""
    if not edges[0] <= v <= edges[-1]:
        return None
    return int(min(np.searchsorted(edges, v, side="right") - 1, edges.size - 2))


def feasible_outline(mask: np.ndarray) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """The boundary of the ``True`` cells of a 2-D mask (rows = y, columns = x), as unit
    segments between grid corners ``(column edge, row edge)``.

    A segment is drawn wherever a feasible cell meets an infeasible one or the grid's border,
    so the outline follows the cells exactly (a contour would cut corners between them).
    """
    m = np.pad(np.asarray(mask, dtype=bool), 1)
    segs = []
    for r, c in zip(*np.nonzero(m), strict=True):
        y, x = r - 1, c - 1
        if not m[r - 1, c]:
            segs.append(((x, y), (x + 1, y)))
        if not m[r + 1, c]:
            segs.append(((x, y + 1), (x + 1, y + 1)))
        if not m[r, c - 1]:
            segs.append(((x, y), (x, y + 1)))
        if not m[r, c + 1]:
            segs.append(((x + 1, y), (x + 1, y + 1)))
    return segs


def plot_pass_rate_map(m: PassRateMap) -> Figure:
    """Pass rate over Kc (x) and Ts (y), one panel per delay; every robot passes inside the
    black outline."""
    n = len(m.delays)
    fig, axes = new_figure(n, 1, height_in=max(2.6, 2.4 * n), squeeze=False)
    xe, ye = cell_edges(m.kc), cell_edges(m.ts_s * 1e3)
    mesh = None
    for d, delay in enumerate(m.delays):
        ax = axes[d, 0]
        mesh = ax.pcolormesh(xe, ye, m.pass_rate[d], cmap=PASS_RATE_CMAP, vmin=0.0, vmax=1.0,
                             shading="flat")
        for (x0, y0), (x1, y1) in feasible_outline(m.feasible[d]):
            ax.plot([xe[x0], xe[x1]], [ye[y0], ye[y1]], color="black", lw=1.6,
                    solid_capstyle="round")
        n_ok = int(m.feasible[d].sum())
        ax.set_title(f"delay {delay} sample{'s' if delay != 1 else ''}: every one of "
                     f"{m.robots} robots passes in {n_ok} of {m.feasible[d].size} cells "
                     "(outlined)", fontsize=9)
        ax.set_ylabel("Ts (ms)")
        ax.set_yticks(m.ts_s * 1e3)
    axes[-1, 0].set_xlabel("Kc (%/deg)")
    if mesh is not None:
        fig.colorbar(mesh, ax=axes[:, 0].tolist(), label="pass rate")
    return fig
