"""``make bench``: run the ``benchmarks/bench_*.py``; update ``out/bench.json`` and the results.

Each module's ``main()`` (modules without one are skipped) runs in name order, prints its own
table and returns a JSON-ready dict. The convention the summary below relies on: a case that
misses its target carries ``"status": "FAIL"`` somewhere in that dict.

Benchmarks inform, they are not tests: a missed target is printed clearly but the exit status is
0; it is non-zero only when a benchmark crashed (or none was found).

The results file ``docs/benchmarks/results.md``, which the documentation includes, is the one
place measured numbers are written down. It holds one section per benchmark module, each with
its own date, commit, machine, load and cases (figures and goal): a run of some modules
(``run.py studio``) replaces only their sections and keeps the others as they were, and its
header table says which commit and date each section comes from (:func:`results_markdown`).
``out/bench.json`` is merged the same way: one entry per module, each with its own run, and
``last_run`` naming what the latest invocation ran.

Usage, from the repository root::

    .venv/bin/python benchmarks/run.py [NAME ...] [--out DIR] [--results FILE | --no-results]

``NAME`` selects modules by the part after ``bench_`` (``sim`` runs ``bench_sim.py``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import re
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


def discover(names: list[str] | None = None, where: Path = HERE) -> list[str]:
    """Return the benchmark module names (``bench_*`` in ``where``) in name order, optionally
    filtered."""
    mods = sorted(p.stem for p in where.glob("bench_*.py"))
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


def failures(obj: Any, where: str = "", key: str = "?") -> list[str]:
    """Return the names of the cases in ``obj`` whose ``status`` is ``FAIL`` (a case's
    ``"case"``, else the key it is filed under)."""
    out: list[str] = []
    if isinstance(obj, dict):
        if obj.get("status") == "FAIL":
            out.append(f"{where}{obj.get('case', key)}")
        for k, v in obj.items():
            out += failures(v, where, str(k))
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


def _loads(values: Any) -> str:
    try:
        return ", ".join(f"{float(x):.2f}" for x in values)
    except (TypeError, ValueError):
        return "?"


# --------------------------------------------------------------------------------------------
# The results file: one section per benchmark, each from its own latest run.
#
# A section opens with an HTML comment naming the module and carrying its run as JSON, so a
# partial run can replace its own sections and keep the others as they were, byte for byte.
# --------------------------------------------------------------------------------------------

_SECTION = re.compile(r"^<!-- section (bench_\w+) (\{.*\}) -->[ \t]*$", re.M)
_RESULT_CELL = re.compile(r"\| (PASS|FAIL|info) \|[ \t]*$", re.M)
#: The rows of the one-run results file written before sections had their own runs.
_LEGACY_ROW = re.compile(r"^\| (date \(UTC\)|commit|machine|load average at the end \(1, 5, 15 "
                         r"min\)|ev3drive, numpy, numba) \| (.*) \|[ \t]*$", re.M)
_LEGACY_HEAD = re.compile(r"^## (bench_\w+)[ \t]*$", re.M)
_LEGACY_RAN = re.compile(r"\ARan in ([0-9.]+) s\.\n*")


def _section_meta(entry: dict[str, Any]) -> dict[str, Any]:
    """What a section of the results file says about its run (from a ``bench.json`` entry)."""
    run = entry.get("run", {})
    v = run.get("versions", {})
    return {
        "date_utc": run.get("finished_utc", "?"),
        "commit": run.get("commit", "?"),
        "machine": f"{run.get('machine', '?')}, {run.get('cpu_count', '?')} cores, "
                   f"{run.get('platform', '?')}",
        "load_start": run.get("load_average_start"),
        "load_end": run.get("load_average_end"),
        "elapsed_s": entry.get("elapsed_s"),
        "versions": ", ".join(str(v.get(k, "?")) for k in ("ev3drive", "numpy", "numba")),
    }


def _section_body(entry: dict[str, Any]) -> str:
    """The cases of a ``bench.json`` entry as Markdown (or why there are none)."""
    if "crashed" in entry:
        return f"Crashed: `{_cell(entry['crashed'])}`."
    if "skipped" in entry:
        return f"Skipped: {entry['skipped']}."
    rows = cases(entry.get("result"))
    if not rows:
        return "No case with a goal or a verdict (see `out/bench.json`)."
    lines = ["| case | figures | goal | result |", "|---|---|---|---|"]
    lines += [f"| {_cell(r['case'])} | {_cell(r['figures'])} | {_cell(r['goal']) or '-'} "
              f"| {r['status']} |" for r in rows]
    return "\n".join(lines)


def render_section(name: str, meta: dict[str, Any], body: str) -> str:
    """One section of the results file: its opening comment, its run's table, then ``body``."""
    # JSON in an HTML comment: no ">" may end it early ("\u003e" is the same JSON string).
    tag = json.dumps(meta, sort_keys=True, ensure_ascii=True).replace(">", "\\u003e")
    elapsed = meta.get("elapsed_s")
    lines = [f"<!-- section {name} {tag} -->", f"## {name}", "", "| | |", "|---|---|",
             f"| date (UTC) | {_cell(str(meta.get('date_utc', '?')))} |",
             f"| commit | {_cell(str(meta.get('commit', '?')))} |",
             f"| machine | {_cell(str(meta.get('machine', '?')))} |"]
    if meta.get("load_start") is not None:
        lines.append(f"| load average at the start (1, 5, 15 min) | {_loads(meta['load_start'])} |")
    lines += [f"| load average at the end (1, 5, 15 min) | {_loads(meta.get('load_end'))} |",
              f"| time | {f'{elapsed:.1f} s' if isinstance(elapsed, int | float) else '?'} |",
              f"| ev3drive, numpy, numba | {_cell(str(meta.get('versions', '?')))} |",
              "", body.strip()]
    return "\n".join(lines)


def section_markdown(name: str, entry: dict[str, Any]) -> dict[str, Any]:
    """The section of one module's ``bench.json`` entry: ``{"meta", "text"}``."""
    meta = _section_meta(entry)
    return {"meta": meta, "text": render_section(name, meta, _section_body(entry))}


def _legacy_sections(text: str) -> dict[str, dict[str, Any]]:
    """The sections of a results file written as one run (one date, commit and load for all)."""
    rows = dict(_LEGACY_ROW.findall(text))
    heads = list(_LEGACY_HEAD.finditer(text))
    try:
        load_end: list[float] | None = [float(x) for x in
                                        rows["load average at the end (1, 5, 15 min)"].split(",")]
    except (KeyError, ValueError):
        load_end = None
    out: dict[str, dict[str, Any]] = {}
    for i, head in enumerate(heads):
        stop = heads[i + 1].start() if i + 1 < len(heads) else len(text)
        body = text[head.end():stop].strip("\n")
        ran = _LEGACY_RAN.match(body)
        meta = {"date_utc": rows.get("date (UTC)", "?"), "commit": rows.get("commit", "?"),
                "machine": rows.get("machine", "?"), "load_start": None, "load_end": load_end,
                "elapsed_s": float(ran.group(1)) if ran else None,
                "versions": rows.get("ev3drive, numpy, numba", "?")}
        body = body[ran.end():] if ran else body
        out[head.group(1)] = {"meta": meta, "text": render_section(head.group(1), meta, body)}
    return out


def parse_results(text: str) -> dict[str, dict[str, Any]]:
    """The sections of a results file: ``{module: {"meta", "text"}}``, in the file's order.

    A file from before sections had their own runs (one header for the whole file) is read as
    sections that all carry that header's date, commit, machine and load.
    """
    marks = list(_SECTION.finditer(text))
    if not marks:
        return _legacy_sections(text)
    out: dict[str, dict[str, Any]] = {}
    for i, m in enumerate(marks):
        stop = marks[i + 1].start() if i + 1 < len(marks) else len(text)
        try:
            meta = json.loads(m.group(2))
        except ValueError:
            meta = {}
        out[m.group(1)] = {"meta": meta if isinstance(meta, dict) else {},
                           "text": text[m.start():stop].strip("\n")}
    return out


def merge_sections(old: dict[str, Any], new: dict[str, Any], known: list[str]) -> dict[str, Any]:
    """``old`` with the modules of ``new`` replaced, in ``known``'s order (modules not in
    ``known``, deleted since, are dropped)."""
    merged = {**old, **new}
    return {name: merged[name] for name in known if name in merged}


def _tally(text: str) -> str:
    if "\nCrashed: " in text:
        return "crashed"
    if "\nSkipped: " in text:
        return "skipped"
    counts = {k: 0 for k in ("PASS", "FAIL", "info")}
    for status in _RESULT_CELL.findall(text):
        counts[status] += 1
    return ", ".join(f"{n} {k}" for k, n in counts.items() if n) or "-"


def results_markdown(sections: dict[str, dict[str, Any]]) -> str:
    """The results file: a header naming each section's run, then the sections."""
    lines = [
        "# Benchmark results",
        "",
        "<!-- Written by `make bench` (benchmarks/run.py); edit the benchmarks, not this file. -->",
        "",
        "Each section is the latest run of its benchmark: `make bench` runs them all,",
        "`benchmarks/run.py NAME` replaces only NAME's section. Sections may come from different",
        "commits and machine loads; the table says which. The method and the targets of each",
        "benchmark are in [Benchmarks](index.md); numbers on a shared machine move with its load.",
        "",
        "| benchmark | date (UTC) | commit | load, 1 min, at the end | cases |",
        "|---|---|---|---|---|",
    ]
    for name, sec in sections.items():
        meta = sec["meta"]
        load = meta.get("load_end")
        one = _loads(load[:1]) if isinstance(load, list) and load else "?"
        lines.append(f"| {name} | {_cell(str(meta.get('date_utc', '?')))} "
                     f"| {_cell(str(meta.get('commit', '?')))} | {one} | {_tally(sec['text'])} |")
    for sec in sections.values():
        lines += ["", sec["text"]]
    return "\n".join(lines) + "\n"


def merge_bench_json(old: Any, entries: dict[str, Any], last_run: dict[str, Any],
                     known: list[str]) -> dict[str, Any]:
    """``bench.json`` after a run: the earlier file's entries with this run's replaced.

    Each entry carries its own run (``"run"``: date, commit, machine, load); ``"last_run"`` says
    what the latest invocation ran. A file from before entries had their own runs gives each of
    its entries that file's run.
    """
    kept: dict[str, Any] = {}
    if isinstance(old, dict) and isinstance(old.get("benchmarks"), dict):
        legacy = {"finished_utc": old.get("created_utc"), "commit": old.get("commit"),
                  "command": old.get("command"), "machine": old.get("machine"),
                  "platform": old.get("platform"), "cpu_count": old.get("cpu_count"),
                  "load_average_end": old.get("load_average_end"),
                  "numba_cache_dir": old.get("numba_cache_dir"), "versions": old.get("versions")}
        for name, entry in old["benchmarks"].items():
            if isinstance(entry, dict):
                kept[name] = entry if "run" in entry else {**entry, "run": legacy}
    merged = {**kept, **entries}
    return {"last_run": last_run,
            "benchmarks": {name: merged[name] for name in known if name in merged}}


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        print(f"note: {path} is not readable JSON ({exc}); it is replaced by this run's results",
              file=sys.stderr)
        return None


def main(argv: list[str] | None = None, bench_dir: Path = HERE) -> int:
    """Run the benchmarks; return the process exit status.

    ``bench_dir`` is where the ``bench_*.py`` modules are (on ``sys.path``); tests point it at
    stand-in modules.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "out",
                    help="output folder (its bench.json is updated with the modules run)")
    ap.add_argument("--results", type=Path, default=ROOT / "docs" / "benchmarks" / "results.md",
                    help="the results file the documentation includes (the sections of the "
                         "modules run are replaced, the others kept)")
    ap.add_argument("--no-results", action="store_true", help="do not write the results file")
    args = ap.parse_args(argv)

    from ev3drive.io.output import versions, write_json

    if str(bench_dir) not in sys.path:
        sys.path.insert(0, str(bench_dir))
    known = discover(where=bench_dir)
    mods = discover(args.names, where=bench_dir)
    if not mods:
        print("no benchmarks/bench_*.py found", file=sys.stderr)
        return 1
    info = {"commit": _commit(), "command": " ".join([Path(sys.executable).name, *sys.argv]),
            "machine": _cpu_model(), "platform": platform.platform(terse=True),
            "cpu_count": os.cpu_count(), "numba_cache_dir": os.environ.get("NUMBA_CACHE_DIR"),
            "versions": versions()}
    started = datetime.now(UTC).isoformat(timespec="seconds")
    entries: dict[str, Any] = {}
    crashed: list[str] = []
    failed: list[str] = []
    t_all = time.perf_counter()
    for name in mods:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        run = {**info, "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
               "load_average_start": list(os.getloadavg())}
        entry: dict[str, Any]
        try:
            mod = importlib.import_module(name)
            fn = getattr(mod, "main", None)
            if not callable(fn):
                print(f"{name}: no main(), skipped")
                entry = {"skipped": "no main()"}
            else:
                res = fn()
                entry = {"elapsed_s": time.perf_counter() - t0, "result": jsonable(res)}
                failed += failures(res, f"{name}: ")
                print(f"({name} took {entry['elapsed_s']:.1f} s)", flush=True)
        except Exception:  # report every crash and still run the other benchmarks
            tb = traceback.format_exc()
            print(tb, file=sys.stderr)
            crashed.append(name)
            entry = {"crashed": tb.strip().splitlines()[-1], "traceback": tb,
                     "elapsed_s": time.perf_counter() - t0}
        run.update(finished_utc=datetime.now(UTC).isoformat(timespec="seconds"),
                   load_average_end=list(os.getloadavg()))
        entries[name] = jsonable({**entry, "run": run})

    last_run = {"started_utc": started, "command": info["command"], "benchmarks": mods,
                "elapsed_s": time.perf_counter() - t_all}
    bench_json = args.out / "bench.json"
    doc = merge_bench_json(_read_json(bench_json), entries, last_run, known)
    path = write_json(bench_json, jsonable(doc))
    print(f"\nwrote {path} ({last_run['elapsed_s']:.1f} s in all; "
          f"entries updated: {', '.join(mods)})")
    if not args.no_results:
        try:
            old = parse_results(args.results.read_text(encoding="utf-8"))
        except FileNotFoundError:
            old = {}
        gone = sorted(set(old) - set(known))
        if gone:
            print(f"note: sections of benchmarks that no longer exist dropped: {', '.join(gone)}")
        sections = merge_sections(old, {n: section_markdown(n, e) for n, e in entries.items()},
                                  known)
        args.results.parent.mkdir(parents=True, exist_ok=True)
        args.results.write_text(results_markdown(sections), encoding="utf-8")
        kept = [n for n in sections if n not in entries]
        print(f"wrote {args.results} (sections replaced: {', '.join(mods)}; kept: "
              f"{', '.join(kept) or 'none'})")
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
