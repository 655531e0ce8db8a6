"""Shared figure conventions: headless backend, sizes, deterministic files."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless and deterministic: figures are files, never windows
matplotlib.rcParams["svg.hashsalt"] = "ev3drive"  # stable SVG ids across runs
# A fixed legend corner: "best" scans every data point for overlap and took about 40 % of a
# scope figure's time; a translucent frame keeps covered data visible.
matplotlib.rcParams["legend.loc"] = "upper right"
matplotlib.rcParams["legend.framealpha"] = 0.7
# Figures are built as matplotlib.figure.Figure and saved by their own canvas: pyplot (its
# figure manager and backend machinery, about 0.1 s to import) is never needed.
from matplotlib.figure import Figure  # noqa: E402

__all__ = ["new_figure", "save_figure", "min_font_pt", "warm_up", "PRINT_WIDTH_KEY",
           "MIN_FONT_KEY"]

# Fixed metadata so two runs write byte-identical SVG/PNG files.
_META_PNG = {"Software": None}
_META_SVG = {"Date": None, "Creator": None}


def new_figure(nrows: int = 1, ncols: int = 1, *, width_in: float = 8.0, height_in: float = 5.0,
               margins: dict[str, float] | None = None, **kw: object) -> tuple[Figure, object]:
    """Return a figure and its axes, not registered with pyplot's global state.

    ``margins`` (``subplots_adjust`` fractions) fixes the layout instead of matplotlib's
    constrained layout, which measures every label on every draw (about 30 % of a simple
    scope figure's time): for the simple time plots whose labels are known to fit.
    """
    fig = Figure(figsize=(width_in, height_in),
                 layout=None if margins is not None else "constrained")
    if margins is not None:
        fig.subplots_adjust(**margins)
    axes = fig.subplots(nrows, ncols, **kw)
    return fig, axes


def min_font_pt(fig: Figure) -> float:
    """The smallest font size (pt) of any visible text artist of ``fig``.

    Conservative without a draw: tick labels are created (``get_major_ticks``) but not yet
    formatted, so every visible text counts, written or not.
    """
    from matplotlib.text import Text

    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            axis.get_major_ticks()
            axis.get_minor_ticks()
    sizes = [t.get_fontsize() for t in fig.findobj(Text) if t.get_visible()]
    return float(min(sizes)) if sizes else float("inf")


#: PNG text keys of a figure drawn at its printed size (read by the report's legibility check).
PRINT_WIDTH_KEY = "ev3drive:print_width_in"
MIN_FONT_KEY = "ev3drive:min_font_pt"


def save_figure(fig: Figure, path: str | Path, formats: Iterable[str] = ("png",),
                dpi: int = 120, *, print_width_in: float | None = None) -> list[Path]:
    """Save ``fig`` as ``path`` with each suffix in ``formats``; return the written paths.

    With ``print_width_in`` (a figure drawn at the size it is printed) the PNG records that
    width and the smallest font of the figure (:data:`PRINT_WIDTH_KEY`, :data:`MIN_FONT_KEY`).
    """
    base = Path(path).with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    png_meta: dict[str, str | None] = dict(_META_PNG)
    if print_width_in is not None:
        png_meta[PRINT_WIDTH_KEY] = f"{print_width_in:.4f}"
        png_meta[MIN_FONT_KEY] = f"{min_font_pt(fig):.2f}"
    _lay_out_once(fig, dpi)
    written = []
    for fmt in formats:
        p = base.with_suffix(f".{fmt}")
        meta = _META_SVG if fmt == "svg" else png_meta if fmt == "png" else None
        # zlib level 1: about 3x faster to write than the default 6, files about 30 % larger
        kw = {"pil_kwargs": {"compress_level": 1}} if fmt == "png" else {}
        fig.savefig(p, dpi=dpi, metadata=meta, **kw)
        written.append(p)
    return written


def _lay_out_once(fig: Figure, dpi: float) -> None:
    """Run ``fig``'s layout engine once, at the PNG's resolution, and then drop the engine.

    ``savefig`` with a layout engine draws the whole figure twice, once with drawing disabled
    to lay it out and once for real, and again for every further format; about 40 % of a
    constrained figure's time went to that first pass. Laying it out here, with the Agg
    renderer the PNG is drawn with, gives the same positions (the same renderer measures the
    same text), and every format is then drawn once. The positions are figure fractions, so an
    SVG copy uses the same layout.
    """
    engine = fig.get_layout_engine()
    if engine is None:
        return
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)  # attaches itself: the layout measures text with its renderer
    old_dpi = fig.dpi
    fig.dpi = dpi
    try:
        engine.execute(fig)
    finally:
        fig.dpi = old_dpi
    # None, not "none": savefig lays out again (a disabled draw) with any engine, even the
    # placeholder "none" leaves
    fig.set_layout_engine(None)
    if fig.get_layout_engine() is not None:  # pragma: no cover - rcParams ask for a layout
        fig.set_layout_engine(engine)


def warm_up() -> None:
    """Draw a small figure and throw it away: loads the font and text machinery a process's
    first figure pays for (the console's figure processes do it while the command computes)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig, ax = new_figure(width_in=2.0, height_in=1.5, margins={"left": 0.2, "bottom": 0.2})
    ax.plot([0.0, 1.0], [0.0, 1.0], label="x")
    ax.set_title("warm-up")
    ax.legend()
    FigureCanvasAgg(fig).draw()
