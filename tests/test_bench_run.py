"""``benchmarks/run.py``: the results file and ``bench.json`` keep one section per benchmark.

A run of some benchmarks replaces only their sections, each carrying its own run (date, commit,
machine, load); the others stay byte for byte. Stand-in ``bench_*`` modules in a scratch
folder play the benchmarks, in process: no benchmark really runs.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: A results file as run.py wrote it before sections had their own runs.
ONE_RUN_FILE = """# Benchmark results

<!-- Written by `make bench` (benchmarks/run.py); edit the benchmarks, not this file. -->

| | |
|---|---|
| date (UTC) | 2026-01-02T03:04:05+00:00 |
| commit | abc1234 |
| machine | Some CPU, 2 cores, Linux-x |
| load average at the end (1, 5, 15 min) | 2.15, 2.34, 2.42 |
| benchmarks run | bench_kept, bench_redone |
| total time | 793 s |
| ev3drive, numpy, numba | 0.1.0, 2.4.6, 0.68.1 |

## bench_kept

Ran in 192.6 s.

| case | figures | goal | result |
|---|---|---|---|
| kept case | median_s 0.2149 | goal_s 0.3 | PASS |

## bench_redone

Ran in 12.0 s.

| case | figures | goal | result |
|---|---|---|---|
| old case | median_s 9 | goal_s 1 | FAIL |
"""

_MODULE = '''
import json
from pathlib import Path


def main():
    value = json.loads(Path(__file__).with_name("{name}.json").read_text())
    if value is None:
        raise RuntimeError("{name} broke")
    return {{"case": "{name} case", "figure_ms": value, "goal_ms": 100.0,
             "status": "PASS" if value <= 100 else "FAIL"}}
'''


@pytest.fixture
def run_py(monkeypatch: pytest.MonkeyPatch) -> Iterator[ModuleType]:
    """``benchmarks/run.py`` as a module, its import-time changes to the process undone after."""
    env = {k: os.environ.get(k) for k in ("NUMBA_CACHE_DIR", "MPLBACKEND")}
    monkeypatch.setattr(sys, "path", list(sys.path))
    spec = importlib.util.spec_from_file_location("_bench_run_under_test",
                                                  ROOT / "benchmarks" / "run.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    yield mod
    for k, v in env.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture
def benches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A folder for stand-in benchmark modules, importable; they are forgotten afterwards."""
    folder = tmp_path / "benches"
    folder.mkdir()
    monkeypatch.syspath_prepend(str(folder))
    yield folder
    for p in folder.glob("bench_*.py"):
        sys.modules.pop(p.stem, None)


def _bench(folder: Path, name: str, value: float | None) -> None:
    (folder / f"{name}.py").write_text(_MODULE.format(name=name))
    (folder / f"{name}.json").write_text(json.dumps(value))


def _sections(text: str) -> dict[str, str]:
    """Each section's text, from its opening comment to the next one."""
    parts = text.split("<!-- section ")[1:]
    return {p.split(" ", 1)[0]: p for p in parts}


def _header_rows(text: str) -> dict[str, list[str]]:
    rows = {}
    for line in text.split("<!-- section ")[0].splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0].startswith("bench_"):
            rows[cells[0]] = cells[1:]
    return rows


def test_a_partial_run_replaces_only_its_sections(run_py: ModuleType, benches: Path,
                                                  tmp_path: Path) -> None:
    results, out = tmp_path / "results.md", tmp_path / "out"
    args = ["--out", str(out), "--results", str(results)]
    _bench(benches, "bench_aa", 40.0)
    _bench(benches, "bench_bb", 250.0)
    assert run_py.main(args, bench_dir=benches) == 0
    first = results.read_text()
    assert list(_sections(first)) == ["bench_aa", "bench_bb"]
    assert "| bench_bb case | figure_ms 250 | goal_ms 100 | FAIL |" in _sections(first)["bench_bb"]
    first_json = json.loads((out / "bench.json").read_text())

    # The section's own run is stamped on it; the header repeats each section's commit.
    meta = run_py.parse_results(first)["bench_bb"]["meta"]
    assert meta["commit"] == run_py._commit()
    assert len(meta["load_end"]) == 3 and meta["elapsed_s"] >= 0
    assert _header_rows(first)["bench_bb"][1] == meta["commit"]
    assert _header_rows(first)["bench_bb"][3] == "1 FAIL"

    # Rerun bb alone with a new figure: aa's section and entry are kept as they were.
    _bench(benches, "bench_bb", 75.0)
    assert run_py.main(["bench_bb", *args], bench_dir=benches) == 0
    second = results.read_text()
    assert _sections(second)["bench_aa"] == _sections(first)["bench_aa"]
    assert "| bench_bb case | figure_ms 75 | goal_ms 100 | PASS |" in _sections(second)["bench_bb"]
    assert "figure_ms 250" not in second
    assert _header_rows(second)["bench_aa"] == _header_rows(first)["bench_aa"]
    assert _header_rows(second)["bench_bb"][3] == "1 PASS"

    doc = json.loads((out / "bench.json").read_text())
    assert doc["benchmarks"]["bench_aa"] == first_json["benchmarks"]["bench_aa"]
    assert doc["benchmarks"]["bench_bb"]["result"]["figure_ms"] == 75.0
    assert doc["benchmarks"]["bench_bb"]["run"]["commit"] == meta["commit"]
    assert doc["last_run"]["benchmarks"] == ["bench_bb"]

    # A crash replaces only the crashed module's section, and the run says it crashed.
    _bench(benches, "bench_aa", None)
    assert run_py.main(["aa", *args], bench_dir=benches) == 1
    third = results.read_text()
    assert "Crashed: `RuntimeError: bench_aa broke`." in _sections(third)["bench_aa"]
    assert _header_rows(third)["bench_aa"][3] == "crashed"
    assert _sections(third)["bench_bb"] == _sections(second)["bench_bb"]

    # A module deleted since loses its section; the file reads back to the same text.
    (benches / "bench_aa.py").unlink()
    assert run_py.main(["bb", *args], bench_dir=benches) == 0
    fourth = results.read_text()
    assert list(_sections(fourth)) == ["bench_bb"]
    assert run_py.results_markdown(run_py.parse_results(fourth)) == fourth
    assert list(json.loads((out / "bench.json").read_text())["benchmarks"]) == ["bench_bb"]


def test_a_one_run_results_file_becomes_sections_that_keep_its_run(
        run_py: ModuleType, benches: Path, tmp_path: Path) -> None:
    results, out = tmp_path / "results.md", tmp_path / "out"
    results.write_text(ONE_RUN_FILE)
    out.mkdir()
    (out / "bench.json").write_text(json.dumps({
        "created_utc": "2026-01-02T03:04:05+00:00", "commit": "abc1234", "machine": "Some CPU",
        "benchmarks": {"bench_kept": {"elapsed_s": 192.6, "result": {"x": 1}},
                       "bench_redone": {"elapsed_s": 12.0, "result": {"x": 2}}}}))
    for name in ("bench_kept", "bench_redone"):
        _bench(benches, name, 50.0)
    assert run_py.main(["redone", "--out", str(out), "--results", str(results)],
                       bench_dir=benches) == 0
    text = results.read_text()
    kept = _sections(text)["bench_kept"]
    assert "| date (UTC) | 2026-01-02T03:04:05+00:00 |" in kept
    assert "| commit | abc1234 |" in kept
    assert "| machine | Some CPU, 2 cores, Linux-x |" in kept
    assert "| load average at the end (1, 5, 15 min) | 2.15, 2.34, 2.42 |" in kept
    assert "| time | 192.6 s |" in kept
    assert "| kept case | median_s 0.2149 | goal_s 0.3 | PASS |" in kept
    assert "old case" not in text and "| bench_redone case | figure_ms 50 |" in text
    rows = _header_rows(text)
    assert rows["bench_kept"][:4] == ["2026-01-02T03:04:05+00:00", "abc1234", "2.15", "1 PASS"]
    assert rows["bench_redone"][1] == run_py._commit()

    doc = json.loads((out / "bench.json").read_text())
    assert doc["benchmarks"]["bench_kept"]["result"] == {"x": 1}
    assert doc["benchmarks"]["bench_kept"]["run"]["commit"] == "abc1234"
    assert doc["benchmarks"]["bench_redone"]["result"]["figure_ms"] == 50.0


def test_a_section_comment_cannot_be_ended_by_its_own_text(run_py: ModuleType) -> None:
    meta = {"date_utc": "d", "commit": "c --> x", "machine": "m", "load_end": [1, 2, 3],
            "elapsed_s": 1.0, "versions": "v"}
    text = run_py.results_markdown({"bench_x": {"meta": meta, "text": run_py.render_section(
        "bench_x", meta, "body")}})
    assert run_py.parse_results(text)["bench_x"]["meta"] == meta


def test_a_missed_target_is_named_by_its_case_or_by_the_key_it_is_filed_under(
        run_py: ModuleType) -> None:
    res = {"cases": [{"case": "single change", "status": "FAIL"}, {"case": "ok",
                                                                    "status": "PASS"}],
           "make_demo": {"status": "PASS"}, "make_test": {"status": "FAIL"}}
    assert run_py.failures(res, "bench_x: ") == ["bench_x: single change", "bench_x: make_test"]
