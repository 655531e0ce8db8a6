"""The report's title block (author, group, date) as the user gives it: checked where it
enters (``--author/--group/--date``, a parameter file's or the lab's ``[report]`` table), before
anything runs, with no numerical import (``ev3drive lab init`` needs nothing else)."""

from __future__ import annotations

from typing import Any

from ev3drive.errors import Ev3DriveError

__all__ = ["REPORT_META_KEYS", "check_report_meta"]

#: The title-block keys (``ev3drive workshop --author/--group/--date``, or a TOML ``[report]``).
REPORT_META_KEYS = ("author", "group", "date")


def check_report_meta(meta: dict[str, Any], source: str = "--author/--group/--date"
                      ) -> dict[str, str]:
    """Validate a title block: known keys, short single-line strings, ``date`` as YYYY-MM-DD.

    Parameters
    ----------
    meta : dict
        ``author`` (several separated by ``;``), ``group``, ``date``; ``None`` values dropped.
    source : str
        Where the values came from, for the message (an option or ``FILE [report]``).
    """
    import datetime

    if not isinstance(meta, dict):
        raise Ev3DriveError(f"{source}: the report title block must be a table of "
                            f"{', '.join(REPORT_META_KEYS)}, got {meta!r}")
    out: dict[str, str] = {}
    for k, v in meta.items():
        if v is None:
            continue
        if k not in REPORT_META_KEYS:
            raise Ev3DriveError(f"{source}: unknown report key {k!r} (known: "
                                f"{', '.join(REPORT_META_KEYS)})")
        if not isinstance(v, str | datetime.date) or isinstance(v, bool):
            raise Ev3DriveError(f"{source}: report {k} = {v!r} must be text")
        text = v.isoformat() if isinstance(v, datetime.date) else v.strip()
        if not text or len(text) > 200 or "\n" in text or "\r" in text:
            raise Ev3DriveError(f"{source}: report {k} = {v!r} must be one line of 1 to 200 "
                                "characters")
        if k == "date":
            try:
                datetime.date.fromisoformat(text)
            except ValueError:
                raise Ev3DriveError(f"{source}: report date = {text!r} is not a date "
                                    "YYYY-MM-DD") from None
        out[k] = text
    return out
