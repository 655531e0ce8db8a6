"""Snapshot every number the outputs carry, to show a change of code changes none of them.

Runs a fixed set of commands (the workshop on the built-in robot, and the CLI's ``--json``
outputs of each stage) and writes one canonical JSON of what they printed and wrote, with the
fields that legitimately change between runs (versions, dates, elapsed times, absolute paths)
replaced by a marker. Two snapshots, taken before and after a refactoring, must be equal:

    python tools/outputs_snapshot.py --save before.json     # on the old commit
    python tools/outputs_snapshot.py --against before.json  # on the new one: exit 1 on a change

It runs the installed ``ev3drive`` (``python -m ev3drive`` of the interpreter running it), so
point ``PYTHONPATH`` at the checkout under test.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

# The commands whose JSON is compared: each stage's main output, at the lab's values.
COMMANDS: tuple[tuple[str, ...], ...] = (
    ("simulate", "--json", "--no-figures", "--duration", "3"),
    ("identify", "--json", "--no-figures"),
    ("identify", "--json", "--no-figures", "--sweep", "--sweep-vm", "40,80"),
    ("design", "--json", "--no-figures"),
    ("design", "--json", "--no-figures", "--kc", "2.5"),
    ("analyze", "open-loop", "--json", "--no-figures"),
    ("analyze", "closed-loop", "--json", "--no-figures"),
    ("verify", "--json", "--kc", "2.5"),
    ("verify", "--json", "--kc", "2.5", "--robots", "40", "--seed", "3"),
    ("map", "--json", "--kc", "1,2.5", "--ts", "0.005", "--robots", "20", "--seed", "1"),
    ("compare-designs", "--json", "--families", "p,lead", "--robots", "10", "--evals", "20"),
)

# Keys whose values are expected to differ between two runs of the same code.
VOLATILE = re.compile(r"(version|versions|created|date|time_s|elapsed|wall|seconds_taken|"
                      r"host|machine|python|platform|commit|path|out|cwd|argv|pid)$")
DIGITS = 10  # significant digits compared: far below any printed precision, above float noise


def _canon(value: Any, key: str = "") -> Any:
    if key and VOLATILE.search(key.lower()):
        return "<volatile>"
    if isinstance(value, dict):
        return {k: _canon(v, k) for k, v in sorted(value.items())}
    if isinstance(value, list):
        return [_canon(v) for v in value]
    if isinstance(value, float):
        if not math.isfinite(value):
            return repr(value)
        return float(f"{value:.{DIGITS}g}")
    if isinstance(value, str) and ("/tmp" in value or os.sep + "work" + os.sep in value):
        return "<path>"
    return value


def _run(args: tuple[str, ...], cwd: Path) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-m", "ev3drive", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=1800)
    try:
        out: Any = json.loads(proc.stdout)
    except json.JSONDecodeError:
        out = proc.stdout
    return {"exit": proc.returncode, "stdout": _canon(out)}


def snapshot() -> dict[str, Any]:
    """Run every command in a fresh folder and return the canonical record."""
    with tempfile.TemporaryDirectory(prefix="ev3drive-snapshot-") as tmp:
        cwd = Path(tmp)
        record: dict[str, Any] = {}
        for args in COMMANDS:
            print("running", " ".join(args), file=sys.stderr)
            record[" ".join(args)] = _run(args, cwd)
        print("running workshop", file=sys.stderr)
        ws = _run(("workshop", "--out", "ws", "--date", "2026-01-01"), cwd)
        results = cwd / "ws" / "results.json"
        ws["results.json"] = (_canon(json.loads(results.read_text()))
                              if results.exists() else None)
        record["workshop"] = ws
    return record


def _diff(a: Any, b: Any, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}/{k}: only in {'after' if k not in a else 'before'}")
            else:
                _diff(a[k], b[k], f"{where}/{k}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff(x, y, f"{where}[{i}]", out)
    elif a != b:
        out.append(f"{where}: {str(a)[:80]} -> {str(b)[:80]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", type=Path, help="write the snapshot to this file")
    group.add_argument("--against", type=Path, help="compare with a saved snapshot")
    args = ap.parse_args()
    record = snapshot()
    if args.save:
        args.save.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
        return 0
    before = json.loads(args.against.read_text())
    changes: list[str] = []
    _diff(before, json.loads(json.dumps(record)), "", changes)
    for line in changes:
        print(line)
    print(f"{len(changes)} difference(s)", file=sys.stderr)
    return 1 if changes else 0


if __name__ == "__main__":
    sys.exit(main())
