"""The synchronisation layer on the command line: simulate --sync and verify --sync."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.design.sync import design_sync
from ev3drive.model.controllers import proportional
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs
from ev3drive.sim.config import SimConfig
from ev3drive.validate.straight import path_error_mm, sync_comparison

runner = CliRunner()


@pytest.fixture(scope="module")
def rule():
    # the default closed loop: P with the lab's Kc = 4 at Ts = 5 ms
    return design_sync(proportional(4.0), LAB_MODEL_BOX, FeedbackSpecs())


@pytest.mark.parametrize("push", [True, False], ids=["pushes", "no-pushes"])
def test_simulate_sync_auto_cuts_the_path_error_as_the_library_says(
        tmp_path: Path, rule, push: bool) -> None:
    out = tmp_path / "s"
    args = ["simulate", "--mode", "closed-loop", "--sync", "auto", "--out", str(out), "--json"]
    r = runner.invoke(app, [*args, "--disturbance" if push else "--no-disturbance"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    s = doc["sync"]
    # auto is the library's rule: kp and its linear prediction (motors 5 % apart)
    assert s["kp"] == rule.kp == 4.0
    assert s["rule"] == rule.to_dict()
    assert rule.path_error_mm[1] < 0.5 * rule.path_error_mm[0]
    # and on the detailed robot (motors a few % apart, with or without the SW5 pushes) the
    # layer cuts the path error by more than half too
    pe = s["path_error_mm"]
    assert pe["with"] < 0.5 * pe["without"], pe
    # the numbers are the library's comparison of the same run
    cfg = SimConfig("closed-loop", disturbance=push)
    comp = sync_comparison(cfg, rule.kp)
    assert (pe["without"], pe["with"]) == comp.path_error_mm
    assert path_error_mm(comp.with_sync) == pe["with"]
    # the written run is the one with the layer; its sidecar reproduces it
    assert doc["config"]["sim"]["sync_kp"] == 4.0
    stem = "closed-loop-disturbance" if push else "closed-loop"
    assert str(out / f"{stem}_sync_xy.png") in doc["files"]
    assert (out / f"{stem}_sync_xy.png").stat().st_size > 10_000


def test_simulate_sync_gain_zero_changes_nothing(tmp_path: Path) -> None:
    r = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--disturbance", "--sync", "0",
                            "--no-figures", "--out", str(tmp_path / "s"), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)["sync"]
    assert s["kp"] == 0.0 and s["rule"] is None
    assert s["path_error_mm"]["with"] == s["path_error_mm"]["without"] > 1.0


def test_simulate_sync_prints_before_and_after(tmp_path: Path) -> None:
    r = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--disturbance", "--sync",
                            "2.5", "--no-figures", "--out", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    text = " ".join(r.stdout.split())
    assert "sync kp 2.5 %/deg path error (max |y|) without sync" in text
    assert "(auto:" not in text


@pytest.mark.parametrize("args,value", [
    (["simulate", "--mode", "closed-loop", "--sync", "fast"], "fast"),
    (["simulate", "--mode", "closed-loop", "--sync", "-1"], "-1"),
    (["simulate", "--mode", "open-loop", "--sync", "auto"], "auto"),
    (["simulate", "--mode", "identify", "--sync", "1"], "1"),
    (["verify", "--controller", "open-loop", "--sync", "auto"], "auto"),
    (["verify", "--sync", "2", "--epsilon", "0.1"], "2"),
])
def test_sync_bad_input_exit_2_nothing_written(tmp_path: Path, args: list[str],
                                               value: str) -> None:
    out = tmp_path / "o"
    r = runner.invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    msg = " ".join(r.output.split())
    assert "--sync" in msg and value in msg, msg
    assert not out.exists() and not list(tmp_path.iterdir())


def test_verify_sync_runs_the_checks_with_the_layer(tmp_path: Path, rule) -> None:
    out = tmp_path / "v"
    r = runner.invoke(app, ["verify", "--disturbance", "--sync", "auto", "--out", str(out),
                            "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    s = doc["sync"]
    assert s["kp"] == rule.kp and s["passed_without"] is True and doc["passed"] is True
    assert s["path_error_mm"]["with"] < 0.5 * s["path_error_mm"]["without"]
    assert sorted(p.name for p in out.iterdir() if p.name != ".ev3drive") == [
        "verify.json", "verify_ramp.csv", "verify_ramp.params.json", "verify_sync_xy.png",
        "verify_triangle.csv", "verify_triangle.params.json"]
    side = json.loads((out / "verify_triangle.params.json").read_text())
    assert side["sim"]["sync_kp"] == rule.kp
