"""The feasible-region map of ``ev3drive design --controller FAMILY --region``."""

from __future__ import annotations

import numpy as np
from matplotlib import ticker
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ev3drive.design.region import AXIS_LABELS, FeasibleRegion
from ev3drive.plots.certmap import feasible_outline
from ev3drive.plots.common import new_figure

__all__ = ["SPEC_COLOURS", "fig_feasible_region"]

#: One colour per spec, for the region's edges and their labels.
SPEC_COLOURS: dict[str, str] = {"stability": "tab:red", "ramp": "tab:blue",
                                "saturation": "tab:orange"}
#: The headroom colour scale is clipped here (a fraction: -0.5 = 50 % past a limit).
_CLIP = 0.5


def _log_edges(v: np.ndarray) -> np.ndarray:
    """Cell edges around log-spaced centres (geometric midpoints)."""
    lv = np.log(v)
    mid = 0.5 * (lv[1:] + lv[:-1])
    return np.exp(np.concatenate([[2 * lv[0] - mid[0]], mid, [2 * lv[-1] - mid[-1]]]))


def fig_feasible_region(region: FeasibleRegion) -> Figure:
    """Headroom over the two parameters, the feasible region outlined in black, each edge
    drawn in the colour of the spec that closes the region there, the rule's design (star)
    and the grid's best point (circle)."""
    fig, ax = new_figure(1, 1, width_in=7.5, height_in=5.6)
    xe, ye = _log_edges(region.x), _log_edges(region.y)
    h = np.clip(np.nan_to_num(region.headroom, neginf=-_CLIP), -_CLIP, _CLIP)
    mesh = ax.pcolormesh(xe, ye, h, cmap="RdYlGn", vmin=-_CLIP, vmax=_CLIP, shading="flat")
    cb = fig.colorbar(mesh, ax=ax)
    cb.set_label("smallest headroom over the box (clipped at +-50 %)")
    for (x0, y0), (x1, y1) in feasible_outline(region.feasible):
        ax.plot([xe[x0], xe[x1]], [ye[y0], ye[y1]], color="black", lw=2.4,
                solid_capstyle="round", zorder=3)
    handles = [Line2D([], [], color="black", lw=2.4, label="feasible region (all specs)")]
    for spec, edges in region.edges().items():
        if not edges:
            continue
        colour = SPEC_COLOURS[spec]
        for i, j, i2, j2 in edges:
            # the shared side of cell (i, j) and its infeasible neighbour (i2, j2)
            if i == i2:
                xs = [xe[max(j, j2)]] * 2
                ys = [ye[i], ye[i + 1]]
            else:
                xs = [xe[j], xe[j + 1]]
                ys = [ye[max(i, i2)]] * 2
            ax.plot(xs, ys, color=colour, lw=1.4, zorder=4)
        # the label sits at the middle edge of the spec's stretch of the outline
        i, j, i2, j2 = edges[len(edges) // 2]
        ax.annotate(spec, (float(np.sqrt(region.x[j] * region.x[j2])),
                           float(np.sqrt(region.y[i] * region.y[i2]))),
                    color=colour, fontsize=9, fontweight="bold", ha="center", va="center",
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": colour,
                          "alpha": 0.85}, zorder=5)
        handles.append(Line2D([], [], color=colour, lw=1.4, label=f"edge bound by {spec}"))
    bx, by = region.base_xy
    ax.plot([bx], [by], marker="*", ms=13, color="white", mec="black", zorder=6, ls="none")
    handles.append(Line2D([], [], marker="*", ms=11, color="white", mec="black", ls="none",
                          label="the family's rule"))
    px, py, ph = region.best()
    ax.plot([px], [py], marker="o", ms=8, mfc="none", mec="black", mew=1.6, zorder=6)
    handles.append(Line2D([], [], marker="o", ms=7, mfc="none", mec="black", ls="none",
                          label=f"best grid point ({100 * ph:.1f} %)"))
    ax.set_xscale("log")
    ax.set_yscale("log")
    plain = ticker.FuncFormatter(lambda v, _: f"{v:.3g}")  # 30, not 3 x 10^1
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(plain)
        axis.set_minor_formatter(plain)
    ax.set_xlim(xe[0], xe[-1])
    ax.set_ylim(ye[0], ye[-1])
    ax.set_xlabel(AXIS_LABELS[region.x_name])
    ax.set_ylabel(AXIS_LABELS[region.y_name])
    sp = region.specs
    ok = region.feasible
    ax.set_title(f"{region.family}: feasible in {int(ok.sum())} of {ok.size} points "
                 f"(Ts {1e3 * sp.ts_s:g} ms, delay {sp.delay_samples})", fontsize=10)
    ax.legend(handles=handles, loc="upper right", fontsize=8, framealpha=0.85)
    return fig
