"""``design --controller FAMILY [--optimise METRIC]`` and ``compare-designs`` through CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

import ev3drive.apps.cli  # noqa: F401  (registers every command)
from ev3drive.apps.cli.app import app
from ev3drive.design.certify import certify_box
from ev3drive.design.families import family_from_box
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs

runner = CliRunner()


def _run(args: list[str]):
    return runner.invoke(app, args, catch_exceptions=False)


def test_design_controller_pid_reports_the_rule_and_its_certificate(tmp_path: Path) -> None:
    out = tmp_path / "d"
    r = _run(["design", "--controller", "pid", "--json", "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    want = certify_box(family_from_box("pid", LAB_MODEL_BOX, FeedbackSpecs()), LAB_MODEL_BOX)
    assert data["controller"] == "pid"
    assert data["design"]["family"] == "pid"
    assert data["certificate"]["worst"]["min_headroom"] == pytest.approx(want.min_headroom,
                                                                         rel=1e-12)
    assert data["certificate"]["worst"]["binding"] == "saturation"
    assert data["one_more_delay"]["passed"] is True
    assert json.loads((out / "design.json").read_text()) == data


def test_design_optimise_lead_states_optimum_binding_and_delay(tmp_path: Path) -> None:
    out = tmp_path / "d"
    r = _run(["design", "--controller", "lead", "--optimise", "margin", "--evals", "8",
              "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "optimised for the worst margin" in r.stdout
    assert "Ts 5 ms, delay 0: " in r.stdout and "one more sample of delay: Ts 5 ms, delay 1" \
        in r.stdout
    data = json.loads((out / "design.json").read_text())
    opt = data["optimise"]
    assert opt["metric"] == "margin" and opt["evaluations"] <= 9
    # the optimum is no worse than the rule it started from (margin is maximised)
    start = certify_box(family_from_box("lead", LAB_MODEL_BOX, FeedbackSpecs()), LAB_MODEL_BOX)
    assert opt["value"] >= start.min_headroom - 1e-12


@pytest.mark.parametrize(("args", "name", "value"), [
    (["design", "--controller", "pd"], "--controller", "pd"),
    (["design", "--controller", "pi", "--optimise", "speed"], "--optimise", "speed"),
    (["design", "--controller", "pi", "--min-headroom", "1.5"], "--min-headroom",
     "needs --optimise"),
    (["compare-designs", "--families", "p,pd"], "--families", "p,pd"),
    (["compare-designs", "--robots", "-1"], "--robots", "-1"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path: Path, args: list[str], name: str,
                                              value: str) -> None:
    out = tmp_path / "o"
    r = _run([*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert name in r.stderr and value in r.stderr
    assert not out.exists()


def test_compare_designs_p_and_2dof_on_the_default_box(tmp_path: Path) -> None:
    out = tmp_path / "c"
    r = _run(["compare-designs", "--families", "p,2dof", "--evals", "6", "--robots", "0",
              "--json", "--out", str(out)])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert [d["family"] for d in data["designs"]] == ["p", "2dof"]
    assert data["timings"] == [{"ts_s": 0.005, "delay_samples": 0},
                               {"ts_s": 0.01, "delay_samples": 1}]
    p = data["designs"][0]["optimum"]
    # the yardstick is the recommendation at each timing: 3.362 at 5 ms, 3.092 at 10 ms + delay
    kcs = [d["parameters"]["kc"] for d in p["designs_per_timing"]]
    assert [round(k, 3) for k in kcs] == [3.362, 3.092]
    assert round(p["certificates"][0]["min_headroom"], 4) == 0.0848
    # both recommendations pass on the nominal detailed robot
    assert [d["nominal_passed"] for d in data["designs"][0]["detailed"]] == [True, True]
    assert "robots" not in data["designs"][0]["detailed"][0]  # --robots 0
    assert data["headline"].startswith(("beats the best Kc", "no design beats"))
    assert json.loads((out / "compare.json").read_text()) == data
