"""The lab's record of its runs on a brick, as data: ``runs/<index>/`` and what the report
reads of the newest verified one.

``ev3drive brick`` writes the folders (:mod:`ev3drive.brick.runs`): each holds ``run.json``
(the run's provenance), the log, and once ``brick verify`` has judged it ``verify/verify_log.json``
(the verdict, with the simulated run beside) and ``beside.png`` (the figure). The folder layout
lives here, below the report, so that the report can carry the real run beside the simulated
one without depending on the brick link.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

__all__ = ["BESIDE_FIGURE", "REPORT_FIGURE", "RUNS_DIR", "RUN_FILE", "VERDICT_FILE",
           "latest_verified_run", "read_run", "run_indices"]

RUNS_DIR = "runs"
RUN_FILE = "run.json"
#: ``brick verify``'s verdict of a run, in its folder.
VERDICT_FILE = "verify/verify_log.json"
#: ``brick verify``'s figure of the real run beside the simulated one, in its folder.
BESIDE_FIGURE = "beside.png"
#: The same run as the report sets it: one row at the text width, drawn at its printed size.
REPORT_FIGURE = "beside-report.png"


def run_indices(root: str | os.PathLike[str]) -> list[int]:
    """The indices of the lab's run folders, in order."""
    d = Path(root) / RUNS_DIR
    if not d.is_dir():
        return []
    return sorted(int(p.name) for p in d.iterdir() if p.is_dir() and re.fullmatch(r"\d+", p.name))


def read_run(d: Path) -> dict[str, Any]:
    """A run's ``run.json``."""
    return json.loads((d / RUN_FILE).read_text())


def _check(c: dict[str, Any]) -> dict[str, Any]:
    return {k: c.get(k) for k in ("spec", "wheel", "measured", "limit", "unit", "passed",
                                  "status")}


def latest_verified_run(root: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The newest control run of the lab that ``brick verify`` judged, as the report reads it
    (None: none yet).

    Returns
    -------
    dict or None
        ``run`` (its index), ``folder`` and ``figure`` (relative to the lab; ``figure`` None
        when verify drew none), ``passed``, ``outcome``, ``reference``, ``checks`` (the brick's
        log, spec by spec and wheel by wheel: ``spec``, ``wheel``, ``measured``, ``limit``,
        ``unit``, ``passed``, ``status``), ``simulated`` (the same for the simulation beside),
        ``not_judged`` (spec -> why) and ``provenance``: the brick (target, kernel, host key,
        boot id), the program's and the log's digests, the log's rows and end, when the run
        finished, the ev3drive versions of the run and of the verdict, and ``log_intact``
        (the log on disk is still the one the run wrote).
    """
    from ev3drive.lab import file_digest

    base = Path(root)
    for n in reversed(run_indices(base)):
        d = base / RUNS_DIR / str(n)
        verdict_file = d / VERDICT_FILE
        if not (d / RUN_FILE).is_file() or not verdict_file.is_file():
            continue
        try:
            run, verdict = read_run(d), json.loads(verdict_file.read_text())
        except (OSError, ValueError):
            continue  # a folder being written, or damaged: not a record to report
        if run.get("what") != "run" or not isinstance(verdict.get("checks"), list):
            continue
        log = run.get("log") or {}
        brick = run.get("brick") or {}
        log_file = d / str(log.get("file", ""))
        sim = (verdict.get("simulation") or {}).get("checks") or []
        # the report's own figure; a run verified before it existed has only beside.png
        figure = next((name for name in (REPORT_FIGURE, BESIDE_FIGURE) if (d / name).is_file()),
                      None)
        return {
            "run": n, "folder": f"{RUNS_DIR}/{n}",
            "figure": f"{RUNS_DIR}/{n}/{figure}" if figure is not None else None,
            "passed": bool(verdict.get("passed")), "outcome": verdict.get("outcome"),
            "reference": verdict.get("reference"),
            "checks": [_check(c) for c in verdict["checks"]],
            "simulated": [_check(c) for c in sim],
            "not_judged": dict(verdict.get("not_judged") or {}),
            "provenance": {
                "target": brick.get("target"), "kernel": brick.get("kernel"),
                "host_key": brick.get("host_key"), "boot_id": brick.get("boot_id"),
                "program_sha256": (run.get("program") or {}).get("sha256"),
                "log": log.get("file"), "log_sha256": log.get("sha256"),
                "rows": log.get("rows"), "end": log.get("end"),
                "finished": run.get("finished"),
                "run_ev3drive": (run.get("versions") or {}).get("ev3drive"),
                "verify_ev3drive": (verdict.get("versions") or {}).get("ev3drive"),
                "log_intact": log_file.is_file() and file_digest(log_file) == log.get("sha256"),
            },
        }
    return None
