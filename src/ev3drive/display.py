"""How results and designs show themselves in a notebook: one-line reprs, HTML tables, ``.plot()``.

Base layer (the standard library only; every stage may use it).

Reprs
-----
A result holds its arrays and the results it was built from, and the dataclass ``repr`` printed
all of them (a :class:`~ev3drive.design.proportional.FeedbackDesign` ran to tens of thousands of
characters). A class that inherits
:class:`Summary` says instead, in one line, what a reader looks for first: the key numbers it
holds, with units. It lists them once, in ``_summary_items()`` (label, value) pairs, and
:class:`Summary` renders them twice: ``repr`` joins them into
``FeedbackDesign(recommended Kc 3.47 in (3.08, 3.91), ...)`` and ``_repr_html_`` (what Jupyter
shows for the last expression of a cell) writes them as a small table, adding the rows of
``_detail_items()``. The items format numbers the object already holds; none computes anything.
A dataclass that inherits :class:`Summary` is declared with ``repr=False`` so that the
generated repr does not replace it.

``.plot()``
-----------
The layers rule (``tests/test_layers.py``) puts ``ev3drive.plots`` above every stage that defines
a result, and forbids a result module to import it, even lazily inside a method: the results
must work where matplotlib is not wanted. So the plotting layer owns the figures *and* the map
from result type to figure: :func:`ev3drive.plots.dispatch.plot`, a
:func:`functools.singledispatch` function with one registration per result class. A result
class inherits :class:`PlotMixin`, whose :meth:`~PlotMixin.plot` looks that function up by
module name at call time with :func:`importlib.import_module`. That one string import, from this
module to ``ev3drive.plots.dispatch``, is the package's only reference up the stages;
``tests/test_layers.py`` allows exactly it and fails on any other string import of an ev3drive
module, and ``tests/test_repr.py`` checks that every class with ``.plot()`` is registered.

The alternatives were worse: a method importing ``ev3drive.plots`` breaks the layer rule; the
plotting layer attaching ``.plot`` to the classes when it is imported makes the method exist or
not depending on what was imported first; free functions alone (``ev3drive.plots.dispatch.plot
(x)``, which ``.plot()`` calls and which stays available) are harder to find from a notebook.
"""

from __future__ import annotations

import html
import importlib
import math
from collections.abc import Sequence
from fractions import Fraction
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:  # only for the annotation: this module never imports matplotlib
    from matplotlib.figure import Figure

__all__ = ["Item", "Summary", "PlotMixin", "PLOT_DISPATCH_MODULE", "num", "pair", "freq", "span",
           "ms", "html_table", "headroom_text"]

#: The module :meth:`PlotMixin.plot` imports by name (the one string import the layers allow).
PLOT_DISPATCH_MODULE = "ev3drive.plots.dispatch"


def num(v: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (``:.{digits}g``); ``inf``, ``nan`` and
    ``None`` as ``inf``, ``-inf``, ``nan``, ``n/a``."""
    if v is None:
        return "n/a"
    v = float(v)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"


def headroom_text(value: float | None, unstable: bool, digits: int = 3) -> str:
    """A normalised headroom as a percentage, or ``unstable`` where the loop diverges.

    The saturation and ramp headroom of a diverging loop depend only on how long it was
    simulated (a peak command of 1e27 % after two periods), so no number is printed for it.

    Parameters
    ----------
    value : float or None
        The headroom as a fraction (``None``: not a number).
    unstable : bool
        Whether the loop it was measured on is unstable.
    digits : int
        Significant digits.
    """
    if unstable:
        return "unstable"
    return "n/a" if value is None else f"{num(100 * float(value), digits)} %"


def pair(values: Sequence[Any], digits: int = 3, sep: str = "/") -> str:
    """Per-wheel values joined, e.g. ``81.6/81`` for (left, right)."""
    return sep.join(num(v, digits) for v in values)


def freq(hz: float, unit: str = " Hz") -> str:
    """A frequency as the lab writes it: ``1/6 Hz`` when it is a simple fraction (SqWaveFreq =
    1/6), else ``0.25 Hz``; ``unit=""`` leaves the unit off."""
    if hz > 0 and math.isfinite(hz):
        f = Fraction(hz).limit_denominator(12)
        if f.denominator > 1 and abs(float(f) - hz) <= 1e-12 * hz:
            return f"{f.numerator}/{f.denominator}{unit}"
    return f"{num(hz)}{unit}"


def span(values: Sequence[float], unit: str = "", fmt: Any = None) -> str:
    """``lo..hi unit`` of ``values`` (one value alone when they are all equal)."""
    fmt = fmt or num
    lo, hi = min(values), max(values)
    return (fmt(lo) if lo == hi else f"{fmt(lo)}..{fmt(hi)}") + (f" {unit}" if unit else "")


def ms(seconds: float) -> str:
    """A sampling period in milliseconds, ``5 ms``."""
    return f"{seconds * 1e3:g} ms"


def html_table(title: str, rows: Sequence[tuple[str, str]]) -> str:
    """A two-column HTML table (label, value) with ``title`` as its caption, all text escaped."""
    cells = "".join(
        f"<tr><th style=\"text-align:left\">{html.escape(k)}</th>"
        f"<td style=\"text-align:left\">{html.escape(v)}</td></tr>" for k, v in rows)
    return (f"<table class=\"ev3drive-summary\"><caption style=\"text-align:left\">"
            f"<b>{html.escape(title)}</b></caption><tbody>{cells}</tbody></table>")


class Item(NamedTuple):
    """One row of a summary: ``label`` and ``value`` in the table; in the one-line repr
    ``"label value"``, or the value alone when ``inline`` is false (``closed-loop``, not
    ``mode closed-loop``)."""

    label: str
    value: str
    inline: bool = True


class Summary:
    """Mixin: ``repr`` in one line and ``_repr_html_`` as a table, from the same items.

    Subclasses implement ``_summary_items()`` (the one-line repr's :class:`Item` rows) and may
    implement ``_detail_items()`` (more rows for the HTML table only).
    """

    def _summary_items(self) -> list[Item]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _detail_items(self) -> list[Item]:
        return []

    def __repr__(self) -> str:
        body = ", ".join(f"{i.label} {i.value}" if i.inline else i.value
                         for i in self._summary_items())
        return f"{type(self).__name__}({body})"

    def _repr_html_(self) -> str:
        rows = [(i.label, i.value) for i in (*self._summary_items(), *self._detail_items())]
        return html_table(type(self).__name__, rows)


class PlotMixin:
    """Mixin: ``.plot()`` draws the object with the plotting layer (see the module docstring)."""

    def plot(self, kind: str | None = None) -> Figure:
        """Draw this result with :func:`ev3drive.plots.dispatch.plot`.

        Parameters
        ----------
        kind : str, optional
            Which figure, for results that have several (``run.plot("xy")``); the default is
            the first. An unknown kind is refused naming the known ones.

        Returns
        -------
        matplotlib.figure.Figure
            Not registered with pyplot (no window, no global state); Jupyter shows it inline.
        """
        # the one string import up the stages (module docstring; tests/test_layers.py)
        return importlib.import_module(PLOT_DISPATCH_MODULE).plot(self, kind)
