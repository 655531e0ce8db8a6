"""``make bench``: run every ``benchmarks/bench_*.py`` and write the results to ``out/bench.json``.

Each module's ``main()`` (modules without one are skipped) runs in name order, prints its own
table and returns a JSON-ready dict. The convention the summary below relies on: a case that
misses its target carries ``"status": "FAIL"`` somewhere in that dict.

Benchmarks inform, they are not tests: a missed target is printed clearly but the exit status is
0; it is non-zero only when a benchmark crashed (or none was found).

Usage, from the repository root::

    .venv/bin/python benchmarks/run.py [NAME ...] [--out DIR]

``NAME`` selects modules by the part after ``bench_`` (``sim`` runs ``bench_sim.py``).
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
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


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks; return the process exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "out", help="output folder")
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
        "cpu_count": os.cpu_count(),
        "load_average_end": list(os.getloadavg()),
        "numba_cache_dir": os.environ.get("NUMBA_CACHE_DIR"),
        "versions": versions(),
        "elapsed_s": time.perf_counter() - t_all,
        "benchmarks": results,
    }
    path = write_json(args.out / "bench.json", jsonable(doc))
    print(f"\nwrote {path} ({doc['elapsed_s']:.1f} s in all)")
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
