"""``make bench``: run every ``benchmarks/bench_*.py``; write ``out/bench.json`` and the results.

Each module's ``main()`` (modules without one are skipped) runs in name order, prints its own
table and returns a JSON-ready dict. The convention the summary below relies on: a case that
misses its target carries ``"status": "FAIL"`` somewhere in that dict.

Benchmarks inform, they are not tests: a missed target is printed clearly but the exit status is
0; it is non-zero only when a benchmark crashed (or none was found).

The results table (:func:`results_markdown`: the machine, the date, the commit, and every case
with its figures and its goal) goes to ``docs/benchmarks/results.md``, which the documentation
includes: the one place measured numbers are written down.

Usage, from the repository root::

    .venv/bin/python benchmarks/run.py [NAME ...] [--out DIR] [--results FILE | --no-results]

``NAME`` selects modules by the part after ``bench_`` (``sim`` runs ``bench_sim.py``).
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import platform
import subprocess
import sys
import time
import traceback
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# Before any benchmark imports numba: the same machine-code cache as the Makefile and the CLI.
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
os.environ.setdefault("MPLBACKEND", "Agg")
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))


def discover(names: list[str] | None = None) -> list[str]:
    """Return the benchmark module names (``bench_*``) in name order, optionally filtered."""
    mods = sorted(p.stem for p in HERE.glob("bench_*.py"))
    if names:
        wanted = {n if n.startswith("bench_") else f"bench_{n}" for n in names}
        unknown = wanted - set(mods)
        if unknown:
            raise SystemExit(f"unknown benchmark(s) {sorted(unknown)}; known: {mods}")
        mods = [m for m in mods if m in wanted]
    return mods


def jsonable(obj: Any) -> Any:
    """Return ``obj`` with numpy values as Python ones and NaN/inf as None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str | bytes):  # numpy arrays and scalars
        return jsonable(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    return str(obj)


def failures(obj: Any, where: str = "") -> list[str]:
    """Return the names of the cases in ``obj`` whose ``status`` is ``FAIL``."""
    out: list[str] = []
    if isinstance(obj, dict):
        if obj.get("status") == "FAIL":
            out.append(f"{where}{obj.get('case', '?')}")
        for v in obj.values():
            out += failures(v, where)
    elif isinstance(obj, list):
        for v in obj:
            out += failures(v, where)
    return out


#: Keys of a case that are not figures: its name, its verdict, and bulky detail.
_NOT_FIGURES = {"case", "status", "top_imports", "traceback", "reason"}


def _is_goal(key: str) -> bool:
    return "target" in key or "goal" in key


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def cases(obj: Any, where: str = "") -> list[dict[str, Any]]:
    """Every case of a module's result: each dict carrying a ``status``, with its figures and goal.

    Returns
    -------
    list of dict
        ``{"case", "figures", "goal", "status"}``: the figures and the goal as ``key value``
        text, scalars only (lists and nested tables stay in ``bench.json``).
    """
    out: list[dict[str, Any]] = []
    if isinstance(obj, dict):
        if "status" in obj:
            name = str(obj.get("case") or where or "-")
            figs, goals = [], []
            for k, v in obj.items():
                if k in _NOT_FIGURES or isinstance(v, dict | list):
                    continue
                (goals if _is_goal(k) else figs).append(f"{k} {_fmt(v)}")
            out.append({"case": name, "figures": ", ".join(figs), "goal": ", ".join(goals),
                        "status": str(obj["status"])})
        for k, v in obj.items():
            if isinstance(v, dict | list) and k != "case":
                out += cases(v, f"{where}.{k}".strip(".") if not isinstance(obj, list) else where)
    elif isinstance(obj, list):
        for v in obj:
            out += cases(v, where)
    return out


def _commit() -> str:
    try:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", "src",
                                "benchmarks"], capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return f"{rev} (with uncommitted changes to src/ or benchmarks/)" if dirty else rev


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def results_markdown(doc: dict[str, Any]) -> str:
    """The results table of a run (``doc`` as written to ``bench.json``) as Markdown."""
    load = ", ".join(f"{x:.2f}" for x in doc["load_average_end"])
    lines = [
        "# Benchmark results",
        "",
        "<!-- Written by `make bench` (benchmarks/run.py); edit the benchmarks, not this file. -->",
        "",
        "The latest `make bench`. The method and the targets of each benchmark are in",
        "[Benchmarks](index.md); numbers on a shared machine move with its load.",
        "",
        "| | |",
        "|---|---|",
        f"| date (UTC) | {doc['created_utc']} |",
        f"| commit | {doc['commit']} |",
        f"| machine | {_cell(doc['machine'])}, {doc['cpu_count']} cores, "
        f"{_cell(doc['platform'])} |",
        f"| load average at the end (1, 5, 15 min) | {load} |",
        f"| benchmarks run | {', '.join(doc['benchmarks'])} |",
        f"| total time | {doc['elapsed_s']:.0f} s |",
        f"| ev3drive, numpy, numba | {doc['versions'].get('ev3drive', '?')}, "
        f"{doc['versions'].get('numpy', '?')}, {doc['versions'].get('numba', '?')} |",
    ]
    for name, res in doc["benchmarks"].items():
        lines += ["", f"## {name}", ""]
        if "crashed" in res:
            lines.append(f"Crashed: `{_cell(res['crashed'])}`.")
            continue
        if "skipped" in res:
            lines.append(f"Skipped: {res['skipped']}.")
            continue
        rows = cases(res.get("result"))
        lines.append(f"Ran in {res['elapsed_s']:.1f} s.")
        if not rows:
            lines += ["", "No case with a goal or a verdict (see `out/bench.json`)."]
            continue
        lines += ["", "| case | figures | goal | result |", "|---|---|---|---|"]
        lines += [f"| {_cell(r['case'])} | {_cell(r['figures'])} | {_cell(r['goal']) or '-'} "
                  f"| {r['status']} |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks; return the process exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "out", help="output folder")
    ap.add_argument("--results", type=Path, default=ROOT / "docs" / "benchmarks" / "results.md",
                    help="the results table the documentation includes")
    ap.add_argument("--no-results", action="store_true", help="do not write the results table")
    args = ap.parse_args(argv)

    from ev3drive.io.output import versions, write_json

    mods = discover(args.names)
    if not mods:
        print("no benchmarks/bench_*.py found", file=sys.stderr)
        return 1
    results: dict[str, Any] = {}
    crashed: list[str] = []
    failed: list[str] = []
    t_all = time.perf_counter()
    for name in mods:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            mod = importlib.import_module(name)
            fn = getattr(mod, "main", None)
            if not callable(fn):
                print(f"{name}: no main(), skipped")
                results[name] = {"skipped": "no main()"}
                continue
            res = fn()
        except Exception:  # report every crash and still run the other benchmarks
            tb = traceback.format_exc()
            print(tb, file=sys.stderr)
            crashed.append(name)
            results[name] = {"crashed": tb.strip().splitlines()[-1], "traceback": tb}
            continue
        elapsed = time.perf_counter() - t0
        results[name] = {"elapsed_s": elapsed, "result": jsonable(res)}
        failed += failures(res, f"{name}: ")
        print(f"({name} took {elapsed:.1f} s)", flush=True)

    doc = {
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "commit": _commit(),
        "machine": _cpu_model(),
        "platform": platform.platform(terse=True),
        "cpu_count": os.cpu_count(),
        "load_average_end": list(os.getloadavg()),
        "numba_cache_dir": os.environ.get("NUMBA_CACHE_DIR"),
        "versions": versions(),
        "elapsed_s": time.perf_counter() - t_all,
        "benchmarks": results,
    }
    path = write_json(args.out / "bench.json", jsonable(doc))
    print(f"\nwrote {path} ({doc['elapsed_s']:.1f} s in all)")
    if not args.no_results:
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(results_markdown(jsonable(doc)))
        print(f"wrote {args.results}")
    if failed:
        print("TARGETS MISSED (FAIL):")
        for f in failed:
            print(f"  FAIL  {f}")
    else:
        print("all targets met")
    if crashed:
        print(f"CRASHED: {', '.join(crashed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
