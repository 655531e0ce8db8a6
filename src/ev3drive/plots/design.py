"""Figures of the design and analysis results (handout section 3).

Each function takes result data from :mod:`ev3drive.design`, :mod:`ev3drive.analysis` or
:mod:`ev3drive.openloop` and returns a matplotlib ``Figure``; :func:`write_design_figures` and
:func:`write_analysis_figures` save the standard sets.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import control
import numpy as np
from matplotlib.figure import Figure

from ev3drive.analysis.locus import RootLocus
from ev3drive.analysis.openloop import OpenLoopStepFamily, RelativeSensitivityTFs
from ev3drive.design.proportional import FeasibleInterval, FeedbackDesign, TsStudyRow, peak_vs_kc
from ev3drive.model.loop import FeedbackAnalysis, command_response
from ev3drive.plots.common import new_figure, save_figure

__all__ = [
    "fig_ol_step_family",
    "fig_relative_sensitivities",
    "fig_bode_family",
    "fig_root_locus",
    "fig_ts_study",
    "fig_feasible_interval",
    "fig_triangle_responses",
    "design_figure_jobs",
    "write_design_figures",
    "write_analysis_figures",
]


def _omega(lo: float = 0.1, hi: float = 1e3, n: int = 600) -> np.ndarray:
    return np.geomspace(lo, hi, n)


def _mag_db(sys: control.TransferFunction, w: np.ndarray) -> np.ndarray:
    resp = control.frequency_response(sys, w)
    return 20 * np.log10(np.maximum(np.abs(resp.complex), 1e-300))


def _phase_deg(sys: control.TransferFunction, w: np.ndarray) -> np.ndarray:
    resp = control.frequency_response(sys, w)
    return np.degrees(np.unwrap(np.angle(resp.complex)))


def fig_ol_step_family(family: OpenLoopStepFamily) -> Figure:
    """Step responses of ``G C_OL`` for perturbed plants: closed form, simulation, sampled."""
    fig, ax = new_figure()
    d = family.design
    for i, c in enumerate(family.cases):
        col = f"C{i % 10}"
        ax.plot(family.t_s, c.closed_form, color=col,
                label=f"Km={c.km:g}, Tm={c.tm_s:g} s (y(inf)={c.final_value:.3f})")
        ax.plot(c.t_sampled_s[::4], c.sampled[::4], ".", color=col, ms=3)
        ax.axhline(c.final_value, color=col, ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("angle per unit step command (deg/deg)")
    ax.set_title(f"Open-loop control, controller Km0={d.km0:g}, Tm0={d.tm0_s:g} s, "
                 f"To={d.to_s:g} s\nclosed form (lines), sampled-data Ts={d.ts_s:g} s (dots), "
                 "final values Km/Km0 (dotted)", fontsize=10)
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    return fig


def fig_relative_sensitivities(rs: RelativeSensitivityTFs, *, closed_loop: bool = True) -> Figure:
    """Bode magnitude of the relative-error transfer functions (and ``S0`` if closed loop)."""
    fig, axes = new_figure(1, 2, width_in=10.0, height_in=4.5)
    w = _omega(0.1, 1e3)
    for ax, p, ol, cl in ((axes[0], "Km", rs.ol_km, rs.cl_km), (axes[1], "Tm", rs.ol_tm, rs.cl_tm)):
        ax.semilogx(w, _mag_db(ol, w), label=f"open loop (1/T_OL) dT_OL/d{p}")
        if closed_loop:
            ax.semilogx(w, _mag_db(cl, w), label=f"closed loop (1/T_CL) dT_CL/d{p}")
            ax.semilogx(w, _mag_db(rs.sensitivity, w), "k:", label="|S0| (their ratio)")
        ax.set_xlabel("frequency (rad/s)")
        ax.set_ylabel("magnitude (dB)")
        ax.set_title(f"relative sensitivity to {p} at the nominal point")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def fig_bode_family(analyses: Sequence[FeedbackAnalysis]) -> Figure:
    """Bode plots of ``L``, ``S`` and ``T`` for a family of gains (continuous; dashed sampled)."""
    fig, axes = new_figure(2, 2, width_in=10.0, height_in=7.0)
    w = _omega(0.1, 2e3)
    for i, a in enumerate(analyses):
        col = f"C{i % 10}"
        lab = f"Kc={a.kc:.3g}"
        axes[0, 0].semilogx(w, _mag_db(a.loop, w), color=col, label=lab)
        axes[1, 0].semilogx(w, _phase_deg(a.loop, w), color=col, label=lab)
        wd = w[w < math.pi / a.ts_s]
        axes[1, 0].semilogx(wd, _phase_deg(a.loop_d, wd), color=col, ls="--", lw=0.8)
        axes[0, 1].semilogx(w, _mag_db(a.sensitivity, w), color=col, label=lab)
        axes[1, 1].semilogx(w, _mag_db(a.complementary, w), color=col, label=lab)
        axes[0, 0].axvline(a.margins.gain_crossover_rad_s, color=col, ls=":", lw=0.8)
    axes[1, 0].axhline(-180, color="k", lw=0.8)
    titles = (("|L| (dB), gain crossover dotted", "|S| (dB)"),
              ("phase of L (deg), sampled-data dashed", "|T| (dB)"))
    for r in range(2):
        for c in range(2):
            ax = axes[r, c]
            ax.set_title(titles[r][c])
            ax.set_xlabel("frequency (rad/s)")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
    a0 = analyses[0]
    fig.suptitle(f"P control of Km = {a0.km:.3g}, Tm = {a0.tm_s:.3g} s "
                 f"(Ts = {1e3 * a0.ts_s:.3g} ms)")
    return fig


def fig_root_locus(rl: RootLocus) -> Figure:
    """Root loci in the s-plane (feasible annulus shaded) and the z-plane (unit circle)."""
    fig, (ax, axz) = new_figure(1, 2, width_in=11.0, height_in=5.0)
    ax.plot(rl.loci.real, rl.loci.imag, "-", color="C0", lw=1)
    ax.plot([-1 / rl.tm_s, 0], [0, 0], "x", color="k", ms=8, label="open-loop poles")
    if rl.wn_bounds_rad_s is not None:
        lo, hi = rl.wn_bounds_rad_s
        th = np.linspace(math.pi / 2, 3 * math.pi / 2, 200)
        ax.fill(np.concatenate([hi * np.cos(th), lo * np.cos(th[::-1])]),
                np.concatenate([hi * np.sin(th), lo * np.sin(th[::-1])]),
                color="C2", alpha=0.15,
                label=f"specs met: Kc in [{rl.kc_min:.3g}, {rl.kc_max:.3g}] "
                      f"(wn {lo:.1f}-{hi:.1f} rad/s)")
    seg = None
    if rl.kc_min is not None and rl.kc_max is not None:
        seg = (rl.gains >= rl.kc_min) & (rl.gains <= rl.kc_max)
        ax.plot(rl.loci[seg].real, rl.loci[seg].imag, ".", color="C2", ms=3)
    ax.plot(rl.poles.real, rl.poles.imag, "o", color="C3", label=f"chosen Kc={rl.kc:.3g}")
    lim = 1.6 * float(np.max(np.abs(rl.poles)))
    ax.set_aspect("equal")
    ax.set_xlim(-lim, 0.2 * lim)
    ax.set_ylim(-lim, lim)
    ax.axvline(0, color="k", lw=0.6)
    ax.set_title(f"s-plane: Kc Km/(s(Tm s+1)), Km={rl.km:g}, Tm={rl.tm_s:g} s")
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(True, alpha=0.3)

    th = np.linspace(0, 2 * math.pi, 400)
    axz.plot(np.cos(th), np.sin(th), "k-", lw=0.8, label="|z| = 1 (stability)")
    axz.plot(rl.loci_d.real, rl.loci_d.imag, ".", color="C0", ms=1.5)
    if seg is not None:
        axz.plot(rl.loci_d[seg].real.ravel(), rl.loci_d[seg].imag.ravel(), ".", color="C2",
                 ms=3, label="feasible Kc")
    axz.plot(rl.poles_d.real, rl.poles_d.imag, "o", color="C3", label=f"chosen Kc={rl.kc:.3g}")
    axz.set_aspect("equal")
    # Zoom on the loci (they hug z = 1 when Ts is small), keeping the crossing of |z| = 1.
    ext = max(0.15, 1.2 * float(np.max(np.abs(rl.loci_d - 1.0))))
    axz.set_xlim(1 - ext, 1 + 0.4 * ext)
    axz.set_ylim(-ext, ext)
    axz.set_title(f"z-plane: sampled-data loop, Ts={rl.ts_s:g} s, delay={rl.delay_samples}")
    axz.legend(fontsize=7, loc="lower left")
    axz.grid(True, alpha=0.3)
    return fig


def fig_ts_study(rows: Sequence[TsStudyRow], kc: float) -> Figure:
    """Gain margin, phase margin and stability limit against the sampling period."""
    fig, axes = new_figure(1, 3, width_in=12.0, height_in=4.0)
    for d in sorted({r.delay_samples for r in rows}):
        sel = [r for r in rows if r.delay_samples == d]
        ts_ms = [1e3 * r.ts_s for r in sel]
        lab = f"delay {d} sample{'s' if d != 1 else ''}"
        axes[0].plot(ts_ms, [r.margins.gain_margin_db for r in sel], "o-", label=lab)
        axes[1].plot(ts_ms, [r.margins.phase_margin_deg for r in sel], "o-", label=lab)
        axes[2].plot(ts_ms, [r.stability_limit_kc for r in sel], "o-", label=lab)
    axes[2].axhline(kc, color="k", ls=":", label=f"Kc={kc:g}")
    for ax, t in zip(axes, ("gain margin (dB)", "phase margin (deg)", "largest stable Kc (%/deg)"),
                     strict=True):
        ax.set_title(t)
        ax.set_xlabel("Ts (ms)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def fig_feasible_interval(interval: FeasibleInterval, kc: float | None = None) -> Figure:
    """Peak command on the triangle reference against ``Kc`` at the corners, bounds marked."""
    fig, ax = new_figure()
    sp = interval.specs
    top = interval.upper.kc if math.isfinite(interval.upper.kc) else 4 * interval.kc_min
    kcs = np.linspace(0.2 * interval.kc_min, 1.6 * max(top, interval.kc_min, kc or 0), 120)
    for name, peaks in peak_vs_kc(interval.ranges, sp, kcs).items():
        ax.plot(kcs, peaks, label=name)
    ax.axhline(sp.u_limit_pct, color="k", lw=0.8, label=f"|u| limit {sp.u_limit_pct:g} %")
    ax.axvline(interval.kc_min, color="C3", ls="--",
               label=f"Kc_min={interval.kc_min:.3g} (ramp error, {interval.lower.where})")
    if math.isfinite(interval.upper.kc):
        ax.axvline(interval.kc_max, color="C4", ls="--",
                   label=f"Kc_max={interval.kc_max:.3g} ({interval.upper.spec}, "
                         f"{interval.upper.where})")
    if interval.feasible and math.isfinite(interval.upper.kc):
        ax.axvspan(interval.kc_min, interval.kc_max, color="C2", alpha=0.15)
    if interval.recommended_kc is not None:
        ax.axvline(interval.recommended_kc, color="C2",
                   label=f"recommended Kc={interval.recommended_kc:.3g}")
    if kc is not None:
        ax.axvline(kc, color="k", ls=":", label=f"Kc under study={kc:g}")
    ax.set_ylim(0, 2 * sp.u_limit_pct)
    ax.set_xlabel("Kc (%/deg)")
    ax.set_ylabel("max |u| on the triangle reference (%)")
    ax.set_title("feasible Kc interval" if interval.feasible else
                 "no feasible Kc: " + interval.conflict[:80])
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    return fig


def fig_triangle_responses(interval: FeasibleInterval, kcs: Sequence[float]) -> Figure:
    """Angle and command on the triangle reference at the binding corner, for several gains."""
    fig, (ax, axu) = new_figure(2, 1, width_in=9.0, height_in=6.5, sharex=True)
    b = interval.upper if math.isfinite(interval.upper.kc) else interval.lower
    for i, kc in enumerate(kcs):
        r = command_response(kc, b.km, b.tm_s, interval.specs)
        col = f"C{i % 10}"
        if i == 0:
            ax.plot(r.t_s, r.ref_deg, "k--", lw=0.8, label="reference")
        ax.plot(r.t_s, r.theta_deg, color=col, label=f"Kc={kc:.3g}")
        axu.step(r.t_s, r.u_pct, where="post", color=col,
                 label=f"Kc={kc:.3g}, peak {r.peak_u_pct:.1f} %")
    lim = interval.specs.u_limit_pct
    axu.axhline(lim, color="k", lw=0.8)
    axu.axhline(-lim, color="k", lw=0.8)
    ax.set_ylabel("wheel angle (deg)")
    axu.set_ylabel("command u (%)")
    axu.set_xlabel("t (s)")
    ax.set_title(f"triangle reference at {b.where}: Km={b.km:g}, Tm={b.tm_s:g} s")
    for a in (ax, axu):
        a.legend(fontsize=7)
        a.grid(True, alpha=0.3)
    return fig


def design_figure_jobs(
    result: FeedbackDesign, root: RootLocus, family: Sequence[FeedbackAnalysis], out_dir: Path,
    formats: Sequence[str] = ("png",),
) -> list[Callable[[], list[Path]]]:
    """The ``design`` command's figures as one job each (see :func:`write_design_figures`)."""
    out = Path(out_dir)
    iv = result.interval
    kcs = [result.kc] + ([iv.recommended_kc] if iv.recommended_kc is not None else [])
    makers: list[tuple[str, Callable[[], Figure]]] = [
        ("feasible_kc", lambda: fig_feasible_interval(iv, result.kc)),
        ("triangle_response", lambda: fig_triangle_responses(iv, kcs)),
        ("bode_family", lambda: fig_bode_family(family)),
        ("root_locus", lambda: fig_root_locus(root)),
        ("ts_study", lambda: fig_ts_study(result.ts_rows, result.kc)),
    ]
    return [lambda name=name, make=make: save_figure(make(), out / name, formats)
            for name, make in makers]


def write_design_figures(
    result: FeedbackDesign, root: RootLocus, family: Sequence[FeedbackAnalysis], out_dir: Path,
    formats: Sequence[str] = ("png",),
) -> list[Path]:
    """Write the ``design`` command's figures into ``out_dir``; return the paths."""
    return [p for job in design_figure_jobs(result, root, family, out_dir, formats)
            for p in job()]


def write_analysis_figures(
    which: str, out_dir: Path, *, family: OpenLoopStepFamily | None = None,
    sens: RelativeSensitivityTFs | None = None, bode: Sequence[FeedbackAnalysis] = (),
    root: RootLocus | None = None, formats: Sequence[str] = ("png",),
) -> list[Path]:
    """Write the ``analyze open-loop|closed-loop`` figures into ``out_dir``; return the paths."""
    out = Path(out_dir)
    paths: list[Path] = []
    if family is not None:
        paths += save_figure(fig_ol_step_family(family), out / "ol_step_family", formats)
    if sens is not None:
        name = "relative_sensitivity_ol" if which == "open-loop" else "relative_sensitivity_cl"
        paths += save_figure(fig_relative_sensitivities(sens, closed_loop=which != "open-loop"),
                             out / name, formats)
    if bode:
        paths += save_figure(fig_bode_family(bode), out / "bode_family", formats)
    if root is not None:
        paths += save_figure(fig_root_locus(root), out / "root_locus", formats)
    return paths
