"""The whole lab in one command: verdicts read from results.json, files, reproducibility.

The workshop runs in subprocesses (two in all, under different PYTHONHASHSEED values), so the
reproducibility test compares two processes, as a grader re-running the command would: a run in
the same process as the first cannot see anything that follows the hash seed (the sympy text of
y(t) did, before the formulas were canonical).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app

runner = CliRunner()


_WARM = ("from ev3drive.sim.config import SimConfig\n"
         "from ev3drive.sim.run import simulate, simulate_batch\n"
         "simulate(SimConfig(duration_s=0.1))\n"
         "simulate_batch(SimConfig(duration_s=0.1), {'Vm': [20.0, 30.0]})\n")


def _env(hash_seed: str) -> dict[str, str]:
    return {**os.environ, "PYTHONHASHSEED": hash_seed, "MPLBACKEND": "Agg"}


def _run_workshop(out: Path, hash_seed: str) -> None:
    cmd = [sys.executable, "-m", "ev3drive", "workshop", "--out", str(out), "--no-svg",
           "--seed", "7"]
    res = subprocess.run(cmd, capture_output=True, text=True, env=_env(hash_seed), timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.fixture(scope="module")
def workshop(tmp_path_factory) -> Path:
    # Compile (or load) the simulator once before either workshop process: numba's freshly
    # compiled machine code and the same code loaded from its cache differ in the last bits
    # (sim/engine.py, model/plant.py), so a cold cache would make the first run differ from the
    # second for a reason that is not the workshop's.
    warm = subprocess.run([sys.executable, "-c", _WARM], capture_output=True, text=True,
                          env=_env("0"), timeout=900)
    assert warm.returncode == 0, warm.stderr
    out = tmp_path_factory.mktemp("ws") / "out"
    _run_workshop(out, "0")
    return out


def _results(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


def test_recommended_feedback_passes_every_spec_per_results_file(workshop):
    r = _results(workshop)
    assert r["passed"] is True
    iv = r["design"]["interval"]
    assert iv["feasible"] and iv["kc_min"] < iv["recommended_kc"] < iv["kc_max"]
    cl = r["validation"]["closed-loop"]
    for part in ("nominal", "disturbance"):
        checks = cl[part]["checks"]
        assert len(checks) == 6 and all(c["passed"] for c in checks)
        kc = cl[part]["controller_left"]["num"][0]
        assert kc == pytest.approx(iv["recommended_kc"])
    assert cl["robustness"]["failed"] == 0 and cl["robustness"]["robots"] == 207


def test_identified_ranges_feed_the_design(workshop):
    r = _results(workshop)
    rg = r["sweep"]["design"]["ranges"]
    assert 6.0 < rg["km_min"] < rg["km0"] < rg["km_max"] < 8.5
    assert 0.07 < rg["tm_min_s"] < rg["tm0_s"] < rg["tm_max_s"] < 0.12
    assert r["design"]["interval"]["lower"]["kc"] == pytest.approx(20.0 / rg["km_min"])
    ranges_file = json.loads((workshop / "identify" / "ranges.json").read_text())
    assert ranges_file["ranges"] == rg
    # the open-loop scheme is not robust: it fails the ramp spec on the detailed robot
    ol = r["validation"]["open-loop"]["nominal"]
    assert not ol["passed"]
    assert {c["spec"] for c in ol["checks"] if not c["passed"]} == {"ramp_error"}


def test_every_named_figure_and_data_file_exists(workshop):
    data = _results(workshop)["data"]
    assert "identify/test.csv" in data and "validation/closed-loop_ramp.csv" in data
    for p in data:
        assert (workshop / p).is_file(), p
    figs = _results(workshop)["figures"]
    names = [p for paths in figs.values() for p in paths]
    assert len(names) >= 20
    for p in names:
        assert (workshop / p).is_file(), p


def test_report_fits_the_page_limit_and_is_offline(workshop):
    from pypdf import PdfReader

    from ev3drive.report.html import network_references

    rep = _results(workshop)["report"]
    pdf = workshop / rep["pdf"]
    pages = len(PdfReader(pdf).pages)  # read back from the file, not from the renderer
    assert 1 <= pages <= 6 and pages == rep["pdf_pages"]
    text = " ".join(p.extract_text() for p in PdfReader(pdf).pages)
    for title in ("Introduction", "System modelling", "Control design",
                  "Implementation and testing", "Conclusions"):
        assert title in text
    for fig in rep["figures"]:
        assert (workshop / fig).is_file(), fig
    html = (workshop / rep["html"]).read_text()
    assert network_references(html) == []
    assert html.count("<img") + html.count("<svg") >= len(rep["figures"])
    # a number in the text comes from the results: the recommended gain, formatted
    kc = _results(workshop)["design"]["interval"]["recommended_kc"]
    assert f"{kc:.3g}" in text


def test_same_seed_gives_identical_results(workshop, tmp_path):
    # another process, another hash seed: the same results.json, HTML and PDF bytes
    again = tmp_path / "again"
    _run_workshop(again, "5")
    for name in ("results.json", "identify/ranges.json", "report/report.html",
                 "report/report.pdf"):
        assert (again / name).read_bytes() == (workshop / name).read_bytes(), name


def test_bad_parameter_file_leaves_nothing(tmp_path):
    bad = tmp_path / "p.toml"
    bad.write_text("[lab]\nTm = -1\n")
    out = tmp_path / "never"
    res = runner.invoke(app, ["workshop", "--params", str(bad), "--out", str(out)])
    assert res.exit_code == 2
    assert not out.exists()
