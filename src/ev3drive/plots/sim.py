"""Figures of simulation runs: the lab's scopes and the robot's XY path."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ev3drive.plots.common import new_figure, save_figure
from ev3drive.sim.results import SimResult

__all__ = ["plot_angles", "plot_commands", "plot_xy", "plot_sync_xy", "run_title", "write_run",
           "write_scopes", "write_sync_xy"]

_WHEELS = ("left", "right")
_COLORS = {"left": "tab:blue", "right": "tab:orange"}


def run_title(result: SimResult) -> str:
    """A short title naming the run's scenario and key parameters."""
    c = result.config
    lab = c.lab
    parts = [c.mode]
    if c.mode == "identify":
        parts.append(f"Vm={lab.vm_pct:g} %, SqWaveFreq={lab.sq_wave_freq_hz:.3g} Hz")
    elif c.mode == "open-loop":
        parts.append(f"Km0={lab.km0:g}, Tm0={lab.tm0_s:g} s, To={lab.to_s:g} s")
    else:
        parts.append(f"Kc={lab.kc:g} %/deg")
    parts.append(f"Ts={lab.ts_s * 1e3:g} ms")
    if c.disturbance:
        parts.append("disturbance on")
    return ", ".join(parts)


def plot_angles(result: SimResult) -> Figure:
    """The 'motor angles' scope: measured (encoder) vs modelled G(s), per wheel, with reference.

    Parameters
    ----------
    result : SimResult
        A run.

    Returns
    -------
    Figure
    """
    fig, axes = new_figure(2, 1, sharex=True, height_in=6.0,
                           margins={"left": 0.1, "right": 0.97, "bottom": 0.08, "top": 0.94,
                                    "hspace": 0.08})
    t = result.time_s
    lab = result.config.lab
    for ax, (w, name) in zip(axes, enumerate(_WHEELS), strict=True):
        ax.plot(t, result.angle_deg[:, w], color=_COLORS[name], label=f"measured ({name})")
        ax.plot(t, result.model_angle_deg[:, w], "k--", lw=1.0,
                label=f"model G(s), Km={lab.km:g}, Tm={lab.tm_s:g} s")
        if result.config.mode != "identify":
            ax.plot(t, result.ref_deg[:, w], color="0.6", lw=1.0, label="reference")
        ax.set_ylabel(f"{name} angle (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"Motor angles: {run_title(result)}", fontsize=10)
    return fig


def plot_commands(result: SimResult) -> Figure:
    """The 'motor voltages' scope: controller output and applied command (%), with the limits."""
    fig, ax = new_figure(height_in=4.0, margins={"left": 0.1, "right": 0.97, "bottom": 0.12,
                                                 "top": 0.92})
    t = result.time_s
    lim = result.config.robot.firmware.command_limit_pct
    for w, name in enumerate(_WHEELS):
        ax.plot(t, result.controller_pct[:, w], color=_COLORS[name], lw=1.0,
                label=f"controller output ({name})")
        ax.step(t, result.command_pct[:, w], where="post", color=_COLORS[name], lw=0.6,
                alpha=0.6, label=f"applied, integer ({name})")
    for y in (lim, -lim):
        ax.axhline(y, color="tab:red", ls=":", lw=1.0)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("motor command (% of supply)")
    # 10 pt: the open-loop title with the pushes is wider than the figure at 12
    # (tests/test_figure_layout.py)
    ax.set_title(f"Motor voltages: {run_title(result)}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_xy(results: SimResult | Sequence[SimResult], labels: Sequence[str] | None = None
            ) -> Figure:
    """The robot's XY path for one or several runs (equal axes, start and end marked)."""
    runs = [results] if isinstance(results, SimResult) else list(results)
    labels = list(labels) if labels is not None else [run_title(r) for r in runs]
    fig, ax = new_figure(width_in=7.0, height_in=5.0)
    for r, lab in zip(runs, labels, strict=True):
        x, y = r.x_m * 100, r.y_m * 100
        turn = float(np.max(np.abs(r.heading_deg))) if r.heading_deg.size else 0.0
        (line,) = ax.plot(x, y, label=f"{lab} (turns up to {turn:.1f} deg, ends at "
                                      f"{r.heading_deg[-1]:+.1f} deg)")
        ax.plot(x[-1], y[-1], "o", color=line.get_color())
    ax.plot([0], [0], "k+", ms=10)
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Robot path (XY)")
    if not np.all(np.isfinite(runs[0].x_m)):
        ax.text(0.5, 0.5, "run diverged", transform=ax.transAxes, ha="center", color="red")
    return fig


def plot_sync_xy(without: SimResult, with_sync: SimResult, kp: float, ki: float = 0.0
                 ) -> Figure:
    """The path before and after the synchronisation layer: the same run without it and with
    ``kp``/``ki``. Top: the XY path (equal axes); bottom: the lateral deviation y against
    time in mm, where the difference shows (millimetres on a path of tens of centimetres)."""
    fig, (ax, ay) = new_figure(2, 1, width_in=7.0, height_in=6.4,
                               gridspec_kw={"height_ratios": [1.2, 1.0]})
    gains = f"kp {kp:.4g} %/deg" + (f", ki {ki:.4g} %/(deg s)" if ki else "")
    for r, lab, colour in ((without, "without sync", "tab:red"),
                           (with_sync, f"with sync, {gains}", "tab:green")):
        pe = 1e3 * float(np.max(np.abs(r.y_m)))
        label = f"{lab}: max |y| {pe:.2f} mm, ends at {r.heading_deg[-1]:+.2f} deg"
        ax.plot(r.x_m * 100, r.y_m * 100, color=colour, label=label)
        ax.plot(r.x_m[-1] * 100, r.y_m[-1] * 100, "o", color=colour)
        ay.plot(r.time_s, 1e3 * r.y_m, color=colour, lw=1.2)
    ax.plot([0], [0], "k+", ms=10)
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", framealpha=0.85)
    push = ", SW5 pushes on" if without.config.disturbance else ""
    ax.set_title(f"Robot path with and without wheel synchronisation{push}", fontsize=10)
    ay.axhline(0.0, color="black", lw=0.8)
    ay.set_xlabel("t (s)")
    ay.set_ylabel("lateral deviation y (mm)")
    ay.grid(True, alpha=0.3)
    return fig


def write_run(result: SimResult, out_dir: Path, *, figures: bool = True,
              formats: Sequence[str] = ("png",)) -> list[Path]:
    """Write a run's CSV, sidecar and scope figures into ``out_dir``; return the paths."""
    paths = list(result.write_csv(Path(out_dir) / f"{result.stem}.csv"))
    if figures:
        paths += write_scopes(result, out_dir, formats)
    return paths


def write_scopes(result: SimResult, out_dir: Path, formats: Sequence[str] = ("png",), *,
                 part: int = 0, parts: int = 1) -> list[Path]:
    """Write a run's scope figures (angles, voltages, XY path); return the paths.

    With ``parts`` > 1 only the ``part``-th of ``parts`` consecutive shares is drawn (the first
    share the smallest), so that processes drawing the shares side by side return the paths in
    the order of one call.
    """
    stem = result.stem
    scopes = ((plot_angles, "angles"), (plot_commands, "voltages"), (plot_xy, "xy"))
    paths: list[Path] = []
    for plot, name in scopes[part * len(scopes) // parts:(part + 1) * len(scopes) // parts]:
        paths += save_figure(plot(result), Path(out_dir) / f"{stem}_{name}", formats)
    return paths


def write_sync_xy(without: SimResult, with_sync: SimResult, kp: float, path: Path,
                  formats: Sequence[str] = ("png",)) -> list[Path]:
    """Write :func:`plot_sync_xy` of the two runs as ``path``; return the paths."""
    return save_figure(plot_sync_xy(without, with_sync, kp), path, formats)
