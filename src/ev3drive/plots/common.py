"""Shared figure conventions: headless backend, sizes, deterministic files."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless and deterministic: figures are files, never windows
matplotlib.rcParams["svg.hashsalt"] = "ev3drive"  # stable SVG ids across runs
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

__all__ = ["new_figure", "save_figure"]

# Fixed metadata so two runs write byte-identical SVG/PNG files.
_META_PNG = {"Software": None}
_META_SVG = {"Date": None, "Creator": None}


def new_figure(nrows: int = 1, ncols: int = 1, *, width_in: float = 8.0, height_in: float = 5.0,
               **kw: object) -> tuple[Figure, object]:
    """Return a figure and its axes, not registered with pyplot's global state."""
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    axes = fig.subplots(nrows, ncols, **kw)
    return fig, axes


def save_figure(fig: Figure, path: str | Path, formats: Iterable[str] = ("png",),
                dpi: int = 120) -> list[Path]:
    """Save ``fig`` as ``path`` with each suffix in ``formats``; return the written paths."""
    base = Path(path).with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        p = base.with_suffix(f".{fmt}")
        meta = _META_SVG if fmt == "svg" else _META_PNG if fmt == "png" else None
        fig.savefig(p, dpi=dpi, metadata=meta)
        written.append(p)
    plt.close(fig)
    return written
