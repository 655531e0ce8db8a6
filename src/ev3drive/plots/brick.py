"""A run on the brick beside its simulation: angles, command, ramp error, loop times."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ev3drive.plots.common import new_figure, save_figure

__all__ = ["write_beside_figure", "write_report_beside_figure"]


def write_beside_figure(path: str | Path, *, ts_s: float, real_t_s: np.ndarray,
                        real_ref_deg: np.ndarray, real_angle_deg: np.ndarray,
                        real_command_pct: np.ndarray, real_period_s: np.ndarray,
                        sim_t_s: np.ndarray | None = None,
                        sim_angle_deg: np.ndarray | None = None,
                        sim_command_pct: np.ndarray | None = None,
                        title: str = "") -> Path:
    """Draw the real run (solid) beside the simulated one (dashed) and save ``path`` (PNG).

    Panels: encoder angles and reference, deg; command, %; reference minus angle, deg; the
    histogram of the measured loop periods, ms, with Ts marked. Arrays of shape (K, 2) are
    (left, right); the simulated ones may be None (nothing simulated).
    """
    fig, axes = new_figure(2, 2, width_in=10.0, height_in=6.5)
    ax_a, ax_c, ax_e, ax_h = axes.ravel()
    colours = ("tab:blue", "tab:orange")
    ax_a.plot(real_t_s, real_ref_deg[:, 0], color="0.4", lw=1.0, label="reference")
    for w, name in enumerate(("left", "right")):
        ax_a.plot(real_t_s, real_angle_deg[:, w], color=colours[w], lw=1.0,
                  label=f"{name} (brick)")
        ax_c.plot(real_t_s, real_command_pct[:, w], color=colours[w], lw=0.8,
                  label=f"{name} (brick)")
        ax_e.plot(real_t_s, real_ref_deg[:, w] - real_angle_deg[:, w], color=colours[w], lw=0.8,
                  label=f"{name} (brick)")
        if sim_t_s is not None and sim_angle_deg is not None and sim_command_pct is not None:
            n = min(sim_t_s.size, sim_angle_deg.shape[0])
            ax_a.plot(sim_t_s[:n], sim_angle_deg[:n, w], color=colours[w], lw=1.0, ls="--",
                      label=f"{name} (simulated)")
            ax_c.plot(sim_t_s[:n], sim_command_pct[:n, w], color=colours[w], lw=0.8, ls="--",
                      label=f"{name} (simulated)")
            ref_sim = np.interp(sim_t_s[:n], real_t_s, real_ref_deg[:, w])
            ax_e.plot(sim_t_s[:n], ref_sim - sim_angle_deg[:n, w], color=colours[w], lw=0.8,
                      ls="--", label=f"{name} (simulated)")
    ax_a.set(xlabel="time, s", ylabel="angle, deg", title="encoder angles")
    ax_c.set(xlabel="time, s", ylabel="command, %", title="command")
    ax_e.set(xlabel="time, s", ylabel="error, deg", title="reference - angle")
    _loop_times(ax_h, real_period_s, ts_s, bins=40, label=f"Ts = {1e3 * ts_s:g} ms")
    ax_h.set(xlabel="loop period, ms", ylabel="samples", title="measured loop times (brick)")
    for ax in (ax_a, ax_c, ax_e, ax_h):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path)[0]


def write_report_beside_figure(path: str | Path, *, ts_s: float, real_t_s: np.ndarray,
                               real_ref_deg: np.ndarray, real_angle_deg: np.ndarray,
                               real_period_s: np.ndarray, sim_t_s: np.ndarray | None = None,
                               sim_angle_deg: np.ndarray | None = None) -> Path:
    """The report's figure of the same run, drawn at its printed size
    (:mod:`ev3drive.plots.paper`) at half the text width, so that it shares a row with the
    simulated validation's figure in section IV: reference minus angle (the brick solid, the
    simulation dashed) and the measured loop times. The command's peak is in the text."""
    from ev3drive.plots.paper import _DPI, HALF_WIDTH_IN, _fig, _fig_legend

    fig, axes = _fig(1, 2, HALF_WIDTH_IN, 2.0)
    ax_e, ax_h = axes[0]
    colours = ("tab:blue", "tab:orange")
    for w, name in enumerate(("left", "right")):
        ax_e.plot(real_t_s, real_ref_deg[:, w] - real_angle_deg[:, w], color=colours[w],
                  lw=0.8, label=f"{name}, brick")
        if sim_t_s is not None and sim_angle_deg is not None:
            n = min(sim_t_s.size, sim_angle_deg.shape[0])
            ref_sim = np.interp(sim_t_s[:n], real_t_s, real_ref_deg[:, w])
            ax_e.plot(sim_t_s[:n], ref_sim - sim_angle_deg[:n, w], color=colours[w], lw=0.8,
                      ls="--", label=f"{name}, simulated")
    _loop_times(ax_h, real_period_s, ts_s, bins=30, lw=0.8)
    ax_e.set(xlabel="time (s)", ylabel="reference - angle (deg)")
    ax_h.set(xlabel="loop period (ms)", ylabel="samples")
    _fig_legend(fig, ax_e, ncols=2)
    return save_figure(fig, path, ("png",), dpi=_DPI, print_width_in=fig.get_figwidth())[0]


def _loop_times(ax: Any, real_period_s: np.ndarray, ts_s: float, *, bins: int,
                **line: Any) -> None:
    """The histogram of the measured loop periods (ms) with Ts marked (``line``: its style)."""
    periods_ms = 1e3 * np.asarray(real_period_s)[1:]
    if periods_ms.size:
        # at least +/-10 % of Ts wide: a clock that keeps time to the nanosecond is one bar
        lo = min(float(periods_ms.min()), 0.9e3 * ts_s)
        hi = max(float(periods_ms.max()), 1.1e3 * ts_s)
        ax.hist(periods_ms, bins=bins, range=(lo, hi), color="tab:green")
    ax.ticklabel_format(axis="x", useOffset=False)
    ax.axvline(1e3 * ts_s, color="k", ls=":", **line)
