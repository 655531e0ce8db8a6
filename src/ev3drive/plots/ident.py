"""Figures of identification: measured vs model, residuals, the sweep, and the mismatch account.

Every function takes result objects of :mod:`ev3drive.ident`, :mod:`ev3drive.sweep` or
:mod:`ev3drive.mismatch` and returns a matplotlib ``Figure`` (save it with
:func:`~ev3drive.plots.common.save_figure`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

# The fit's result types are imported at run time, not only for the annotations: a figure
# process of `ev3drive identify` (apps/figure_worker.py) imports this module while the
# command computes, so the results it is then sent unpickle without importing their modules
# (scipy among them). The sweep's and the fidelity's would bring the simulator's calibration
# too, for commands that draw few figures late: for the annotations only.
from ev3drive.ident.fit import CompareResult, IdentResult
from ev3drive.ident.mismatch import MismatchReport
from ev3drive.plots.common import new_figure, save_figure

if TYPE_CHECKING:
    from ev3drive.ident.crossval import CrossValidation
    from ev3drive.ident.fidelity import Fidelity
    from ev3drive.ident.sweep import SweepResult

__all__ = ["plot_compare", "plot_cross_validation", "plot_fidelity", "plot_fit", "plot_sweep",
           "plot_mismatch", "write_figure"]

_COLORS = {"left": "tab:blue", "right": "tab:red"}


def _color(wheel: str, i: int) -> str:
    return _COLORS.get(wheel, f"C{i}")


def plot_compare(cmp: CompareResult) -> Figure:
    """Measured and modelled angles of every wheel for a by-hand (Km, Tm), and the residuals.

    Parameters
    ----------
    cmp : CompareResult
        From :func:`ev3drive.ident.compare` (the measured angle is model + residual).
    """
    fig, axes = new_figure(2, 1, height_in=6.0, sharex=True)
    model = np.asarray(cmp.model_angle_deg)
    meas = model + np.asarray(cmp.residual_deg)
    t = np.asarray(cmp.time_s)
    for i, w in enumerate(cmp.wheels):
        c = _color(w, i)
        axes[0].plot(t, meas[:, i], color=c, lw=1.2, label=f"{w} measured")
        axes[0].plot(t, model[:, i], color=c, lw=1.0, ls="--",
                     label=f"{w} model (fit {cmp.fit_pct[i]:.1f} %)")
        axes[1].plot(t, meas[:, i] - model[:, i], color=c, lw=0.8, label=w)
    axes[0].set_title(f"Motor angles: G(s) = {cmp.km:g}/(s({cmp.tm_s:g}s+1)) by hand")
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(fontsize=8, ncols=2)
    axes[1].set_ylabel("measured - model (deg)")
    axes[1].set_xlabel("time (s)")
    axes[1].axhline(0, color="k", lw=0.5)
    axes[1].legend(fontsize=8)
    return fig


def plot_fidelity(fid: Fidelity) -> Figure:
    """Measured and simulated angle, and their speeds, of one wheel of a real log.

    Parameters
    ----------
    fid : Fidelity
        From :func:`ev3drive.ident.fidelity.replay_fidelity`.
    """
    from ev3drive.ident.fidelity import SPEED_HALF_WINDOW_S

    t = np.asarray(fid.time_s)
    meas, sim = np.asarray(fid.measured_deg), np.asarray(fid.simulated_deg)
    fig, axes = new_figure(2, 1, height_in=6.0, sharex=True)
    axes[0].plot(t, meas, color="k", lw=1.2, label=f"{fid.wheel} measured")
    axes[0].plot(t, sim, color="C1", lw=1.0, ls="--",
                 label=f"simulated (fit {fid.angle_fit_pct:.1f} %)")
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, fid.measured_speed_deg_s, color="k", lw=1.0, label="measured")
    axes[1].plot(t, fid.simulated_speed_deg_s, color="C1", lw=1.0, ls="--",
                 label=f"simulated (fit {fid.speed_fit_pct:.1f} %)")
    for sg in fid.segments:
        axes[1].axvspan(sg.start_s, sg.end_s, color="0.9", lw=0, zorder=0)
    axes[1].set_ylabel(f"speed (deg/s, +/-{1000 * SPEED_HALF_WINDOW_S:g} ms difference)")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=8)
    return fig


def plot_cross_validation(cv: CrossValidation) -> Figure:
    """Angle and speed fit figure of each log, replayed on the robot fitted to all the logs
    and (leave-one-out) on the robot fitted to the others.

    Parameters
    ----------
    cv : CrossValidation
        From :func:`ev3drive.ident.crossval.calibrate_and_cross_validate`.
    """
    names = [Path(p.source).name or f"log {i + 1}" for i, p in enumerate(cv.in_sample)]
    x = np.arange(len(names))
    fig, axes = new_figure(1, 2, width_in=9.0, height_in=4.0, sharey=True)
    series = [("fitted on all", cv.in_sample, "C0")]
    if cv.left_out:
        series.append(("left out (predicted)", cv.left_out, "C1"))
    w = 0.8 / len(series)
    for ax, what, attr in ((axes[0], "angle", "angle_fit_pct"),
                           (axes[1], "speed", "speed_fit_pct")):
        for k, (label, preds, color) in enumerate(series):
            vals = [getattr(p, attr) for p in preds]
            ax.bar(x + (k - (len(series) - 1) / 2) * w, vals, w, color=color, label=label)
        ax.set_xticks(x, names, rotation=20, ha="right", fontsize=8)
        ax.set_title(f"{what} fit figure (%)")
        ax.axhline(0, color="k", lw=0.5)
        ax.legend(fontsize=8, loc="lower right")
    axes[0].set_ylabel("fit figure (%)")
    top = max([100.0] + [p.angle_fit_pct for p in cv.in_sample])
    low = min([0.0] + [getattr(p, a) for _, ps, _ in series for p in ps
                       for a in ("angle_fit_pct", "speed_fit_pct")])
    axes[0].set_ylim(max(low, -100.0) - 5.0, top + 5.0)
    return fig


def _shade_left_out(axes: Any, spans: list[tuple[float, float]]) -> None:
    """Shade the stretches left out of the fit (a stuck encoder), labelled once."""
    for ax in axes:
        for j, (a, b) in enumerate(spans):
            ax.axvspan(a, b, color="#f4d6d6", zorder=0, label="left out" if j == 0 else None)


def plot_fit(result: IdentResult) -> Figure:
    """Measured angles with each wheel's own fit and the shared pair, and the residuals.

    Parameters
    ----------
    result : IdentResult
        From :func:`ev3drive.ident.identify`.
    """
    data = result.data
    # fixed margins instead of the constrained layout (half of this figure's time); 1 inch
    # on the left fits the tick labels of a log's raw angles, -126912 deg
    # (tests/test_figure_layout.py)
    fig, axes = new_figure(2, 1, height_in=6.0, sharex=True,
                           margins={"left": 0.125, "right": 0.97, "bottom": 0.08, "top": 0.94,
                                    "hspace": 0.08})
    t = np.asarray(data.time_s) - data.time_s[0]
    _shade_left_out(axes, [(lo.start_s - data.time_s[0], lo.stop_s - data.time_s[0])
                           for lo in data.left_out])
    for i, w in enumerate(result.wheels):
        c = _color(w.wheel, i)
        kept = data.kept[:, i]
        # a stretch left out of the fit is left out of the figure too (a gap, shaded)
        axes[0].plot(t, np.where(kept, data.angle_deg[:, i], np.nan), color=c, lw=1.4,
                     label=f"{w.wheel} measured")
        axes[0].plot(t, w.model_angle_deg, color="k", lw=0.8, ls="--",
                     label=f"{w.wheel}: Km {w.km:.3g}, Tm {w.tm_s:.3g} s (fit {w.fit_pct:.1f} %)")
        axes[1].plot(t, w.residual_deg, color=c, lw=0.8, label=f"{w.wheel}, own fit")
        if result.shared is not None:
            axes[1].plot(t, np.where(kept, data.angle_deg[:, i], np.nan)
                         - result.shared.model_angle_deg[:, i],
                         color=c, lw=0.6, alpha=0.5, ls=":", label=f"{w.wheel}, shared pair")
    title = "Least-squares fit of G(s) = Km/(s(Tm s+1))"
    if result.shared is not None:
        sh = result.shared
        title += f"; shared Km {sh.km:.3g}, Tm {sh.tm_s:.3g} s (worst fit {sh.worst_fit_pct:.1f} %)"
    axes[0].set_title(title, fontsize=10)
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(fontsize=7, ncols=2)
    axes[1].set_ylabel("residual (deg)")
    axes[1].set_xlabel("time (s)")
    axes[1].axhline(0, color="k", lw=0.5)
    axes[1].legend(fontsize=7, ncols=2)
    return fig


def plot_sweep(sw: SweepResult) -> Figure:
    """Km and Tm of each wheel against Vm (one line per frequency) and against frequency.

    The shaded bands are the ranges written to ``ranges.json``; the dashed lines the nominal.

    Parameters
    ----------
    sw : SweepResult
        From :func:`ev3drive.sweep.run_sweep`.
    """
    fig, axes = new_figure(2, 2, width_in=10.0, height_in=7.0)
    vm, fr = sw.column("vm_pct"), sw.column("freq_hz")
    rg = sw.ranges
    freqs = sorted(set(fr.tolist()))
    vms = sorted(set(vm.tolist()))
    for row, (key, unit, lo, hi, nom) in enumerate((
            ("km", "Km (deg/(s %))", rg.km_min, rg.km_max, rg.km0),
            ("tm", "Tm (s)", rg.tm_min_s, rg.tm_max_s, rg.tm0_s))):
        for col, (xname, x, groups, gname, gvals) in enumerate((
                ("Vm (%)", vm, fr, "f", freqs), ("square-wave frequency (Hz)", fr, vm, "Vm",
                                                 vms))):
            ax = axes[row, col]
            ax.axhspan(lo, hi, color="0.9", zorder=0)
            ax.axhline(nom, color="0.4", ls="--", lw=0.8)
            for gi, g in enumerate(gvals):
                sel = groups == g
                order = np.argsort(x[sel])
                for wi, w in enumerate(sw.wheels):
                    name = f"{key}_{w}" if key == "km" else f"tm_{w}_s"
                    y = sw.column(name)[sel][order]
                    ax.plot(x[sel][order], y, marker="o" if wi == 0 else "s", ms=3, lw=0.8,
                            color=f"C{gi % 10}", ls="-" if wi == 0 else ":",
                            label=f"{gname}={g:.3g}" if wi == 0 else None)
            ax.set_xlabel(xname)
            ax.set_ylabel(unit)
            if col == 1:
                ax.set_xscale("log")
            ax.legend(fontsize=6, ncols=2, title=f"solid {sw.wheels[0]}, dotted "
                      f"{sw.wheels[-1]}", title_fontsize=6)
    fig.suptitle(f"Km, Tm across conditions: Km in [{rg.km_min:.2f}, {rg.km_max:.2f}], "
                 f"Tm in [{rg.tm_min_s:.3f}, {rg.tm_max_s:.3f}] s; nominal {rg.km0:.2f}, "
                 f"{rg.tm0_s:.3f} s", fontsize=10)
    return fig


def plot_mismatch(rep: MismatchReport) -> Figure:
    """The residual with reversal windows, the dead zone, and the ablation residuals.

    Parameters
    ----------
    rep : MismatchReport
        From :func:`ev3drive.mismatch.explain_mismatch`.
    """
    n = 1 + (rep.levels_pct is not None) + bool(rep.ablations)
    h = 2.8 * n + 0.5
    # fixed margins (in inches: 0.6 below for the x label, 0.35 above for the title) instead
    # of the constrained layout, which was half of this figure's time
    fig, axes = new_figure(n, 1, height_in=h,
                           margins={"left": 0.1, "right": 0.97, "bottom": 0.6 / h,
                                    "top": 1.0 - 0.35 / h, "hspace": 0.5})
    axes = np.atleast_1d(axes)
    t = rep.time_s - rep.time_s[0]
    ax = axes[0]
    _shade_left_out([ax], [(a - rep.time_s[0], b - rep.time_s[0]) for a, b in rep.left_out_s])
    for tr in rep.reversal_times_s:
        ax.axvspan(tr - rep.time_s[0], tr - rep.time_s[0] + rep.window_s, color="0.88")
    for i, w in enumerate(rep.wheels):
        ax.plot(t, rep.residual_deg[:, i], color=_color(w, i), lw=0.8, label=w)
    ax.set_title("Residual (measured - fitted model); grey: after each reversal", fontsize=10)
    ax.set_ylabel("deg")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7)
    k = 1
    if rep.levels_pct is not None:
        ax = axes[k]
        k += 1
        lv = np.asarray(rep.levels_pct)
        x = np.linspace(0, lv.max() * 1.05, 50)
        for i, w in enumerate(rep.wheels):
            sp = np.asarray(rep.speeds_deg_s)[:, i]
            ax.plot(lv, sp, "o", color=_color(w, i), ms=4, label=f"{w} steady speed")
            if np.unique(lv).size >= 2:
                kk, c = np.polyfit(lv, sp, 1)
                ax.plot(x, kk * x + c, color=_color(w, i), lw=0.8,
                        label=f"{w}: slope {kk:.2f}, dead zone u0 = {-c / kk:+.1f} %")
        ax.plot(x, x * np.mean(np.asarray(rep.speeds_deg_s)[-1] / lv[-1]), color="0.5",
                ls=":", lw=0.8, label="proportional (no dead zone)")
        ax.set_title("Dead zone: steady speed against command", fontsize=10)
        ax.set_xlabel("command (%)")
        ax.set_ylabel("deg/s")
        ax.legend(fontsize=7)
    if rep.ablations:
        ax = axes[k]
        base = rep.ablations[0]
        ts = float(np.median(np.diff(t)))
        n_avg = max(1, round(0.1 / ts))
        kernel = np.ones(n_avg) / n_avg
        for j, a in enumerate(rep.ablations[1:]):
            diff = np.convolve(base.residual_deg[:, 0] - a.residual_deg[:, 0], kernel, "same")
            name = a.name.removeprefix("no ") if a.name != "all removed" else "all effects"
            rms = float(np.sqrt(np.mean(diff ** 2)))
            ax.plot(t, diff, lw=1.0 if a.name != "all removed" else 1.6, color=f"C{j}",
                    label=f"{name} ({rms:.2f} deg RMS)")
        ax.set_title(f"Ablation ({rep.wheels[0]} wheel): residual caused by each effect (as "
                     "built minus effect removed, 0.1 s average)", fontsize=10)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("deg")
        ax.legend(fontsize=7, ncols=3)
    return fig


def write_figure(kind: str, obj: Any, path: str | Path) -> list[Path]:
    """Draw figure ``kind`` ("compare", "cross_validation", "fidelity", "fit", "sweep" or
    "mismatch": the ``plot_<kind>`` of this module) of ``obj`` and save it as the PNG ``path``.

    Returns
    -------
    list of Path
        The written file.
    """
    plots = {"compare": plot_compare, "cross_validation": plot_cross_validation,
             "fidelity": plot_fidelity, "fit": plot_fit,
             "sweep": plot_sweep, "mismatch": plot_mismatch}
    return save_figure(plots[kind](obj), path)
