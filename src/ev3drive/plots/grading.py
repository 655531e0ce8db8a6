"""The class summary figure of ``ev3drive grade``: the Kc choices over the feasible interval
and the histogram of the binding margins."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ev3drive.plots.common import new_figure

__all__ = ["plot_grade_summary"]

_COLOURS = {"pass": "tab:green", "fail": "tab:red"}


def plot_grade_summary(summary: Mapping[str, Any]) -> Figure:
    """Two panels from :func:`ev3drive.lab.grading.class_summary`.

    Left: each submitted Kc (a dot, green when the design passes every robot) against the
    feasible interval of the handout's box under the instructor's conditions (shaded) and
    the recommended gain. Right: the histogram of each design's smallest relative margin over
    the population (below 0: some robot fails).
    """
    fig, (ax_kc, ax_m) = new_figure(1, 2, width_in=10.0, height_in=3.6)
    fk = summary.get("feasible_kc") or {}
    lo, hi, rec = fk.get("kc_min"), fk.get("kc_max"), fk.get("recommended")
    if lo is not None and hi is not None:
        ax_kc.axvspan(lo, hi, color="tab:green", alpha=0.15,
                      label=f"feasible over the box: {lo:.3g} to {hi:.3g}")
    if rec is not None:
        ax_kc.axvline(rec, color="tab:green", ls="--", lw=1, label=f"recommended {rec:.3g}")
    kcs = summary.get("kc_choices") or []
    for i, k in enumerate(sorted(kcs, key=lambda k: k["kc"])):
        ax_kc.plot(k["kc"], i % 5, "o", color=_COLOURS.get(k["status"], "0.4"))
    ax_kc.set_yticks([])
    ax_kc.set_ylim(-0.5, 7.0)  # the dots in rows 0-4, the legend above them
    ax_kc.set_xlabel("Kc submitted, %/deg")
    ax_kc.set_title(f"{len(kcs)} gains (green: every robot passes)", fontsize=9)
    ax_kc.legend(fontsize=7)
    margins = np.array([m["relative_margin"] for m in summary.get("margins") or []], float)
    if margins.size:
        ax_m.hist(100 * np.clip(margins, -1.0, 1.0), bins=min(20, max(5, margins.size)),
                  color="0.55")
    ax_m.axvline(0.0, color="tab:red", ls=":", label="a robot fails below 0")
    ax_m.set_ylim(0, max(1, int(np.histogram(100 * np.clip(margins, -1, 1), bins=min(
        20, max(5, margins.size)))[0].max()) if margins.size else 1) * 1.3)
    ax_m.set_xlabel("smallest margin over the robots, % of the limit")
    ax_m.set_ylabel("designs")
    ax_m.set_title(f"{margins.size} designs graded", fontsize=9)
    ax_m.legend(fontsize=7)
    fig.suptitle(f"{summary.get('submissions', 0)} submissions: {summary.get('passed', 0)} "
                 f"pass, {summary.get('failed', 0)} fail, {summary.get('unreadable', 0)} "
                 "unreadable")
    return fig
