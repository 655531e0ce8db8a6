"""Bounds on the amount of work one invocation asks for, said before the work starts.

A list option with thousands of entries, or a study of many robots over many cells, is most
often a slip of the keyboard: it would run for hours without a word. Every command that
multiplies its inputs into runs estimates the product first and refuses one above
:data:`WORK_LIMITS` with the estimate and the option that lifts the limit (``--allow-implausible``,
the same option that lifts the plausible ranges of durations and sub-steps, whose limits live
with the other ranges in :data:`ev3drive.model.params.PLAUSIBLE_RANGES`). A list option holds
at most :data:`MAX_LIST_ENTRIES` entries in every command.
"""

from __future__ import annotations

from typing import Any

from ev3drive.errors import ParameterError

__all__ = ["WORK_LIMITS", "MAX_LIST_ENTRIES", "LIFT_OPTION", "WorkLimitError", "check_work"]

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
