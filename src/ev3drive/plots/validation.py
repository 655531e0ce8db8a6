"""Figures of the validation on the detailed robot: specs, paths, model comparison, robustness."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ev3drive.plots.common import new_figure
from ev3drive.plots.sim import plot_xy
from ev3drive.validate.detailed_vs_linear import ModelComparison, PathStudy
from ev3drive.validate.verify import RobustnessResult, Verification

__all__ = ["plot_verification", "plot_paths", "plot_model_comparison", "plot_robustness"]

_COL = {"left": "tab:blue", "right": "tab:orange"}


def plot_verification(v: Verification) -> Figure:
    """Triangle run (error and command with the limits) and ramp run (error with the limit)."""
    fig, axes = new_figure(3, 1, sharex=False, height_in=7.0)
    tri, rmp = v.triangle, v.ramp
    lim = {c.spec: c.limit for c in v.checks}
    for w, name in enumerate(("left", "right")):
        axes[0].plot(tri.time_s, tri.ref_deg[:, w] - tri.angle_deg[:, w], color=_COL[name],
                     lw=0.9, label=f"{name}")
        axes[1].plot(tri.time_s, tri.controller_pct[:, w], color=_COL[name], lw=0.9,
                     label=name)
        axes[2].plot(rmp.time_s, rmp.ref_deg[:, w] - rmp.angle_deg[:, w], color=_COL[name],
                     lw=0.9, label=name)
    axes[0].set_ylabel("error (deg)")
    axes[0].set_title(f"{v.controller} on the detailed robot: triangle reference "
                      f"({'PASS' if v.passed else 'FAIL'})")
    for y in (100, -100):
        axes[1].axhline(y, color="tab:red", ls=":", lw=1)
    axes[1].set_ylabel("command (%)")
    axes[2].axhline(lim["ramp_error"], color="tab:red", ls=":", lw=1, label="spec limit")
    axes[2].axhline(-lim["ramp_error"], color="tab:red", ls=":", lw=1)
    axes[2].set_ylabel("ramp error (deg)")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def plot_paths(study: PathStudy) -> Figure:
    """XY paths of open loop and feedback, without and with the disturbance."""
    names = list(study.runs)
    return plot_xy([study.runs[n] for n in names], labels=names)


def plot_model_comparison(cmp: ModelComparison) -> Figure:
    """Detailed robot vs G(s): angle difference and commands, and the effect shares."""
    fig, axes = new_figure(3, 1, height_in=7.5)
    r = cmp.detailed
    t = r.time_s
    for w, name in enumerate(("left", "right")):
        axes[0].plot(t, r.angle_deg[:, w] - cmp.linear_angle_deg, color=_COL[name], lw=0.9,
                     label=f"detailed {name} - G(s)")
        axes[1].plot(t, r.controller_pct[:, w], color=_COL[name], lw=0.9,
                     label=f"detailed {name}")
    axes[1].plot(t, cmp.linear_command_pct, "k--", lw=0.8, label="on G(s)")
    axes[0].set_ylabel("angle difference (deg)")
    axes[0].set_title(f"{cmp.controller}: detailed robot vs G(s) "
                      f"(Km0={cmp.km0:.3g}, Tm0={cmp.tm0_s:.3g} s)")
    axes[1].set_ylabel("command (%)")
    axes[1].set_xlabel("time (s)")
    effects = sorted(cmp.effects, key=lambda e: e.share_pct)
    rest = max(0.0, 100.0 - sum(e.share_pct for e in effects))
    names = ["the rest: one (Km0, Tm0) for a changing motor, interactions"]
    names += [e.name for e in effects]
    axes[2].barh(names, [rest] + [e.share_pct for e in effects],
                 color=["0.8"] + ["0.5"] * len(effects))
    axes[2].set_xlabel("share of the RMS difference removed by taking the effect out (%)")
    for ax in axes[:2]:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    return fig


def plot_robustness(rob: RobustnessResult, title: str) -> Figure:
    """Distribution of each spec's measured value over the robots, with the limits."""
    specs = ("stable", "ramp_error", "no_saturation")
    fig, axes = new_figure(1, 3, width_in=10.0, height_in=3.5)
    for ax, spec in zip(axes, specs, strict=True):
        vals = np.array([max(c.measured for c in cs if c.spec == spec) for cs in rob.checks])
        lim = next(c.limit for c in rob.checks[0] if c.spec == spec)
        finite = vals[np.isfinite(vals)]
        ax.hist(finite, bins=30, color="0.55")
        ax.axvline(lim, color="tab:red", ls=":", label="limit")
        ax.set_title(f"{spec} ({int(np.sum(vals >= lim))} fail)", fontsize=9)
        ax.set_xlabel(next(c.unit for c in rob.checks[0] if c.spec == spec))
        ax.legend(fontsize=7)
    fig.suptitle(f"{title}: {len(rob.variants)} robots")
    return fig
