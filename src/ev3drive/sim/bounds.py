"""Bounds on the amount of work one invocation asks for, said before the work starts.

A list option with thousands of entries, or a study of many robots over many cells, is most
often a slip of the keyboard: it would run for hours without a word. Every command that
multiplies its inputs into runs estimates the product first and refuses one above
:data:`WORK_LIMITS` with the estimate and the option that lifts the limit (``--allow-implausible``,
the same option that lifts the plausible ranges of durations and sub-steps, whose limits live
with the other ranges in :data:`ev3drive.model.params.PLAUSIBLE_RANGES`). A list option holds
at most :data:`MAX_LIST_ENTRIES` entries in every command.

One simulation is bounded too, even with ``--allow-implausible``: its RK4 steps (samples times
sub-steps) are estimated when its configuration is built and refused above
:data:`MAX_RUN_STEPS` (about a minute of computing) with the estimate, naming the sub-steps,
and ``--max-steps`` (:data:`STEPS_OPTION`), the option that raises the bound.
"""

from __future__ import annotations

from typing import Any

from ev3drive.errors import ParameterError

__all__ = ["WORK_LIMITS", "MAX_LIST_ENTRIES", "LIFT_OPTION", "WorkLimitError", "check_work",
           "MAX_RUN_STEPS", "STEPS_OPTION", "STEPS_PER_S", "check_run_steps", "set_max_steps"]

#: The largest amount of each kind of work run without ``--allow-implausible``: simulator
#: runs of a sweep (the default sweep is 40), and robot-runs of a study (robots x cells).
WORK_LIMITS: dict[str, int] = {"runs": 1_000, "robot-runs": 200_000}
#: The most entries a list option holds (``--sweep-vm``, ``--kc-grid``), in every command.
MAX_LIST_ENTRIES = 1_000
#: The option that lifts the limits.
LIFT_OPTION = "--allow-implausible"


class WorkLimitError(ParameterError):
    """An invocation asks for more work than :data:`WORK_LIMITS` allows."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(name, value, reason)
        self.args = (f"{name}: {reason}",)


def check_work(kind: str, amount: int, options: str, *, allow: bool = False) -> None:
    """Refuse ``amount`` of ``kind`` of work above its limit, before any of it runs.

    Parameters
    ----------
    kind : str
        A key of :data:`WORK_LIMITS` (``"runs"``).
    amount : int
        The estimate.
    options : str
        The options whose product it is, as the user wrote them (``--sweep-vm x --sweep-freq``).
    allow : bool
        The user passed :data:`LIFT_OPTION`.

    Raises
    ------
    WorkLimitError
        ``amount`` is above the limit and ``allow`` is false.
    """
    limit = WORK_LIMITS[kind]
    if allow or amount <= limit:
        return
    raise WorkLimitError(options, amount, f"asks for {amount:,} {kind}, above the limit of "
                         f"{limit:,} (it would run for a long time); give fewer values, or "
                         f"pass {LIFT_OPTION} to run them all")


#: The most RK4 steps (samples x sub-steps) one simulation runs without ``--max-steps``.
MAX_RUN_STEPS = 500_000_000
#: The option that raises :data:`MAX_RUN_STEPS` (``simulate``, the command that sets sub-steps).
STEPS_OPTION = "--max-steps"
#: RK4 steps a second of one core, about (the two-wheel robot, ``benchmarks/bench_rk4.py``):
#: for the estimate of the time a refused run would take.
STEPS_PER_S = 1e7

_steps: dict[str, int | None] = {"limit": None}


def set_max_steps(limit: int | None) -> None:
    """Set the most RK4 steps one simulation runs, as the user gave it with
    :data:`STEPS_OPTION` (None: :data:`MAX_RUN_STEPS`)."""
    _steps["limit"] = limit


def check_run_steps(samples: int, substeps: int) -> None:
    """Refuse one simulation of ``samples`` x ``substeps`` RK4 steps above the limit.

    Raises
    ------
    WorkLimitError
        Naming ``substeps``, with the estimate and :data:`STEPS_OPTION`.
    """
    limit = _steps["limit"] or MAX_RUN_STEPS
    steps = int(samples) * int(substeps)
    if steps <= limit:
        return
    raise WorkLimitError("substeps", substeps, f"a run of {samples:,} samples x {substeps:,} "
                         f"RK4 sub-steps is {steps:,} steps (about {steps / STEPS_PER_S:,.0f} s "
                         f"of computing), above the limit of {limit:,} for one simulation; give "
                         f"fewer sub-steps or a shorter duration, or raise the limit with "
                         f"{STEPS_OPTION}")
