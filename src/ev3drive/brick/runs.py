"""The lab's runs on the brick: ``runs/<index>/`` with the program, the log and the verdict.

Each run on the brick gets the next free index in the lab folder's ``runs/``; its folder holds
the program set that ran (``program/``, with its ``export.json``), the log as it came back
(``ident.csv`` or ``control.csv``; ``*.partial.csv`` when the link went), ``export.json`` beside
the log (so ``verify --log`` finds the program's controller and reference), what the brick was
(:class:`~ev3drive.brick.link.BrickInfo`) and ``run.json``, the run's provenance: which brick
(host key, kernel, boot id), which program (its digest), which log (its digest, rows, how it
ended), the lab's resolution and the tool's versions. ``brick verify`` adds ``verify/``. The
layout, and the reading of a verified run for the report, is :mod:`ev3drive.lab.runs`'s.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from ev3drive.errors import ParameterError
from ev3drive.io.output import versions, write_json
from ev3drive.lab import file_digest
from ev3drive.lab.runs import RUN_FILE, RUNS_DIR, read_run
from ev3drive.lab.runs import run_indices as _indices
from ev3drive.lab.state import now_text

__all__ = ["RUNS_DIR", "RUN_FILE", "latest_run", "new_run", "read_run", "refuse_live_verdict",
           "run_dir", "write_run"]


def new_run(lab_root: str | os.PathLike[str]) -> tuple[int, Path]:
    """Claim the next run folder ``runs/<index>`` of the lab (created); return both."""
    root = Path(lab_root)
    (root / RUNS_DIR).mkdir(exist_ok=True)
    n = (_indices(root) or [0])[-1] + 1
    while True:  # two commands at once each get their own index
        d = root / RUNS_DIR / str(n)
        try:
            d.mkdir()
        except FileExistsError:
            n += 1
            continue
        return n, d


def run_dir(lab_root: str | os.PathLike[str], index: int, option: str = "--run") -> Path:
    """The folder of run ``index``, or a refusal naming the runs there are."""
    root = Path(lab_root)
    d = root / RUNS_DIR / str(index)
    if not (d / RUN_FILE).is_file():
        have = ", ".join(map(str, _indices(root))) or "none"
        raise ParameterError(option, index, f"no such run in {root / RUNS_DIR} (runs: {have})")
    return d


def latest_run(lab_root: str | os.PathLike[str], what: str, option: str = "--run") -> Path:
    """The newest run whose ``run.json`` says ``what`` (``run`` or ``identify``)."""
    root = Path(lab_root)
    for n in reversed(_indices(root)):
        d = root / RUNS_DIR / str(n)
        if (d / RUN_FILE).is_file() and read_run(d).get("what") == what:
            return d
    raise ParameterError(option, None, f"the lab {root} has no `brick {what}` run yet: run "
                         f"`ev3drive brick {what}` first")


def write_run(d: Path, *, index: int, what: str, brick: dict[str, Any], program: Path,
              log: Path, rows: int, end: str, exit_status: int | None, said: list[str],
              resolution: dict[str, Any] | None, failure: str | None = None) -> Path:
    """Write the run's provenance ``run.json`` (see the module)."""
    doc = {"kind": "ev3drive.brick.run", "index": index, "what": what, "finished": now_text(),
           "brick": brick,
           "program": {"file": str(program.relative_to(d)), "sha256": file_digest(program)},
           "log": {"file": log.name, "sha256": file_digest(log), "rows": rows,
                   "complete": failure is None and bool(end), "end": end},
           "exit_status": exit_status, "said": said, "failure": failure,
           "sources": resolution, "versions": versions()}
    return write_json(d / RUN_FILE, doc)


_APPLIED = re.compile(r"live: set (\S+) applied at sample (\d+): Kc (\S+)")


def refuse_live_verdict(d: Path) -> None:
    """Refuse to judge a live run (``brick verify --run N``); return quietly for another run.

    A live run's controller is the one it started with until a change, then each change's;
    one verdict judges one controller on the lab's reference from rest, and a segment after a
    change starts mid-reference from the state the last one left, so no part of it is judged
    as if one gain ran.

    Raises
    ------
    ParameterError
        Naming ``--run``, the samples the controller changed at and what to run instead.
    """
    rec = read_run(d)
    if rec.get("what") != "live":
        return
    changes = [m.groups() for m in map(_APPLIED.match, rec.get("said") or []) if m]
    if changes:
        seg = "; ".join(f"from sample {k} Kc {kc}" for _seq, k, kc in changes)
        why = (f"is a live run whose controller changed {len(changes)} time"
               f"{'s' if len(changes) > 1 else ''} ({seg}): a verdict judges one controller "
               "on the reference from rest, and no segment after a change is that run")
    else:
        why = ("is a live run (live_loop.py), which keeps no export manifest for the judge; "
               "its gain never changed")
    raise ParameterError("--run", int(d.name), f"{why}. Run the gain you settled on with "
                         "`ev3drive brick run` and verify that run")
