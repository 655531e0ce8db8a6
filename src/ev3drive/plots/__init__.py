"""The plotting layer: the only part of ev3drive that imports matplotlib.

Every function takes result data (dataclasses, arrays) and returns a matplotlib ``Figure``;
:func:`save_figure` writes it as PNG (and SVG on request).
"""

from __future__ import annotations

from ev3drive.plots.common import save_figure

__all__ = ["save_figure"]
