"""The report's figures, drawn at their printed size so every label is legible on A4.

The PDF sets figures at the width they were drawn for (:data:`FULL_WIDTH_IN`, the text width of
an A4 page with 2 cm margins, or :data:`HALF_WIDTH_IN`, two per row), never scaled down, so a
font size here is the size on paper: nothing below :data:`MIN_FONT_PT`. Each PNG records its
print width and its smallest font (:func:`ev3drive.plots.common.save_figure`), which the report's
legibility check reads back against the PDF. Titles are short and numbers rounded; the caption
carries the explanation.

Every curve is computed by the library (:mod:`ev3drive.model.loop`, :mod:`ev3drive.design`,
:mod:`ev3drive.analysis`, :mod:`ev3drive.validate`); this module only draws.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.figure import Figure

from ev3drive.design.proportional import FeasibleInterval, box_points, headroom_curve
from ev3drive.model.loop import FeedbackAnalysis, SampledLoop, triangle_reference
from ev3drive.plots.common import save_figure
from ev3drive.specs.judge import RAMP_DURATION_S, RAMP_WINDOW_S

if TYPE_CHECKING:  # the workshop's figure processes import this module: keep it light
    from ev3drive.validate.passmap import PassRateMap

__all__ = [
    "FULL_WIDTH_IN",
    "HALF_WIDTH_IN",
    "MIN_FONT_PT",
    "paper_fit",
    "paper_sweep",
    "paper_ol_steps",
    "paper_sensitivity",
    "paper_root_locus",
    "paper_headroom",
    "paper_bode",
    "paper_cl_linear",
    "paper_verify",
    "paper_model_comparison",
    "paper_paths",
    "paper_robustness",
    "paper_pass_rate_map",
    "write_pass_rate_map",
    "write_paper_figures",
    "paper_figure_jobs",
    "PAPER_FIGURE_NEEDS",
]

#: A4 (21 cm) less two 2 cm margins: the report's text width.
FULL_WIDTH_IN = 17.0 / 2.54
#: Two figures per row with a 0.34 cm gap.
HALF_WIDTH_IN = (17.0 - 0.34) / 2.0 / 2.54
#: The smallest font on paper (the issue's legibility limit is 7 pt).
MIN_FONT_PT = 7.5
_LABEL_PT = 8.0
_DPI = 200
_WHEEL = {"left": "tab:blue", "right": "tab:orange"}
_CORNER_STYLE = ("-", "--", "-.", ":")


def _fig(nrows: int, ncols: int, width_in: float, height_in: float, **kw: Any
         ) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    fig.get_layout_engine().set(w_pad=0.02, h_pad=0.02, wspace=0.03, hspace=0.03)
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    for ax in axes.ravel():
        ax.tick_params(labelsize=MIN_FONT_PT, length=2.5, pad=1.5)
        ax.xaxis.label.set_size(_LABEL_PT)
        ax.yaxis.label.set_size(_LABEL_PT)
        ax.title.set_size(_LABEL_PT)
        ax.grid(True, alpha=0.3, lw=0.5)
        for off in (ax.xaxis.get_offset_text(), ax.yaxis.get_offset_text()):
            off.set_size(MIN_FONT_PT)
    return fig, axes


def _legend(ax: Any, **kw: Any) -> None:
    kw.setdefault("loc", "best")
    leg = ax.legend(fontsize=MIN_FONT_PT, handlelength=1.6, borderpad=0.3, labelspacing=0.25,
                    framealpha=0.85, **kw)
    if leg.get_title() is not None:
        leg.get_title().set_fontsize(MIN_FONT_PT)


def _fig_legend(fig: Figure, ax: Any, ncols: int) -> None:
    """One legend above the panels (keeps the curves clear)."""
    h, lab = ax.get_legend_handles_labels()
    fig.legend(h, lab, loc="outside upper center", ncols=ncols, fontsize=MIN_FONT_PT,
               handlelength=1.6, borderpad=0.3, columnspacing=1.0, frameon=False)


def _corner_label(name: str) -> str:
    # "corner (Km_min, Tm_max)" -> "Km min, Tm max"
    return name.removeprefix("corner ").strip("()").replace("_", " ")


# --- II. System modelling -----------------------------------------------------------------------

def paper_fit(result: Any) -> Figure:
    """Measured angles of both wheels with the shared model, and each wheel's residual."""
    fig, ax = _fig(2, 1, HALF_WIDTH_IN, 2.6, sharex=True, height_ratios=(2, 1))
    data = result.data
    t = np.asarray(data.time_s) - data.time_s[0]
    for i, w in enumerate(result.wheels):
        c = _WHEEL.get(w.wheel, f"C{i}")
        ax[0, 0].plot(t, data.angle_deg[:, i], color=c, lw=1.4, label=f"{w.wheel}, measured")
        ax[0, 0].plot(t, w.model_angle_deg, color="k", lw=0.7, ls="--")
        # the second wheel dashed and on top, so neither residual hides the other
        ax[1, 0].plot(t, w.residual_deg, color=c, lw=0.8, ls="-" if i == 0 else (0, (3, 1.5)),
                      alpha=1.0 if i == 0 else 0.9, label=w.wheel)
    ax[0, 0].plot([], [], color="k", lw=0.7, ls="--", label="fitted G(s)")
    ax[0, 0].set_ylabel("angle (deg)")
    ax[1, 0].set_ylabel("residual (deg)")
    ax[1, 0].set_xlabel("time (s)")
    _legend(ax[0, 0], loc="upper left")
    return fig


def paper_sweep(sw: Any) -> Figure:
    """Km and Tm of each wheel against the test voltage, one line per square-wave frequency."""
    fig, ax = _fig(2, 1, HALF_WIDTH_IN, 2.6, sharex=True)
    vm, fr = sw.column("vm_pct"), sw.column("freq_hz")
    rg = sw.ranges
    for row, (key, unit, lo, hi, nom) in enumerate((
            ("km", "Km (deg/(s %))", rg.km_min, rg.km_max, rg.km0),
            ("tm", "Tm (s)", rg.tm_min_s, rg.tm_max_s, rg.tm0_s))):
        a = ax[row, 0]
        a.axhspan(lo, hi, color="0.88", zorder=0)
        a.axhline(nom, color="0.35", ls="--", lw=0.7)
        for gi, f in enumerate(sorted(set(fr.tolist()))):
            sel = fr == f
            order = np.argsort(vm[sel])
            for wi, w in enumerate(sw.wheels):
                name = f"km_{w}" if key == "km" else f"tm_{w}_s"
                a.plot(vm[sel][order], sw.column(name)[sel][order], color=f"C{gi % 10}",
                       marker="o" if wi == 0 else "s", ms=2.5, lw=0.8,
                       ls="-" if wi == 0 else ":",
                       label=f"1/{1 / f:.3g} Hz" if wi == 0 and row == 0 else None)
        a.set_ylabel(unit)
    ax[1, 0].set_xlabel("test voltage Vm (%)")
    ax[0, 0].plot([], [], "ko-", ms=2.5, lw=0.8, label="left")
    ax[0, 0].plot([], [], "ks:", ms=2.5, lw=0.8, label="right")
    _fig_legend(fig, ax[0, 0], ncols=5)
    return fig


# --- III. Control design ------------------------------------------------------------------------

def paper_ol_steps(family: Any) -> Figure:
    """Open-loop step responses of perturbed plants: closed form, and sampled-data dots."""
    fig, ax = _fig(1, 1, HALF_WIDTH_IN, 2.4)
    a = ax[0, 0]
    kms = sorted({c.km for c in family.cases})
    tms = sorted({c.tm_s for c in family.cases})
    for c in family.cases:
        col = f"C{kms.index(c.km) % 10}"
        ls = ("-", "--", ":", "-.")[tms.index(c.tm_s) % 4]
        a.plot(family.t_s, c.closed_form, color=col, ls=ls, lw=1.0)
        a.plot(c.t_sampled_s[::6], c.sampled[::6], ".", color=col, ms=2.0)
    for i, km in enumerate(kms):
        a.plot([], [], color=f"C{i % 10}", label=f"Km {km:.2f}")
    for j, tm in enumerate(tms):
        a.plot([], [], color="k", ls=("-", "--", ":", "-.")[j % 4], lw=1.0,
               label=f"Tm {tm:.3f} s")
    a.set_xlabel("time (s)")
    a.set_ylabel("angle per unit step")
    _legend(a, loc="lower right", ncols=1)
    return fig


def paper_sensitivity(rs: Any) -> Figure:
    """|relative sensitivity| to Km and to Tm: open loop against closed loop."""
    fig, ax = _fig(1, 1, HALF_WIDTH_IN, 2.4)
    a = ax[0, 0]
    w = np.geomspace(0.1, 1e3, 400)

    def mag(sys: Any) -> np.ndarray:
        import control

        r = control.frequency_response(sys, w)
        return 20 * np.log10(np.maximum(np.abs(r.complex), 1e-300))

    a.semilogx(w, mag(rs.ol_km), color="C0", lw=1.0, label="Km, open loop")
    a.semilogx(w, mag(rs.cl_km), color="C0", lw=1.0, ls="--", label="Km, feedback")
    a.semilogx(w, mag(rs.ol_tm), color="C3", lw=1.0, label="Tm, open loop")
    a.semilogx(w, mag(rs.cl_tm), color="C3", lw=1.0, ls="--", label="Tm, feedback")
    a.set_xlabel("frequency (rad/s)")
    a.set_ylabel("magnitude (dB)")
    a.set_ylim(-60, 35)
    _legend(a, loc="lower right")
    return fig


def paper_root_locus(rl: Any) -> Figure:
    """Root locus of ``Kc G`` in the s-plane with the feasible gains and the chosen poles.

    MATLAB's markers: x for the open-loop poles, a filled square for the closed-loop poles at
    the chosen gain.
    """
    fig, ax = _fig(1, 1, HALF_WIDTH_IN, 2.6)
    a = ax[0, 0]
    a.plot(rl.loci.real, rl.loci.imag, "-", color="0.45", lw=0.8)
    seg = np.zeros(len(rl.gains), dtype=bool)
    if rl.kc_min is not None and rl.kc_max is not None:
        seg = (rl.gains >= rl.kc_min) & (rl.gains <= rl.kc_max)
        for b in range(rl.loci.shape[1]):
            a.plot(rl.loci[seg, b].real, rl.loci[seg, b].imag, "-", color="C2", lw=3.5,
                   solid_capstyle="butt",
                   label=f"feasible Kc {rl.kc_min:.2f} to {rl.kc_max:.2f}" if b == 0 else None)
    a.plot([-1 / rl.tm_s, 0], [0, 0], "x", color="k", ms=6, mew=1.2, label="open-loop poles")
    a.plot(rl.poles.real, rl.poles.imag, "s", color="C3", ms=4,
           label=f"closed loop, Kc {rl.kc:.2f}")
    # axes fitted to what the figure is about: the open-loop poles, the chosen poles and the
    # feasible segment (the locus beyond them runs off the axes), and the legend above the
    # axes, so it can cover none of them
    pts = np.concatenate([[0.0, -1.0 / rl.tm_s], np.ravel(rl.poles),
                          np.ravel(rl.loci[seg])]).astype(complex)
    x0, x1 = float(np.min(pts.real)), float(np.max(pts.real))
    ymax = max(float(np.max(np.abs(pts.imag))), 0.25 * (x1 - x0))
    pad = 0.12 * max(x1 - x0, 2 * ymax)
    a.set_xlim(x0 - pad, x1 + pad)
    a.set_ylim(-ymax - pad, ymax + pad)
    a.axvline(0, color="k", lw=0.5)
    a.set_xlabel("real part (1/s)")
    a.set_ylabel("imaginary part (rad/s)")
    _fig_legend(fig, a, ncols=2)
    return fig


def paper_headroom(interval: FeasibleInterval) -> Figure:
    """Each spec's worst-case headroom over the box against Kc, and the recommendation."""
    fig, ax = _fig(1, 1, HALF_WIDTH_IN, 2.4)
    a = ax[0, 0]
    lo, hi = interval.kc_min, interval.kc_max
    top = hi if math.isfinite(hi) else 2 * lo
    kcs = np.linspace(0.75 * min(lo, top), 1.25 * max(lo, top), 61)
    cur = headroom_curve(interval.ranges, interval.specs, kcs)
    for key, col, lab in (("ramp", "C0", "ramp error"), ("saturation", "C3", "saturation"),
                          ("stability", "C2", "stability")):
        a.plot(kcs, 100 * cur[key], color=col, lw=1.1, label=lab)
    a.axhline(0, color="k", lw=0.6)
    if float(np.min(cur["stability"])) > 0.3:
        a.text(0.98, 0.96, f"stability headroom >= {100 * float(np.min(cur['stability'])):.0f} %"
               " (off scale)", transform=a.transAxes, ha="right", va="top",
               fontsize=MIN_FONT_PT, color="C2")
    if interval.feasible:
        a.axvspan(lo, hi, color="C2", alpha=0.12, lw=0)
    if interval.recommended_kc is not None:
        h = interval.headroom
        a.axvline(interval.recommended_kc, color="k", ls="--", lw=0.8)
        a.plot([interval.recommended_kc], [100 * h.smallest[1]], "ko", ms=3.5,
               label=f"Kc {interval.recommended_kc:.2f}: {100 * h.smallest[1]:.1f} %")
    a.set_ylim(-30, 30)
    a.set_xlabel("Kc (%/deg)")
    a.set_ylabel("worst headroom over box (%)")
    _legend(a, loc="lower left")
    return fig


def paper_bode(analyses: Sequence[FeedbackAnalysis], kc: float) -> Figure:
    """|L|, phase of L and |S| for a family of gains (the chosen one thick)."""
    fig, ax = _fig(1, 3, FULL_WIDTH_IN, 2.0)
    for i, an in enumerate(analyses):
        w = np.geomspace(0.3, 0.8 * math.pi / an.ts_s, 500)  # sampled: below Nyquist
        thick = abs(an.kc - kc) < 1e-9
        kw = {"color": f"C{i % 10}", "lw": 1.6 if thick else 0.8,
              "label": f"Kc {an.kc:.2g}" + (" (chosen)" if thick else "")}
        fr = an.sampled.frequency_response(w)
        f_l, f_s = fr["L"], fr["S"]
        ax[0, 0].semilogx(w, 20 * np.log10(np.abs(f_l)), **kw)
        ax[0, 1].semilogx(w, np.degrees(np.unwrap(np.angle(f_l))), **kw)
        ax[0, 2].semilogx(w, 20 * np.log10(np.abs(f_s)), **kw)
        if thick:
            m = an.margins_d
            if math.isfinite(m.gain_crossover_rad_s):
                ax[0, 1].plot([m.gain_crossover_rad_s], [m.phase_margin_deg - 180], "ko", ms=3)
                ax[0, 1].annotate(f"PM {m.phase_margin_deg:.0f} deg",
                                  (m.gain_crossover_rad_s, m.phase_margin_deg - 180),
                                  xytext=(4, 6), textcoords="offset points",
                                  fontsize=MIN_FONT_PT)
    ax[0, 1].axhline(-180, color="k", lw=0.6)
    ax[0, 0].axhline(0, color="k", lw=0.6)
    ax[0, 2].axhline(0, color="k", lw=0.6)
    ax[0, 0].set_ylabel("|L| (dB)")
    ax[0, 1].set_ylabel("phase of L (deg)")
    ax[0, 2].set_ylabel("|S| (dB)")
    ax[0, 0].set_ylim(-60, 60)
    ax[0, 1].set_ylim(-270, -80)
    ax[0, 2].set_ylim(-50, 12)
    for a in ax[0]:
        a.set_xlabel("frequency (rad/s)")
    _legend(ax[0, 2], loc="lower right")
    return fig


def paper_cl_linear(interval: FeasibleInterval, kc: float) -> Figure:
    """The linear sampled-data loop at the box corners: command and tracking error."""
    fig, ax = _fig(1, 2, FULL_WIDTH_IN, 2.0)
    sp = interval.specs
    t, ref = triangle_reference(sp.ts_s, sp.speed_deg_s, sp.sq_wave_freq_hz, sp.periods)
    for j, (name, km, tm) in enumerate(box_points(interval.ranges, 2)):
        loop = SampledLoop.proportional(kc, km, tm, sp.ts_s, sp.delay_samples)
        u, y = loop.respond(ref)
        kw = {"color": f"C{j}", "ls": _CORNER_STYLE[j % 4], "lw": 0.9,
              "label": _corner_label(name)}
        ax[0, 0].plot(t, u, **kw)
        ax[0, 1].plot(t, ref - y, **kw)
    for s in (1, -1):
        ax[0, 0].axhline(s * sp.u_limit_pct, color="k", lw=0.8)
        ax[0, 1].axhline(s * sp.ramp_error_limit_deg, color="k", lw=0.8)
    ax[0, 0].set_ylabel("command u (%)")
    ax[0, 1].set_ylabel("error r - y (deg)")
    for a in ax[0]:
        a.set_xlabel("time (s)")
    _fig_legend(fig, ax[0, 0], ncols=4)
    return fig


# --- IV. Implementation and testing -------------------------------------------------------------

def paper_verify(nominal: Any, pushed: Any) -> Figure:
    """Feedback on the detailed robot: command on the triangle, error on the ramp, limits.

    Half the text width, so that a run on the brick (:mod:`ev3drive.plots.brick`) shares its
    row in section IV."""
    fig, ax = _fig(1, 2, HALF_WIDTH_IN, 2.0)
    lim = {c.spec: c.limit for c in nominal.checks}
    for v, ls, tag in ((nominal, "-", ""), (pushed, ":", ", pushed")):
        tri, rmp = v.triangle, v.ramp
        for w, name in enumerate(("left", "right")):
            ax[0, 0].plot(tri.time_s, tri.controller_pct[:, w], color=_WHEEL[name], ls=ls,
                          lw=0.8, label=f"{name}{tag}")
            ax[0, 1].plot(rmp.time_s, rmp.ref_deg[:, w] - rmp.angle_deg[:, w],
                          color=_WHEEL[name], ls=ls, lw=0.8)
    for s in (1, -1):
        ax[0, 0].axhline(s * 100.0, color="k", lw=0.8)
    ax[0, 1].axhline(lim["ramp_error"], color="k", lw=0.8)
    ax[0, 1].axvspan(RAMP_WINDOW_S, RAMP_DURATION_S, color="0.85", lw=0, zorder=0,
                     label="judged window")
    ax[0, 0].set_ylabel("controller output (%)")
    ax[0, 1].set_ylabel("ramp error (deg)")
    ax[0, 1].set_ylim(-2, 1.6 * lim["ramp_error"])
    for a in ax[0]:
        a.set_xlabel("time (s)")
    _fig_legend(fig, ax[0, 0], ncols=2)
    return fig


def paper_model_comparison(cmp: Any) -> Figure:
    """Detailed robot against G(s) under one controller: angles and their difference."""
    fig, ax = _fig(2, 1, HALF_WIDTH_IN, 2.6, sharex=True, height_ratios=(2, 1))
    r = cmp.detailed
    t = r.time_s
    ax[0, 0].plot(t, cmp.linear_angle_deg, color="k", lw=1.6, alpha=0.5, label="on G(s)")
    for w, name in enumerate(("left", "right")):
        ax[0, 0].plot(t, r.angle_deg[:, w], color=_WHEEL[name], lw=0.8, label=name)
        ax[1, 0].plot(t, r.angle_deg[:, w] - cmp.linear_angle_deg, color=_WHEEL[name], lw=0.8,
                      ls="-" if w == 0 else (0, (3, 1.5)))
    ax[0, 0].set_ylabel("wheel angle (deg)")
    ax[1, 0].set_ylabel("difference (deg)")
    ax[1, 0].set_xlabel("time (s)")
    _legend(ax[0, 0], loc="upper left")
    return fig


def paper_paths(study: Any) -> Figure:
    """XY paths of open loop and feedback, without and with the pushes."""
    fig, ax = _fig(1, 1, HALF_WIDTH_IN, 2.6)
    a = ax[0, 0]
    names = {"open-loop": "open loop", "open-loop-disturbance": "open loop, pushed",
             "closed-loop": "feedback", "closed-loop-disturbance": "feedback, pushed"}
    styles = {"open-loop": ("C3", "-"), "open-loop-disturbance": ("C3", ":"),
              "closed-loop": ("C0", "-"), "closed-loop-disturbance": ("C0", ":")}
    for key, r in study.runs.items():
        col, ls = styles.get(key, ("0.5", "-"))
        x, y = r.x_m * 100, r.y_m * 100
        turn = float(np.max(np.abs(r.heading_deg)))
        a.plot(x, y, color=col, ls=ls, lw=1.1,
               label=f"{names.get(key, key)} (turns {turn:.0f} deg)")
        a.plot(x[-1], y[-1], "o", color=col, ms=3)
    a.plot([0], [0], "k+", ms=7)
    a.set_xlabel("x (cm)")
    a.set_ylabel("y (cm)")
    a.set_aspect("equal", adjustable="datalim")
    _legend(a, loc="upper left")
    return fig


def paper_robustness(rob: Any) -> Figure:
    """Worst wheel's ramp error and peak command over the random robots, with the limits."""
    fig, ax = _fig(2, 1, HALF_WIDTH_IN, 2.6)
    for a, spec, xlab in ((ax[0, 0], "ramp_error", "ramp error (deg)"),
                          (ax[1, 0], "no_saturation", "peak controller output (%)")):
        vals = np.array([max(c.measured for c in cs if c.spec == spec) for cs in rob.checks])
        lim = next(c.limit for c in rob.checks[0] if c.spec == spec)
        a.hist(vals[np.isfinite(vals)], bins=30, color="0.55")
        a.axvline(lim, color="C3", lw=1.2, label=f"limit {lim:g}")
        a.set_xlabel(xlab)
        a.set_ylabel("robots")
        _legend(a, loc="upper left")
    return fig


def paper_pass_rate_map(m: PassRateMap, kc: float | None = None, ts_s: float | None = None
                        ) -> Figure:
    """A precomputed pass-rate map (``ev3drive report --map``): the pass rate per (Kc, Ts)
    cell, one panel per delay side by side, the cells where every robot passes outlined and
    the design ``(kc, ts_s)`` marked when it lies on the grid
    (:meth:`~ev3drive.validate.passmap.PassRateMap.design_on_grid`).

    Drawn on the cells of ``ev3drive map``'s own figure (:mod:`ev3drive.plots.certmap`), at
    half the text width per panel and only 0.85 in high (0.95 in with the panels' titles):
    the 6 pages have little room, and a few rows of cells read well at that size.

    Parameters
    ----------
    m : PassRateMap
        The map, its axes increasing (``PassRateMap.require_increasing_axes``).
    kc, ts_s : float, optional
        The design's gain (%/deg) and sample period (s), starred in every panel when on the
        grid.

    Returns
    -------
    Figure
    """
    from ev3drive.plots.certmap import cell_edges, feasible_outline

    n = len(m.delays)
    width = FULL_WIDTH_IN if n > 1 else HALF_WIDTH_IN
    fig, ax = _fig(1, n, width, 0.95 if n > 1 else 0.85, sharey=True)
    xe, ye = cell_edges(m.kc), cell_edges(m.ts_s * 1e3)
    mark = m.design_on_grid(kc, ts_s)
    mesh = None
    for d, delay in enumerate(m.delays):
        a = ax[0, d]
        a.grid(False)  # the cells are the grid
        mesh = a.pcolormesh(xe, ye, m.pass_rate[d], cmap="viridis", vmin=0.0, vmax=1.0,
                            shading="flat")
        for (x0, y0), (x1, y1) in feasible_outline(m.feasible[d]):
            a.plot([xe[x0], xe[x1]], [ye[y0], ye[y1]], color="black", lw=1.4,
                   solid_capstyle="round")
        if mark:
            assert kc is not None and ts_s is not None
            a.plot([kc], [ts_s * 1e3], marker="*", ms=9, mfc="white", mec="black", mew=0.8,
                   ls="none")
        if n > 1:  # one panel: the paragraph says which delay, and the height is dear
            a.set_title(f"delay {delay} sample{'' if delay == 1 else 's'}",
                        fontsize=_LABEL_PT, pad=2)
        a.set_xlabel("Kc (%/deg)")
        if m.ts_s.size <= 4:  # one tick per period while the rows are tall enough
            a.set_yticks(m.ts_s * 1e3, [f"{v:g}" for v in m.ts_s * 1e3])
    ax[0, 0].set_ylabel("Ts (ms)")
    assert mesh is not None
    cb = fig.colorbar(mesh, ax=ax[0, :].tolist(), pad=0.015, fraction=0.04)
    cb.set_label("pass rate", size=_LABEL_PT)
    cb.ax.tick_params(labelsize=MIN_FONT_PT, length=2.5, pad=1.5)
    return fig


def write_pass_rate_map(path: Path, m: PassRateMap, kc: float | None = None,
                        ts_s: float | None = None) -> Path:
    """Draw :func:`paper_pass_rate_map` and save it as the PNG ``path`` at the report's
    resolution, recording its print width and smallest font like every report figure.

    Parameters
    ----------
    path : Path
        The PNG to write (its folder is created).
    m, kc, ts_s
        As in :func:`paper_pass_rate_map`.

    Returns
    -------
    Path
        The written PNG.
    """
    fig = paper_pass_rate_map(m, kc, ts_s)
    return save_figure(fig, path, ("png",), dpi=_DPI, print_width_in=fig.get_figwidth())[0]


#: The report's figures, in the order the report names them, and the workshop objects each
#: one draws (so a caller can start a figure as soon as its data exist).
PAPER_FIGURE_NEEDS: dict[str, tuple[str, ...]] = {
    "fit": ("ident",),
    "sweep": ("sweep",),
    "ol_steps": ("ol_derivation",),
    "sensitivity": ("cl_derivation",),
    "root_locus": ("design",),
    "headroom": ("design",),
    "bode": ("design",),
    "cl_linear": ("design",),
    "verify": ("verify_closed-loop", "verify_closed-loop_disturbance"),
    "compare_ol": ("compare_open-loop",),
    "paths": ("paths",),
}


def paper_figure_jobs(out_dir: Path, objs: dict[str, Any], keys: Sequence[str] | None = None
                      ) -> dict[str, Callable[[], list[Path]]]:
    """One job per report figure (for :class:`ev3drive.plots.parallel.FigurePipeline`).

    Each job draws its figure from the workshop's objects and saves it as ``out_dir/KEY.png``
    at :data:`_DPI`, recording its print width and smallest font. ``keys`` (default: all of
    :data:`PAPER_FIGURE_NEEDS`, in that order) picks the figures; a job reads ``objs`` only
    when it runs, so only the objects :data:`PAPER_FIGURE_NEEDS` names must exist by then.
    """
    out = Path(out_dir)

    def kc_of(b: Any) -> float:
        iv = b.result.interval
        return iv.recommended_kc if iv.recommended_kc is not None else b.result.kc

    makers: dict[str, Callable[[], Figure]] = {
        "fit": lambda: paper_fit(objs["ident"]),
        "sweep": lambda: paper_sweep(objs["sweep"]),
        "ol_steps": lambda: paper_ol_steps(objs["ol_derivation"].figures["family"]),
        "sensitivity": lambda: paper_sensitivity(objs["cl_derivation"].figures["sens"]),
        "root_locus": lambda: paper_root_locus(objs["design"].root),
        "headroom": lambda: paper_headroom(objs["design"].result.interval),
        "bode": lambda: paper_bode(objs["design"].family, kc_of(objs["design"])),
        "cl_linear": lambda: paper_cl_linear(objs["design"].result.interval,
                                             kc_of(objs["design"])),
        "verify": lambda: paper_verify(objs["verify_closed-loop"],
                                       objs["verify_closed-loop_disturbance"]),
        "compare_ol": lambda: paper_model_comparison(objs["compare_open-loop"]),
        "paths": lambda: paper_paths(objs["paths"]),
    }
    chosen = list(PAPER_FIGURE_NEEDS) if keys is None else list(keys)
    unknown = [k for k in chosen if k not in makers]
    if unknown:
        raise KeyError(f"no report figure {unknown[0]!r}; known: {', '.join(makers)}")

    def job(key: str, make: Callable[[], Figure]) -> Callable[[], list[Path]]:
        def run() -> list[Path]:
            fig = make()
            return save_figure(fig, out / key, ("png",), dpi=_DPI,
                               print_width_in=fig.get_figwidth())
        return run

    return {key: job(key, makers[key]) for key in chosen}


def write_paper_figures(out_dir: Path, objs: dict[str, Any]) -> dict[str, Path]:
    """Draw every report figure from the workshop's objects into ``out_dir`` (PNG only).

    Returns
    -------
    dict of str to Path
        Figure key to PNG path (the keys :mod:`ev3drive.report.content` asks for).
    """
    return {key: run()[0] for key, run in paper_figure_jobs(out_dir, objs).items()}
