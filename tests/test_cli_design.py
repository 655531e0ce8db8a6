"""Tests of the ``design`` and ``analyze`` commands through typer's CliRunner."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

import ev3drive.apps.cli  # noqa: F401  (registers every command)
from ev3drive.apps.cli.app import app
from ev3drive.design.kc_interval import feasible_kc_interval
from ev3drive.design.openloop import design_open_loop
from ev3drive.model.params import FeedbackSpecs, ModelRanges

runner = CliRunner()


def _run(args: list[str]):
    return runner.invoke(app, args, catch_exceptions=False)


def test_design_json_matches_library(tmp_path: Path) -> None:
    out = tmp_path / "d"
    r = _run(["design", "--json", "--no-figures", "--kc", "4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert data["kc"] == 4.0 and data["sources"]["controller"]["source"] == "--kc"
    iv = feasible_kc_interval(ModelRanges(6.95, 0.095, 6.5, 7.5, 0.08, 0.12), FeedbackSpecs())
    assert data["interval"]["kc_min"] == pytest.approx(20 / 6.5, rel=1e-15)
    assert data["interval"]["kc_max"] == pytest.approx(iv.kc_max, rel=1e-12)
    assert data["interval"]["upper"]["where"] == "corner (Km_min, Tm_max)"
    assert data["interval"]["recommended_kc"] == pytest.approx(iv.recommended_kc, rel=1e-12)
    assert data["open_loop_controller"]["num_z"] == pytest.approx(
        list(design_open_loop(6.95, 0.095, 0.02, 0.005).num_z), rel=1e-12)
    assert data["versions"]["control"].startswith("0.10")
    assert data["kc_check"]["ok"] is False  # Kc = 4 saturates at (Km_min, Tm_max)
    assert [row["ts_s"] for row in data["ts_study"]] == [0.005, 0.005, 0.008, 0.008, 0.01, 0.01]
    on_disk = json.loads((out / "design.json").read_text())
    assert on_disk == data
    assert data["ts_study"][0]["kc_max_box"] == pytest.approx(iv.kc_max, rel=1e-12)
    # Reproducible: a second run writes byte-identical results.
    first = (out / "design.json").read_bytes()
    assert _run(["design", "--json", "--no-figures", "--kc", "4", "--out", str(out)]
                ).exit_code == 0
    assert (out / "design.json").read_bytes() == first
    # without --kc no gain poses as a choice: the one studied is the recommended one
    r = _run(["design", "--json", "--no-figures", "--out", str(out)])
    data = json.loads(r.stdout)
    assert data["kc"] == pytest.approx(iv.recommended_kc, rel=1e-12)
    assert data["sources"]["lines"][1] == (f"controller: Kc = {iv.recommended_kc:.4g} (the "
                                           "recommended one: no Kc chosen)")


def test_design_writes_figures_and_human_report(tmp_path: Path) -> None:
    out = tmp_path / "d"
    r = _run(["design", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert r.stderr == ""  # results go to stdout (`ev3drive design > d.txt` holds the table)
    assert "Feasible Kc interval" in r.stdout and "recommended Kc = 3.362" in r.stdout
    names = {"feasible_kc.png", "triangle_response.png", "bode_family.png", "root_locus.png",
             "ts_study.png", "design.json"}
    assert names <= {p.name for p in out.iterdir()}
    for n in names - {"design.json"}:
        assert (out / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_design_from_ranges_file_and_aliases(tmp_path: Path) -> None:
    f = tmp_path / "ranges.json"
    f.write_text(json.dumps({"ranges": json.loads(
        ModelRanges(7.0, 0.1, 6.8, 7.2, 0.09, 0.11).to_json()), "provenance": "test"}))
    r = _run(["design", "--ranges", str(f), "--Kc", "3.5", "--Ts", "0.008", "--To", "0.03",
              "--Tm0", "0.1", "--delay", "1", "--json", "--no-figures", "--out",
              str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["interval"]["ranges"]["km_min"] == 6.8 and d["kc"] == 3.5
    assert d["interval"]["specs"]["ts_s"] == 0.008 and d["interval"]["specs"]["delay_samples"] == 1
    assert d["interval"]["kc_min"] == pytest.approx(20 / 6.8)
    assert d["open_loop_controller"]["to_s"] == 0.03


@pytest.mark.parametrize(("args", "needle"), [
    (["--to", "0"], "--to"),
    (["--To", "-0.01"], "--to"),
    (["--ts", "0.02"], "--ts"),
    (["--ts", "0.05", "--to", "0.02"], "--ts"),
    (["--kc", "0"], "--kc"),
    (["--Kc", "-4"], "--kc"),
    (["--km-range", "7.5", "6.5"], "--km-range"),
    (["--tm-range", "0.12", "0.08"], "--tm-range"),
    (["--km-range", "nan", "7"], "--km-range"),
    (["--km-range", "-1", "7"], "--km-range"),
    (["--delay", "-1"], "--delay"),
])
def test_design_bad_input(tmp_path: Path, args: list[str], needle: str) -> None:
    out = tmp_path / "never"
    r = _run(["design", "--no-figures", "--out", str(out), *args])
    assert r.exit_code == 2
    assert needle in r.stderr
    assert not out.exists()  # nothing half-written


def test_design_ranges_conflicts_and_bad_files(tmp_path: Path) -> None:
    f = tmp_path / "ranges.json"
    f.write_text(ModelRanges(7.0, 0.1, 6.8, 7.2, 0.09, 0.11).to_json())
    r = _run(["design", "--ranges", str(f), "--km-range", "6", "7", "--no-figures"])
    assert r.exit_code == 2 and "not both" in r.stderr
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    r = _run(["design", "--ranges", str(bad), "--no-figures"])
    assert r.exit_code == 2 and "--ranges" in r.stderr
    inverted = tmp_path / "inv.json"
    inverted.write_text(json.dumps({"km0": 7, "tm0_s": 0.1, "km_min": 7.5, "km_max": 6.5,
                                    "tm_min_s": 0.08, "tm_max_s": 0.12}))
    r = _run(["design", "--ranges", str(inverted), "--no-figures"])
    assert r.exit_code == 2 and "km_range" in r.stderr
    r = _run(["design", "--ranges", str(tmp_path / "missing.json"), "--no-figures"])
    assert r.exit_code == 2


def test_design_infeasible_box_reports_conflict(tmp_path: Path) -> None:
    r = _run(["design", "--km-range", "3", "8", "--tm-range", "0.08", "0.2", "--json",
              "--no-figures", "--out", str(tmp_path / "o")])
    assert r.exit_code == 0  # a clear answer ("no Kc") is a successful design run
    d = json.loads(r.stdout)
    assert d["interval"]["feasible"] is False and d["interval"]["recommended_kc"] is None
    assert "ramp error" in d["interval"]["conflict"]
    r = _run(["design", "--km-range", "3", "8", "--tm-range", "0.08", "0.2", "--out",
              str(tmp_path / "o2")])
    assert r.exit_code == 0 and "infeasible:" in r.stdout


def test_analyze_open_loop(tmp_path: Path) -> None:
    out = tmp_path / "a"
    r = _run(["analyze", "open-loop", "--json", "--out", str(out)])
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert d["formulas"]["y(inf) (final value theorem)"]["expr"] == "K_m/K_m0"
    assert d["formulas"]["(1/T_OL) dT_OL/dKm at nominal"]["expr"] == "1/K_m0"
    assert d["tustin"]["den_z"] == pytest.approx([1.0, -126 / 81, 49 / 81], rel=1e-10)
    for c in d["step_family"]:
        assert c["final_value_fvt"] == pytest.approx(c["km"] / 6.95)
        assert c["max_abs_diff_closed_form_vs_sim"] < 1e-9
    assert {"ol_step_family.png", "relative_sensitivity_ol.png"} <= set(d["figures"])
    assert (out / "analyze_open_loop.json").exists()


def test_analyze_closed_loop(tmp_path: Path) -> None:
    r = _run(["analyze", "closed-loop", "--Kc", "3.5", "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    assert "ratio == S0 exactly" in r.stdout and "T_CL(s)" in r.stdout and r.stderr == ""
    d = json.loads((tmp_path / "c" / "analyze_closed_loop.json").read_text())
    assert d["ratio_equals_sensitivity"] == {"Km": True, "Tm": True}
    assert d["nominal"]["kc"] == 3.5 and math.isfinite(d["nominal"]["margins"]["phase_margin_deg"])
    assert {"relative_sensitivity_cl.png", "bode_family.png", "root_locus.png"} <= set(
        d["figures"])
    r = _run(["analyze", "sideways"])
    assert r.exit_code == 2


@pytest.mark.parametrize("cmd", ["design", "analyze"])
def test_help_states_units(cmd: str) -> None:
    r = runner.invoke(app, [cmd, "--help"], terminal_width=200, env={"COLUMNS": "200"})
    assert r.exit_code == 0
    text = " ".join(r.output.split())
    for unit in ("deg/(s %) (default 6.5 7.5)", "%/deg", "Tm box MIN MAX, s (default",
                 "Sampling period Ts, s", "time constant To, s"):
        assert unit in text, unit
    for alias in ("--Kc", "--Ts", "--To", "--Km0", "--Tm0"):
        assert alias in text


def test_design_unstable_kc_prints_unstable_not_margins(tmp_path: Path) -> None:
    r = _run(["design", "--kc", "100", "--no-figures", "--out", str(tmp_path / "d")])
    assert r.exit_code == 0, r.output
    flat = " ".join(r.output.split())
    assert ("Kc = 100: fails the specs over the box: unstable at corner (Km_max, Tm_min) "
            "(max |z| 1.0256)") in flat
    assert "inf %" not in flat and "inf deg" not in flat
    # the nominal plant's sampled loop at Kc = 100: GM and PM cells say unstable (the narrow
    # test terminal may cut the GM column to "unstab...")
    row = next(line for line in r.output.splitlines() if "100" in line and "sampled" in line)
    assert row.count("unstab") == 2
    assert "-4.72" not in r.output and "-5.09" not in r.output
