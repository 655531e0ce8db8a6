"""One entry point for the figures: :func:`plot` draws any ev3drive result.

``plot(result)`` (or ``result.plot()``, which calls it: :mod:`ev3drive.display` says why the
method reaches this module by name) picks the figure for the result's type, a
:func:`functools.singledispatch` registration per class. Results with several figures take a
``kind``: ``plot(run, "xy")``; :data:`KINDS` lists them, the first of each is the default.

Every figure comes from the plotting functions of :mod:`ev3drive.plots.sim`, ``.ident``,
``.design`` and ``.validation``; nothing is drawn here. The figures are not registered with
pyplot; in a Jupyter kernel this module registers a PNG formatter for them (the plotting layer
pins the Agg backend, so matplotlib's own inline hook is not installed), and a returned figure
shows inline.
"""

from __future__ import annotations

import io
import sys
from collections.abc import Callable
from functools import singledispatch
from typing import Any

from matplotlib.figure import Figure

from ev3drive.analysis.locus import RootLocus
from ev3drive.analysis.openloop import OpenLoopStepFamily, RelativeSensitivityTFs
from ev3drive.design.proportional import FeasibleInterval, FeedbackDesign
from ev3drive.design.region import FeasibleRegion
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.ident.fidelity import Fidelity
from ev3drive.ident.fit import CompareResult, IdentResult
from ev3drive.ident.mismatch import MismatchReport
from ev3drive.ident.sweep import SweepResult
from ev3drive.model.loop import FeedbackAnalysis
from ev3drive.plots.design import (
    fig_bode_family,
    fig_feasible_interval,
    fig_ol_step_family,
    fig_relative_sensitivities,
    fig_root_locus,
    fig_triangle_responses,
    fig_ts_study,
)
from ev3drive.plots.ident import (
    plot_compare,
    plot_fidelity,
    plot_fit,
    plot_mismatch,
    plot_sweep,
)
from ev3drive.plots.region import fig_feasible_region
from ev3drive.plots.sim import plot_angles, plot_commands, plot_xy
from ev3drive.plots.validation import (
    plot_model_comparison,
    plot_paths,
    plot_robustness,
    plot_verification,
)
from ev3drive.sim.results import SimResult
from ev3drive.validate.detailed_vs_linear import ModelComparison, PathStudy
from ev3drive.validate.verify import RobustnessResult, Verification

__all__ = ["plot", "KINDS"]

Drawer = Callable[[Any], Figure]

#: The figures each result type draws, by kind; the first is the default.
KINDS: dict[type, tuple[str, ...]] = {}


@singledispatch
def plot(obj: Any, kind: str | None = None) -> Figure:
    """Draw an ev3drive result.

    Parameters
    ----------
    obj
        A result or design (:data:`KINDS` lists the types).
    kind : str, optional
        Which figure, for types with several; default the first of ``KINDS[type(obj)]``.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    Ev3DriveError
        For an object ev3drive has no figure for, or an unknown ``kind`` (naming the known).
    """
    known = ", ".join(sorted(t.__name__ for t in KINDS))
    raise Ev3DriveError(f"no figure for a {type(obj).__name__}; ev3drive draws: {known}")


def _register(cls: type, **kinds: Drawer) -> None:
    names = tuple(kinds)

    def draw(obj: Any, kind: str | None = None) -> Figure:
        key = names[0] if kind is None else kind
        if key not in kinds:
            raise ParameterError("kind", kind, f"a {cls.__name__} draws {list(names)}")
        return kinds[key](obj)

    plot.register(cls)(draw)
    KINDS[cls] = names


def _design_gains(d: FeedbackDesign) -> list[float]:
    rec = d.interval.recommended_kc
    return [d.kc] + ([rec] if rec is not None else [])


def _interval_gains(iv: FeasibleInterval) -> list[float]:
    return [iv.recommended_kc] if iv.recommended_kc is not None else [iv.kc_min]


_register(SimResult, angles=plot_angles, commands=plot_commands, xy=plot_xy)
_register(IdentResult, fit=plot_fit)
_register(CompareResult, compare=plot_compare)
_register(Fidelity, fidelity=plot_fidelity)
_register(SweepResult, sweep=plot_sweep)
_register(MismatchReport, mismatch=plot_mismatch)
_register(FeasibleInterval, interval=fig_feasible_interval,
          triangle=lambda iv: fig_triangle_responses(iv, _interval_gains(iv)))
_register(FeedbackDesign,
          interval=lambda d: fig_feasible_interval(d.interval, d.kc),
          triangle=lambda d: fig_triangle_responses(d.interval, _design_gains(d)),
          bode=lambda d: fig_bode_family([a for a in (d.nominal, d.recommended) if a]),
          ts=lambda d: fig_ts_study(d.ts_rows, d.kc))
_register(FeedbackAnalysis, bode=lambda a: fig_bode_family([a]))
_register(RootLocus, root_locus=fig_root_locus)
_register(OpenLoopStepFamily, steps=fig_ol_step_family)
_register(RelativeSensitivityTFs,
          closed_loop=lambda r: fig_relative_sensitivities(r, closed_loop=True),
          open_loop=lambda r: fig_relative_sensitivities(r, closed_loop=False))
_register(Verification, runs=plot_verification)
_register(RobustnessResult, robustness=lambda r: plot_robustness(r, "specs over the robots"))
_register(ModelComparison, comparison=plot_model_comparison)
_register(PathStudy, paths=plot_paths)
_register(FeasibleRegion, region=fig_feasible_region)


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return buf.getvalue()


def show_figures_inline() -> bool:
    """In a running IPython kernel, display returned figures as PNG; return whether it did.

    IPython is never imported here: only a session that already runs it is touched.
    """
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    if shell is None:
        return False
    formatter = shell.display_formatter.formatters["image/png"]
    formatter.for_type(Figure, _png)
    return True


show_figures_inline()
