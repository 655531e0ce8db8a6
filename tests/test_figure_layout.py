"""Figures with fixed margins (no constrained layout) keep every label inside.

``new_figure(margins=...)`` skips matplotlib's constrained layout, which measured every label
on every draw (half of the identification figures' time). These figures are drawn here for
adverse data (a log's raw angles of six digits, negative; two wheels with the shared pair's
long title), and what each axes draws (tick labels, labels, title, legend) must lie within the
figure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data" / "real_logs"


def _texts_inside(fig) -> list[str]:  # noqa: ANN001  (a matplotlib Figure)
    """What of each axes (its drawn tick labels, labels, title, legend) lies outside ``fig``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig.set_dpi(120)  # as save_figure writes it: the layout's text sizes are in pixels
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    w, h = fig.bbox.width, fig.bbox.height
    out = []
    for i, ax in enumerate(fig.axes):
        bb = ax.get_tightbbox(renderer)  # only what is drawn: ticks inside the view limits
        if bb.x0 < -0.5 or bb.y0 < -0.5 or bb.x1 > w + 0.5 or bb.y1 > h + 0.5:
            out.append(f"axes {i} ({ax.get_title()!r}) spans {bb} in a {w:g} x {h:g} figure")
    return out


def _log(tmp_path: Path, scale: float, offset: float) -> Path:
    src = (DATA / "ev3dev_step_p40_ms.txt").read_text().splitlines()
    rows = [src[0]] + [f"{float(p) * scale + offset:.1f} {t}" for p, t in
                       (line.split() for line in src[1:])]
    path = tmp_path / f"scaled_{scale:g}.txt"
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize(("scale", "offset"), [(1.0, 0.0), (-12.0, -123456.0)])
def test_identification_figures_keep_their_labels_inside(tmp_path: Path, scale: float,
                                                         offset: float) -> None:
    from ev3drive.ident.fit import identify
    from ev3drive.ident.logs import read_log
    from ev3drive.ident.mismatch import explain_mismatch
    from ev3drive.plots.ident import plot_fit, plot_mismatch

    data = read_log(_log(tmp_path, scale, offset), command=40.0 if scale > 0 else -40.0)
    assert np.min(data.angle_deg) < (-1e5 if offset else 1.0)  # the raw angles are plotted
    res = identify(data, fit_delay=True)
    for fig in (plot_fit(res), plot_mismatch(explain_mismatch(res))):
        assert _texts_inside(fig) == []


def test_simulated_two_wheel_figures_keep_their_labels_inside() -> None:
    from ev3drive.ident.fit import identify
    from ev3drive.ident.logs import IdentData
    from ev3drive.ident.mismatch import explain_mismatch
    from ev3drive.plots.ident import plot_fit, plot_mismatch
    from ev3drive.sim.config import SimConfig
    from ev3drive.sim.run import simulate

    cfg = SimConfig(mode="identify", duration_s=10.0)
    res = identify(IdentData.from_sim(simulate(cfg), source="simulator"))
    assert res.shared is not None  # the long title with the shared pair
    for fig in (plot_fit(res), plot_mismatch(explain_mismatch(res, config=cfg))):
        assert _texts_inside(fig) == []


def test_scope_and_path_figures_keep_their_labels_inside() -> None:
    """The simulator's three figures, for the lab's run and a long fast one that drives far
    (metres of path, five-digit angles) and one with the heading wandering under pushes."""
    from ev3drive.plots.sim import plot_angles, plot_commands, plot_xy
    from ev3drive.sim.config import SimConfig
    from ev3drive.sim.run import simulate

    runs = [simulate(SimConfig(mode="closed-loop", duration_s=10.0)),
            simulate(SimConfig(mode="open-loop", duration_s=60.0, disturbance=True)),
            simulate(SimConfig.from_dict({"sim": {"mode": "identify", "duration_s": 50.0},
                                          "lab": {"Vm": 90.0, "SqWaveFreq": 0.01}}))]
    assert np.max(np.abs(runs[2].angle_deg)) > 3e4  # five-digit angles, metres of path
    for r in runs:
        for fig in (plot_angles(r), plot_commands(r), plot_xy(r)):
            assert _texts_inside(fig) == []
    assert _texts_inside(plot_xy(runs, labels=["lab", "open loop, pushes", "far"])) == []


def _constrained_bode_like():  # noqa: ANN202  (a matplotlib Figure)
    """A constrained figure of the kind the lab draws: log axes, an outside legend."""
    from matplotlib.figure import Figure

    import ev3drive.plots.common  # noqa: F401  (the figures' rcParams, for both saves)

    fig = Figure(figsize=(4.0, 2.2), layout="constrained")
    ax = fig.subplots(1, 2)
    w = np.geomspace(0.1, 300.0, 200)
    for k in (1.0, 3.0):
        ax[0].semilogx(w, 20 * np.log10(k / np.hypot(1.0, w)), label=f"K {k:g}")
        ax[1].semilogx(w, -np.degrees(np.arctan(w)) * k)
    ax[0].set_ylabel("|L| (dB)")
    ax[1].set_xlabel("frequency (rad/s)")
    fig.legend(loc="outside upper center", ncols=2)
    return fig


def test_save_figure_lays_out_once_and_writes_what_savefig_writes(tmp_path: Path) -> None:
    """save_figure runs the layout once for all formats and skips savefig's disabled pre-draw,
    with the same pixels: the PNG is byte for byte the one savefig writes with its own layout."""
    from ev3drive.plots.common import save_figure

    ref = _constrained_bode_like()
    ref.savefig(tmp_path / "ref.png", dpi=120, metadata={"Software": None},
                pil_kwargs={"compress_level": 1})
    fig = _constrained_bode_like()
    engine = fig.get_layout_engine()
    runs = []
    execute = engine.execute
    engine.execute = lambda f: (runs.append(1), execute(f))[1]
    draws = []
    draw = fig.draw
    fig.draw = lambda renderer: (draws.append(1), draw(renderer))[1]
    written = save_figure(fig, tmp_path / "ours", ("png", "svg"), dpi=120)
    assert [p.name for p in written] == ["ours.png", "ours.svg"]
    assert len(runs) == 1  # one layout for both formats
    assert len(draws) == 2  # one draw per format, none to lay out
    assert (tmp_path / "ours.png").read_bytes() == (tmp_path / "ref.png").read_bytes()
