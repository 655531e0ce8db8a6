"""Tests of ``ev3drive identify``: by hand, fit, sweep, logs, JSON, exit codes, nothing on error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import compare_by_hand
from ev3drive.ident.logs import write_log
from ev3drive.ident.response import simulate_model
from ev3drive.model.params import LabParams, ModelRanges
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, ["identify", *args])


def _log(tmp_path: Path, delay: float = 0.02) -> Path:
    rng = np.random.default_rng(2)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.009, 0.011, 1200))])
    u = np.where((t / 6) % 1 < 0.5, 40.0, -40.0)
    y = np.column_stack([np.round(simulate_model(t, u, k, 0.1, delay_s=delay)) for k in (7, 7.4)])
    return write_log(tmp_path / "ev3.csv", IdentData(t, u, y), layout="pybricks")


def test_fit_json_default_robot(tmp_path: Path) -> None:
    r = run("--out", str(tmp_path / "o"), "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["mode"] == "fit" and doc["kind"] == "ev3drive.identify"
    for w in ("left", "right"):
        wd = doc["wheels"][w]
        assert 6.5 <= wd["km"] <= 7.5 and 0.08 <= wd["tm_s"] <= 0.12
        assert wd["km_ci95"][0] < wd["km"] < wd["km_ci95"][1]
    assert doc["shared"]["criterion"].startswith("minimax")
    assert doc["data"]["duration_s"] == 10.0  # the handout's 10 s run
    assert doc["source"]["config"]["lab"]["vm_pct"] == 30.0
    files = {p.name for p in (tmp_path / "o").iterdir() if p.name != ".ev3drive"}
    assert files == set(doc["files"]) == {"identify.json", "residuals.csv", "fit.png",
                                          "mismatch.png"}
    assert json.loads((tmp_path / "o" / "identify.json").read_text()) == doc
    header = (tmp_path / "o" / "residuals.csv").read_text().splitlines()[0]
    assert header.startswith("time_s,angle_left_deg,model_left_deg,residual_left_deg")


def test_by_hand_with_lab_names(tmp_path: Path) -> None:
    r = run("--Vm", "30", "--SqWaveFreq", "1/6", "--Km", "7", "--Tm", "0.1", "--json",
            "--out", str(tmp_path / "h"))
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["mode"] == "by_hand" and doc["km"] == 7.0
    cfg = SimConfig(lab=LabParams(vm_pct=30, sq_wave_freq_hz=1 / 6))
    c = compare_by_hand(IdentData.from_sim(simulate(cfg)), 7.0, 0.1)
    assert doc["fit_pct"]["left"] == pytest.approx(c.fit_pct[0], rel=1e-12)
    assert sorted(p.name for p in (tmp_path / "h").iterdir() if p.name != ".ev3drive") == [
        "compare.png", "identify.json"]


def test_table_output(tmp_path: Path) -> None:
    r = run("--vm", "40", "--freq", "0.5", "--out", str(tmp_path / "t"))
    assert r.exit_code == 0, r.output
    assert "Km" in r.stdout and "shared" in r.stdout and "What the model misses" in r.stdout


def test_sweep_writes_ranges_the_design_reads(tmp_path: Path) -> None:
    out = tmp_path / "s"
    r = run("--sweep", "--sweep-vm", "15,30,60", "--sweep-freq", "1/6,1", "--json", "--out",
            str(out))
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["mode"] == "sweep" and len(doc["table"]) == 6
    rg = ModelRanges.from_json((out / "ranges.json").read_text())
    assert rg.km_min < rg.km0 < rg.km_max
    assert {p.name for p in out.iterdir() if p.name != ".ev3drive"} == {
        "sweep.json", "ranges.json", "sweep.png"}
    rows = [row for row in doc["table"] if row["freq_hz"] == 1 / 6]
    assert rows[0]["km_left"] < rows[1]["km_left"] < rows[2]["km_left"]


def test_real_log_identified_with_its_delay(tmp_path: Path) -> None:
    r = run("--log", str(_log(tmp_path)), "--json", "--out", str(tmp_path / "l"))
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["source"]["type"] == "log" and doc["fit_delay"] is True
    assert doc["wheels"]["left"]["km"] == pytest.approx(7.0, rel=0.01)
    assert doc["wheels"]["right"]["km"] == pytest.approx(7.4, rel=0.01)
    assert doc["wheels"]["left"]["delay_s"] == pytest.approx(0.02, abs=0.002)
    assert doc["data"]["uniform_sampling"] is False


@pytest.mark.parametrize("args,match", [
    (["--freq", "abc"], "--freq"),
    (["--freq", "1/0"], "--freq"),
    (["--km", "7"], "both --km and --tm"),
    (["--vm", "150"], "--vm/--Vm = 150.0: must be <= 100 %"),
    (["--delay", "maybe"], "--delay"),
    (["--sweep", "--km", "7", "--tm", "0.1"], "--sweep"),
    (["--sweep", "--sweep-vm", "10,x"], "--sweep-vm"),
    (["--duration", "10.0001"], "--duration = 10.0001: must be a whole number"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path: Path, args: list[str],
                                              match: str) -> None:
    out = tmp_path / "never"
    r = run(*args, "--out", str(out), "--json")
    assert r.exit_code == 2, r.output
    assert match in r.stderr and r.stdout == ""
    assert not out.exists() or not any(out.iterdir())


def test_a_repeated_whole_millisecond_stamp_is_read_with_a_note(tmp_path: Path) -> None:
    # a Pybricks DataLog catching up after an overrun writes two rows in one millisecond
    lines = _log(tmp_path).read_text().splitlines()
    head, body = lines[0], [ln.split(", ") for ln in lines[1:]]
    body[60][0] = body[59][0]
    p = tmp_path / "catchup.csv"
    p.write_text("\n".join([head] + [", ".join(r) for r in body]) + "\n")
    r = run("--log", str(p), "--out", str(tmp_path / "o"), "--json", "--no-figures")
    assert r.exit_code == 0, r.output
    assert ("1 repeated time stamps in whole milliseconds (catchup.csv:62; a logger catching up "
            "after an overrun writes two rows in one millisecond): read in the order of the "
            "rows") in r.stderr


@pytest.mark.parametrize("corrupt,match", [
    ("nan", "NaN"), ("back", "backwards"),
    ("still", "the motor does not turn"), ("zero", "command is zero throughout"),
])
def test_bad_logs_exit_2_and_write_nothing(tmp_path: Path, corrupt: str, match: str) -> None:
    lines = _log(tmp_path).read_text().splitlines()
    head, body = lines[0], [ln.split(", ") for ln in lines[1:]]
    if corrupt == "nan":
        body[50][3] = "nan"
    elif corrupt in ("repeat", "back"):
        body[60][0] = body[59][0] if corrupt == "repeat" else str(int(body[59][0]) - 5)
    elif corrupt == "still":
        for row in body:
            row[3] = row[4] = "0"
    elif corrupt == "zero":
        for row in body:
            row[1] = row[2] = "0"
    p = tmp_path / "bad.csv"
    p.write_text("\n".join([head] + [", ".join(r) for r in body]) + "\n")
    out = tmp_path / "never"
    r = run("--log", str(p), "--out", str(out))
    assert r.exit_code == 2, r.output
    assert match in r.stderr
    assert not out.exists()


def test_help_states_units() -> None:
    r = runner.invoke(app, ["identify", "--help"], terminal_width=200)
    assert r.exit_code == 0
    # rich wraps the help in boxes: drop the box characters, then join the words
    text = " ".join(r.stdout.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())
    for phrase in ("% of supply", "Hz", "deg/(s %)", "constant Tm, s", "--SqWaveFreq", "--Vm",
                   "--Km", "--Tm", "in s or ms", "V (comma", "kg"):
        assert phrase in text, phrase


def test_outputs_are_deterministic(tmp_path: Path) -> None:
    for name in ("a", "b"):
        r = run("--km", "7", "--tm", "0.1", "--out", str(tmp_path / name))
        assert r.exit_code == 0, r.output
    for f in ("identify.json", "compare.png"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


@pytest.mark.parametrize(("args", "files"), [
    (["--km", "7", "--tm", "0.1"], ["identify.json"]),
    (["--sweep", "--sweep-vm", "20,40", "--sweep-freq", "1/6"], ["ranges.json", "sweep.json"]),
])
def test_no_figures_writes_the_numbers_only(tmp_path: Path, args: list[str],
                                            files: list[str]) -> None:
    r = run(*args, "--no-figures", "--json", "--out", str(tmp_path / "o"))
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "o").iterdir() if p.name != ".ev3drive") == files
    assert sorted(json.loads(r.stdout)["files"]) == files
