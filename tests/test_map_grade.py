"""The certificate on the command line: ``verify --epsilon``, ``ev3drive map``, ``ev3drive grade``
(its bad options; the class itself is ``tests/test_grade.py``).

Bad input exits 2 with one ``error:`` line naming the option and writes nothing; results go to
stdout; resuming from ``--store`` runs no chunk twice.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.plots.certmap import feasible_outline

runner = CliRunner()
# E 0.2, D 0.01: 21 robots (tests/test_certificate.py)
CERT = ["verify", "--kc", "3.6", "--epsilon", "0.2", "--delta", "0.01", "--chunk-size", "8"]

BAD: list[tuple[list[str], str, str]] = [
    (["verify", "--delta", "0.1"], "--delta", "needs --epsilon"),
    (["verify", "--dry-run"], "--dry-run", "needs --epsilon"),
    (["verify", "--store", "st"], "--store", "st"),
    (["verify", "--workers", "2"], "--workers", "needs --epsilon"),
    (["verify", "--epsilon", "0"], "--epsilon", "0"),
    (["verify", "--epsilon", "1.5"], "--epsilon", "1.5"),
    (["verify", "--epsilon", "x"], "--epsilon", "x"),
    (["verify", "--epsilon", "0.1", "--delta", "1"], "--delta", "1"),
    (["verify", "--epsilon", "0.1", "--robots", "5"], "--robots", "5"),
    (["verify", "--epsilon", "0.1", "--bound", "best"], "--bound", "best"),
    (["verify", "--epsilon", "0.1", "--workers", "0"], "--workers", "0"),
    (["verify", "--epsilon", "0.1", "--workers", "2", "--scheduler", "tcp://h:1"],
     "--workers", "2"),
    (["verify", "--epsilon", "0.1", "--chunk-size", "0"], "--chunk-size", "0"),
    (["verify", "--epsilon", "0.1", "--store", "afile"], "--store", "afile"),
    (["verify", "--epsilon", "1e-4", "--bound", "estimate"], "--epsilon", "0.0001"),
    (["verify", "--epsilon", "0.1", "--population", "nofile.toml"], "--population",
     "nofile.toml"),
    (["map", "--kc", "2:6"], "--kc", "2:6"),
    (["map", "--kc", "6:2:5"], "--kc", "6:2:5"),
    (["map", "--kc", "2:6:0"], "--kc", "2:6:0"),
    (["map", "--kc", "-1,2"], "--kc", "-1,2"),
    (["map", "--ts", "0.01,x"], "--ts", "x"),
    (["map", "--delay", "2"], "--delay", "2"),
    (["map", "--delay", "0,0"], "--delay", "0,0"),
    (["map", "--robots", "0"], "--robots", "0"),
    (["map", "--kc", "1:9:101", "--ts", "1:2:101"], "--kc", "10201 cells"),
    (["map", "--out", "afile"], "--out", "afile"),
    (["map", "--workers", "1", "--scheduler", "tcp://h:1"], "--workers", "1"),
    (["grade", "nodir", "--seed", "1"], "DIR", "nodir"),
    (["grade", "empty"], "--seed", "not given"),
    (["grade", "empty", "--seed", "1"], "DIR", "holds no submissions"),
    (["grade", "empty", "--seed", "1", "--epsilon", "2"], "--epsilon", "2"),
    (["grade", "empty", "--seed", "1", "--out", "afile"], "--out", "afile"),
    (["grade", "empty", "--seed", "1", "--workers", "1", "--scheduler", "tcp://h:1"],
     "--workers", "1"),
]


@pytest.mark.parametrize(("args", "option", "value"), BAD, ids=[" ".join(a) for a, _, _ in BAD])
def test_bad_option_exits_2_naming_it_and_writes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], option: str,
        value: str) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("keep")
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("no designs")
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert option in lines[0] and value in lines[0], lines[0]
    assert res.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "empty"]
    assert sorted(p.name for p in (tmp_path / "empty").iterdir()) == ["readme.txt"]


def test_dry_run_prints_n_and_the_statement_and_runs_nothing(tmp_path: Path) -> None:
    res = runner.invoke(app, ["verify", "--epsilon", "0.001", "--delta", "1e-6", "--dry-run",
                              "--store", str(tmp_path / "st")])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    # first what is verified and where it came from, then the plan
    assert [ln.split(":")[0] for ln in lines[:4]] == ["robot", "model", "controller",
                                                      "conditions"]
    lines = lines[4:]
    assert lines[0] == ("robots needed: 13809 (N >= ln(1/D) / ln(1/(1 - E)) = ln(1/1e-06) / "
                        "ln(1/(1 - 0.001)), so N = 13809)")
    assert lines[1].startswith("If all 13809 random robots pass, a robot of the population "
                               "fails with probability at most 0.001")
    assert lines[-1] == "7 chunks of up to 2000 robots, seed 0; dry run, nothing ran"
    assert not (tmp_path / "st").exists()
    res = runner.invoke(app, ["verify", "--epsilon", "0.01", "--bound", "estimate",
                              "--dry-run", "--json"])
    doc = json.loads(res.stdout)
    assert (doc["plan"]["n_robots"], doc["chunks"]) == (72_544, 37)
    assert doc["population"]["parameters"][0]["name"] == "battery_v"


def test_certificate_run_stores_chunks_and_a_rerun_resumes(tmp_path: Path) -> None:
    store = tmp_path / "st"
    res = runner.invoke(app, [*CERT, "--store", str(store), "--json"])
    assert res.exit_code == 0, res.output
    cert = json.loads(res.stdout)["certificate"]
    assert (cert["robots"], cert["failed"], cert["holds"]) == (21, 0, True)
    assert res.stderr.splitlines() == ["certificate: 21 robots in chunks of 8 on this process",
                                       "[1/3] chunk 1/3", "[2/3] chunk 2/3", "[3/3] chunk 3/3"]
    assert sorted(p.name for p in store.iterdir()) == [
        "chunk-000000.parquet", "chunk-000001.parquet", "chunk-000002.parquet",
        "manifest.json"]
    # an interrupted run lost its last chunk: the rerun runs that one only, same answer
    (store / "chunk-000002.parquet").unlink()
    again = runner.invoke(app, [*CERT, "--store", str(store), "--json"])
    assert again.exit_code == 0, again.output
    assert "[3/3] chunk 3/3" in again.stderr and "chunk 1/3" not in again.stderr
    assert json.loads(again.stdout)["certificate"] == cert
    # another seed on the same store is refused, and the store is left as it was
    other = runner.invoke(app, [*CERT, "--store", str(store), "--seed", "1"])
    assert other.exit_code == 2 and "--store" in other.stderr and "'seed'" in other.stderr
    assert len(list(store.iterdir())) == 4


def test_a_certificate_killed_halfway_resumes_to_the_uninterrupted_one(tmp_path: Path) -> None:
    # a real kill: the process gets SIGKILL as soon as its first chunk is stored (E 0.01,
    # D 0.01: 459 robots in 92 chunks of 5), the rerun does the rest, and the certificate is
    # the one of a run that was never interrupted
    import os
    import signal
    import subprocess
    import sys
    import time

    args = ["verify", "--kc", "3.6", "--epsilon", "0.01", "--delta", "0.01", "--chunk-size",
            "5", "--json"]
    store = tmp_path / "st"
    cmd = [sys.executable, "-m", "ev3drive", *args, "--store", str(store)]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 120
    while not list(store.glob("chunk-*.parquet")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    stored = len(list(store.glob("chunk-*.parquet")))
    assert 1 <= stored < 92, stored  # killed halfway, not after the last chunk
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"[{stored + 1}/92]" in again.stderr and "[1/92]" not in again.stderr
    whole = runner.invoke(app, [*args, "--store", str(tmp_path / "whole")])
    assert whole.exit_code == 0, whole.output
    assert json.loads(again.stdout)["certificate"] == json.loads(whole.stdout)["certificate"]
    # a chunk being written when the kill came left at most its temporary file, which the
    # rerun wrote again and renamed: nothing half-written stays
    assert sorted(p.suffix for p in store.iterdir()) == [".json"] + [".parquet"] * 92


def test_certificate_failure_exits_1_with_the_statement() -> None:
    res = runner.invoke(app, [*CERT[:1], "--kc", "8", *CERT[3:]])
    assert res.exit_code == 1, res.output
    assert "No certificate: 21 of 21 random robots failed" in res.stdout


@pytest.mark.slow
def test_workers_2_on_a_local_cluster_gives_the_in_process_certificate() -> None:
    # the CLI starts a LocalCluster of two worker processes and closes it
    plain = runner.invoke(app, [*CERT, "--json"])
    dask = runner.invoke(app, [*CERT, "--json", "--workers", "2"])
    assert dask.exit_code == 0, dask.output
    assert "local Dask cluster of 2 workers" in dask.stderr
    assert json.loads(dask.stdout)["certificate"] == json.loads(plain.stdout)["certificate"]


def test_map_writes_the_grid_and_outlines_the_feasible_cells(tmp_path: Path) -> None:
    out = tmp_path / "m"
    res = runner.invoke(app, ["map", "--kc", "2,3.6,8", "--ts", "0.005,0.01", "--delay", "0,1",
                              "--robots", "10", "--chunk-size", "5", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir() if p.name != ".ev3drive") == [
        "map.csv", "map.json", "map.png"]
    with open(out / "map.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 12
    by = {(float(r["kc"]), float(r["ts_s"]), int(r["delay"])): r for r in rows}
    for ts in (0.005, 0.01):
        for delay in (0, 1):
            # Kc 2 misses the ramp spec and Kc 8 saturates on every robot; 3.6 passes all
            assert int(by[(2.0, ts, delay)]["failed"]) == 10
            assert float(by[(2.0, ts, delay)]["worst_ramp_error"]) > 10.5
            assert int(by[(8.0, ts, delay)]["failed"]) == 10
            assert float(by[(8.0, ts, delay)]["worst_no_saturation"]) > 100
            assert by[(3.6, ts, delay)]["pass_rate"] == "1.0"
    doc = json.loads((out / "map.json").read_text())
    assert doc["feasible"] == [[[False, True, False]] * 2] * 2
    assert "3.6 to 3.6 (1 of 3)" in res.stdout
    # the studio (and the report) read map.json back: the same grid, counts and worst values
    from ev3drive.encoding import dumps
    from ev3drive.validate.passmap import PassRateMap

    back = PassRateMap.from_dict(doc, "map.json")
    # (a diverged robot's ramp error is NaN, null in the file: compared as JSON)
    assert None in doc["worst"]["ramp_error"][1][1]
    assert json.loads(dumps(back.to_dict())) == {k: v for k, v in doc.items()
                                                 if k not in ("versions", "sources")}


@pytest.mark.parametrize(("change", "needle"), [
    ({"kind": "ev3drive.verify"}, "map.json kind = 'ev3drive.verify': is not 'ev3drive.map'"),
    ({"kc": [3.0, -1.0]}, "map.json kc = '[3.0, -1.0]': must be a non-empty list of positive"),
    ({"delays": [0, 2]}, "map.json delays = '[0, 2]': must list 0 and/or 1 once"),
    ({"failed": [[[0]]]}, "map.json failed = '[[[0]]]': must be an array [delay][ts][kc] "
                             "of shape (1, 1, 2)"),
    ({"failed": [[[0, 9]]]}, "map.json failed = '[[[0, 9]]]': must hold whole counts in [0, 4]"),
    ({"worst": {}}, "map.json worst = '{}': must hold ['stable', 'ramp_error', 'no_saturation']"),
    ({"robots": 0}, "map.json robots = 0: must be a whole number >= 1"),
    ({"seed": None}, "map.json seed = None: must be a whole number >= 0"),
])
def test_a_bad_map_document_is_refused_naming_the_field(change, needle) -> None:
    from ev3drive.errors import Ev3DriveError
    from ev3drive.validate.passmap import PassRateMap

    doc = {"kind": "ev3drive.map", "kc": [3.0, 4.0], "ts_s": [0.005], "delays": [0],
           "robots": 4, "seed": 0, "failed": [[[1, 0]]],
           "worst": {s: [[[0.5, 0.4]]] for s in ("stable", "ramp_error", "no_saturation")},
           "limits": {"stable": 4.0, "ramp_error": 10.5, "no_saturation": 100.0},
           "population": {"description": "", "parameters": [
               {"name": "battery_v", "law": "uniform", "low": 7.0, "high": 8.0}]}}
    assert PassRateMap.from_dict(doc, "map.json").failed.tolist() == [[[1, 0]]]
    with pytest.raises(Ev3DriveError) as err:
        PassRateMap.from_dict({**doc, **change}, "map.json")
    assert needle in str(err.value)
    doc.pop("limits")
    with pytest.raises(Ev3DriveError, match="map.json limits = None: is missing"):
        PassRateMap.from_dict(doc, "map.json")


def test_feasible_outline_follows_the_cells() -> None:
    mask = np.array([[True, True], [True, False]])  # an L of three cells
    segs = feasible_outline(mask)
    assert len(segs) == 8  # the L's perimeter in unit edges
    assert ((1, 1), (2, 1)) in segs and ((1, 1), (1, 2)) in segs  # the inner corner
    assert feasible_outline(np.zeros((2, 2), bool)) == []


def _small_map_doc(failed: list, ts_s: list[float], delays: list[int]) -> dict:
    """A map document with the given failed counts (4 robots, Kc 3, 3.5, 4, 4.5)."""
    shape_worst = [[[0.5] * 4 for _ in ts_s] for _ in delays]
    return {"kind": "ev3drive.map", "kc": [3.0, 3.5, 4.0, 4.5], "ts_s": ts_s,
            "delays": delays, "robots": 4, "seed": 3, "failed": failed,
            "worst": {s: shape_worst for s in ("stable", "ramp_error", "no_saturation")},
            "limits": {"stable": 4.0, "ramp_error": 10.5, "no_saturation": 100.0},
            "population": {"description": "class robots", "parameters": [
                {"name": "battery_v", "law": "uniform", "low": 7.0, "high": 8.0},
                {"name": "mass_kg", "law": "uniform", "low": 0.7, "high": 1.3}]}}


def test_map_summary_gives_the_grid_the_all_pass_share_and_the_design_row() -> None:
    # what `ev3drive report --map` states, computed beside the map
    from ev3drive.validate.passmap import PassRateMap

    failed = [[[4, 0, 1, 0], [4, 0, 0, 2]],   # delay 0: Ts 5 ms, Ts 10 ms
              [[4, 0, 4, 4], [4, 4, 4, 4]]]   # delay 1
    m = PassRateMap.from_dict(_small_map_doc(failed, [0.005, 0.01], [0, 1]), "m.json")
    # the lab's 5 ms as `--ts 0.005:0.01:2` (numpy.linspace) writes it, a last bit off
    ts = 0.005 * (1 + 1e-15)
    assert m.summary(3.6, ts) == {
        "n_kc": 4, "n_ts": 2, "cells": 16, "kc_min": 3.0, "kc_max": 4.5,
        "ts_min_s": 0.005, "ts_max_s": 0.01, "delays": [0, 1], "robots": 4, "seed": 3,
        "population": "class robots", "population_parameters": 2,
        "all_pass_cells": 5, "all_pass_fraction": 5 / 16,
        "design_kc": 3.6, "design_ts_s": ts, "design_ts_row": 0, "design_on_grid": True,
        # at 5 ms without delay Kc 3.5 and 4.5 pass, 4.0 does not: the span and the count
        "design_all_pass": {"cells": 2, "kc_min": 3.5, "kc_max": 4.5}}
    # at 10 ms; a gain off the grid's span is not marked, the row is still read
    off = m.summary(5.0, 0.01)
    assert (off["design_ts_row"], off["design_on_grid"], off["design_all_pass"]) == \
        (1, False, {"cells": 2, "kc_min": 3.5, "kc_max": 4.0})
    # a period that is not on the grid has no row; no gain (none feasible) no mark
    assert [m.summary(3.6, 0.008)[k] for k in ("design_ts_row", "design_on_grid",
                                               "design_all_pass")] == [None, False, None]
    assert m.summary(None, 0.005)["design_on_grid"] is False
    # a row where no cell passes every robot: none, not an empty range
    none = PassRateMap.from_dict(_small_map_doc([[[1, 1, 1, 1]]], [0.005], [0]), "m.json")
    assert none.summary(3.6, 0.005)["design_all_pass"] == \
        {"cells": 0, "kc_min": None, "kc_max": None}
    assert none.summary(3.6, 0.005)["all_pass_fraction"] == 0.0
    # a map of delay 1 only has no row without delay at the design's period
    late = PassRateMap.from_dict(_small_map_doc([[[0, 0, 0, 0]]], [0.005], [1]), "m.json")
    s = late.summary(3.6, 0.005)
    assert (s["design_all_pass"], s["design_on_grid"], s["all_pass_cells"]) == (None, True, 4)


def test_a_map_whose_axis_does_not_increase_is_refused() -> None:
    from ev3drive.errors import Ev3DriveError
    from ev3drive.validate.passmap import PassRateMap

    doc = _small_map_doc([[[0, 0, 0, 0], [0, 0, 0, 0]]], [0.01, 0.005], [0])
    m = PassRateMap.from_dict(doc, "m.json")  # from_dict takes it: the shapes agree
    with pytest.raises(Ev3DriveError) as err:
        m.require_increasing_axes("m.json")
    assert str(err.value) == ("m.json ts_s = '[0.01, 0.005]': must increase (as `ev3drive "
                              "map --kc lo:hi:n` writes it)")
    PassRateMap.from_dict({**doc, "ts_s": [0.005, 0.01]}).require_increasing_axes()
