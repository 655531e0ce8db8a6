"""``verify --log``: a real run's control.csv judged by the one judge, the simulation beside it.

The logs are written by the exported ev3dev2 program itself, run under the real python-ev3dev2
on the fake brick of :func:`ev3drive.export.sil.run_on_fake_brick` (a virtual clock; its motor
is the lab's model Km = 7 deg/(s %), Tm = 0.1 s). Reference values: with P = Kc = 4 on that motor
the steady lag on a 210 deg/s ramp is 210 / (Kc Km) = 7.5 deg (type-1 loop). The simulated
column takes specs 1 and 3 from the engine's own summary; its ramp error over the triangle's ramps
(measured as the log's) is cross-checked against ``verify``'s 6 s ramp run.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.export import build_spec, write_programs
from ev3drive.export.runlog import judge_log, read_control_log, read_manifest
from ev3drive.export.sil import find_c_compiler, run_on_fake_brick
from ev3drive.validate.verify import triangle_run, verify_controller

pytest.importorskip("ev3dev2")
runner = CliRunner()


def _brick_log(tmp: Path, **spec_kw) -> Path:
    """Export the ev3dev programs of ``spec_kw`` and run the control loop on the fake brick;
    return the folder holding control.csv and export.json."""
    write_programs(build_spec(**spec_kw), "ev3dev", tmp / "exp")
    run = run_on_fake_brick(tmp / "exp" / "control_loop.py", tmp / "brick")
    assert run.returncode == 0, run.stderr
    (tmp / "brick" / "export.json").write_text((tmp / "exp" / "export.json").read_text())
    return tmp / "brick"


@pytest.fixture(scope="module")
def hold_run(tmp_path_factory) -> Path:
    """verify's triangle run (two periods, then a 3 s hold: 15 s) on the brick, Kc = 4."""
    ref, length = triangle_run(build_spec().lab)
    return _brick_log(tmp_path_factory.mktemp("hold"), reference="triangle-hold",
                      duration_s=length, ident_duration_s=length)


def _edit(src: Path, dst: Path, fn) -> Path:
    lines = src.read_text().splitlines()
    dst.write_text("\n".join(fn(lines)) + "\n")
    return dst


def test_a_brick_log_is_judged_on_all_three_specs_beside_the_simulation(hold_run: Path
                                                                        ) -> None:
    res = runner.invoke(app, ["verify", "--log", str(hold_run / "control.csv"), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["passed"] and doc["outcome"] == "completed" and doc["not_judged"] == {}
    by = {(c["spec"], c["wheel"]): c for c in doc["checks"]}
    assert len(by) == 6
    # the lab model's steady lag 210 / (Kc Km) = 7.5 deg on each ramp of the triangle
    for w in ("left", "right"):
        assert by[("ramp_error", w)]["measured"] == pytest.approx(7.5, abs=0.05)
        assert by[("stable", w)]["measured"] == 0.0  # at rest: no reversal in the hold
        assert 80.0 < by[("no_saturation", w)]["measured"] < 100.0
    t = doc["timing"]
    assert (t["rows"], t["late"], t["skipped"]) == (3001, 0, 0)
    assert t["median_ms"] == pytest.approx(5.0, abs=1e-6)
    sim = {(c["spec"], c["wheel"]): c for c in doc["simulation"]["checks"]}
    assert set(sim) == set(by)


def test_the_simulated_ramp_error_over_the_triangle_is_the_ramp_runs_lag(hold_run: Path
                                                                         ) -> None:
    log = read_control_log(hold_run / "control.csv")
    j = judge_log(log, manifest=read_manifest(hold_run))
    v = verify_controller("closed-loop")  # Kc = 4 on the built-in robot: its 6 s ramp run
    ramp_run = {c.wheel: c.measured for c in v.checks if c.spec == "ramp_error"}
    sim = {c.wheel: c.measured for c in j.sim_checks if c.spec == "ramp_error"}
    assert set(sim) == {"left", "right"}
    for w, lag in sim.items():  # the triangle's ramps against the ramp run: the same steady lag
        assert lag == pytest.approx(ramp_run[w], abs=0.4)


def test_the_table_fits_80_columns_and_names_what_it_judged(hold_run: Path) -> None:
    res = runner.invoke(app, ["verify", "--log", str(hold_run / "control.csv")],
                        env={"COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    assert max(len(ln) for ln in res.stdout.splitlines()) <= 80
    assert "2 ramp error: mean error (along the slope)" in res.stdout
    assert "timing: 3001 samples at Ts 5 ms" in res.stdout
    assert "end: completed: 3001 samples" in res.stdout


def test_a_cut_log_says_which_specs_it_cannot_judge(hold_run: Path, tmp_path: Path) -> None:
    # the brick lost power at 10 s: no end line, the hold never came
    cut = _edit(hold_run / "control.csv", tmp_path / "control.csv",
                lambda ls: [ln for ln in ls[:2002]])
    (tmp_path / "export.json").write_text((hold_run / "export.json").read_text())
    res = runner.invoke(app, ["verify", "--log", str(cut), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["outcome"] == "cut"
    assert set(doc["not_judged"]) == {"stable"}
    assert "does not hold still for 3 s" in doc["not_judged"]["stable"]
    assert "stops at 10 s of 15 s" in doc["not_judged"]["stable"]
    assert all("convergence not shown" in c["detail"] for c in doc["checks"])


def test_a_log_whose_controller_output_passes_100_fails_spec_3(hold_run: Path,
                                                               tmp_path: Path) -> None:
    def boost(lines: list[str]) -> list[str]:
        head = lines[0].split(",")
        j = head.index("controller_left_pct")
        out = [lines[0]]
        for ln in lines[1:]:
            if ln.startswith("#"):
                out.append(ln)
                continue
            cells = ln.split(",")
            cells[j] = repr(float(cells[j]) * 1.2)
            out.append(",".join(cells))
        return out

    log = _edit(hold_run / "control.csv", tmp_path / "control.csv", boost)
    res = runner.invoke(app, ["verify", "--log", str(log), "--export",
                              str(hold_run / "export.json"), "--json"])
    assert res.exit_code == 1, res.output
    doc = json.loads(res.stdout)
    sat = {c["wheel"]: c for c in doc["checks"] if c["spec"] == "no_saturation"}
    assert not sat["left"]["passed"] and sat["right"]["passed"]
    assert sat["left"]["measured"] == pytest.approx(1.2 * sat["right"]["measured"], rel=1e-9)
    assert sat["left"]["detail"].startswith("first saturation at")


def test_a_ramp_log_judges_spec_2_only(tmp_path: Path) -> None:
    d = _brick_log(tmp_path, reference="ramp", duration_s=6.0, ident_duration_s=6.0)
    res = runner.invoke(app, ["verify", "--log", str(d / "control.csv"), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert {c["spec"] for c in doc["checks"]} == {"ramp_error"}
    assert set(doc["not_judged"]) == {"stable", "no_saturation"}
    assert "not the spec's triangle" in doc["not_judged"]["no_saturation"]
    for c in doc["checks"]:
        assert c["measured"] == pytest.approx(7.5, abs=0.05)
        assert c["detail"].startswith("mean error from 3 s to 6 s of the 210 deg/s ramp")


@pytest.mark.parametrize("edit,where,why", [
    (lambda ls: [",".join(ls[0].split(",")[:-1])] + ls[1:], "control.csv:1",
     "has no column 'battery_v'"),
    (lambda ls: ls[:5] + [ls[5].replace(",", ",x,", 1)] + ls[6:], "control.csv:6",
     "has 14 cells, the header 13"),
    (lambda ls: ls[:5] + ["5,oops" + ls[5][ls[5].index(",", 2):]] + ls[6:], "control.csv:6",
     "non-numeric cell"),
    (lambda ls: ls[:5] + ls[6:], "control.csv:6",
     "sample 5 after 3 whose overrun is 0: the sample index must count the Ts grid"),
])
def test_a_bad_log_exits_2_naming_file_and_line(hold_run: Path, tmp_path: Path, edit, where,
                                                why) -> None:
    log = _edit(hold_run / "control.csv", tmp_path / "control.csv", edit)
    res = runner.invoke(app, ["verify", "--log", str(log)])
    assert res.exit_code == 2, res.output
    assert where in res.output and why in res.output


def test_a_log_from_another_program_is_refused_naming_the_line(hold_run: Path,
                                                                tmp_path: Path) -> None:
    write_programs(build_spec(lab=build_spec().lab.__class__(thdot_ref_deg_s=100.0)),
                   "ev3dev", tmp_path / "other")
    res = runner.invoke(app, ["verify", "--log", str(hold_run / "control.csv"), "--export",
                              str(tmp_path / "other")])
    assert res.exit_code == 2, res.output
    assert "control.csv:3" in res.output  # sample 1, the first where the references differ
    assert "is not the reference of export.json (triangle 100 deg/s" in res.output


@pytest.mark.parametrize("args,opt", [(["--kc", "5"], "--kc"), (["--robots", "3"], "--robots"),
                                      (["--timing", "jitter:6,1,0,0"], "--timing")])
def test_options_the_program_fixes_are_refused_with_log(hold_run: Path, args, opt) -> None:
    res = runner.invoke(app, ["verify", "--log", str(hold_run / "control.csv"), *args])
    assert res.exit_code == 2, res.output
    assert opt in res.output and "not with --log" in res.output


def test_export_needs_log() -> None:
    res = runner.invoke(app, ["verify", "--export", "x"])
    assert res.exit_code == 2 and "--export" in res.output and "needs --log" in res.output


def test_read_control_log_reads_the_programs_columns(hold_run: Path) -> None:
    log = read_control_log(hold_run / "control.csv")
    assert np.array_equal(log.sample, np.arange(3001))
    assert log.outcome == "completed" and log.end.startswith("completed: 3001 samples")
    assert log.time_s[1] == pytest.approx(0.005, abs=1e-9)


@pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler (gcc, cc, clang or $CC)")
def test_a_c_log_is_judged_as_the_python_log_of_the_same_run(hold_run: Path,
                                                             tmp_path: Path) -> None:
    """The C control loop, exported from the same design and fed the encoder angles the
    ev3dev2 program read on the fake brick, writes a log that verify --log judges exactly as
    the ev3dev2 program's: the same verdicts and measured values, the same simulation beside,
    the same loop timing (to the clocks' resolution)."""
    from ev3drive.export.sil_c import run_c_program

    ref, length = triangle_run(build_spec().lab)
    write_programs(build_spec(reference="triangle-hold", duration_s=length,
                              ident_duration_s=length), "c", tmp_path / "c")
    py = read_control_log(hold_run / "control.csv")
    run, rc = run_c_program(tmp_path / "c", py.angle_deg, tmp_path / "run")
    assert rc == 0, run.stdout
    docs = []
    for log, export in ((hold_run / "control.csv", hold_run / "export.json"),
                        (tmp_path / "run" / "control.csv", tmp_path / "c" / "export.json")):
        res = runner.invoke(app, ["verify", "--log", str(log), "--export", str(export),
                                  "--json"])
        assert res.exit_code == 0, res.output
        doc = json.loads(res.stdout)
        doc.pop("log"), doc.pop("export")
        docs.append(doc)
    # the fake brick's clock is a float, the C harness's counts nanoseconds
    tp, tc = docs[0].pop("timing"), docs[1].pop("timing")
    assert tc == pytest.approx(tp, abs=1e-6)
    assert (tc["rows"], tc["late"], tc["skipped"]) == (tp["rows"], 0, 0)
    assert docs[0] == docs[1]
    assert docs[1]["passed"] and len(docs[1]["checks"]) == 6


@pytest.mark.parametrize("cell", ["1_000", "\uff15"])  # float() reads both; no logger writes them
def test_a_log_cell_is_a_number_by_the_log_readers_rules(hold_run: Path, tmp_path: Path,
                                                          cell: str) -> None:
    log = _edit(hold_run / "control.csv", tmp_path / "control.csv",
                lambda ls: ls[:5] + [cell + ls[5][ls[5].index(","):]] + ls[6:])
    res = runner.invoke(app, ["verify", "--log", str(log)])
    assert res.exit_code == 2, res.output
    row = (tmp_path / "control.csv").read_text().splitlines()[5]
    assert res.stderr == f"error: --log = 'control.csv:6': non-numeric cell in {row!r}\n"


def test_a_control_log_is_read_a_block_at_a_time_with_the_same_rows(
        hold_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks of a few hundred bytes cut rows, comments and the end line anywhere: the rows,
    their line numbers and the refusals are those of one block; a row after the end line is
    refused in whichever block it lands."""
    import ev3drive.io.files as files

    whole = read_control_log(hold_run / "control.csv")
    monkeypatch.setattr(files, "_BLOCK", 333)
    cut = read_control_log(hold_run / "control.csv")
    for f in ("sample", "time_s", "ref_deg", "controller_pct", "command_pct", "angle_deg",
              "overrun", "battery_v", "lines"):
        assert np.array_equal(getattr(cut, f), getattr(whole, f), equal_nan=True), f
    assert cut.end == whole.end
    log = _edit(hold_run / "control.csv", tmp_path / "control.csv",
                lambda ls: ls[:3000] + ["# a note", ""] + [",".join(
                    c if i != 3 else "nan" for i, c in enumerate(ls[3000].split(",")))]
                + ls[3001:] + [ls[5]])
    res = runner.invoke(app, ["verify", "--log", str(log)])
    assert res.exit_code == 2
    assert res.stderr == "error: --log = 'control.csv:3003': column ref_left_deg is not finite\n"
    log = _edit(hold_run / "control.csv", tmp_path / "control.csv", lambda ls: ls + [ls[5]])
    res = runner.invoke(app, ["verify", "--log", str(log)])
    assert res.exit_code == 2
    n = len(log.read_text().splitlines())
    assert res.stderr == (f"error: --log = 'control.csv:{n}': a row after the end line "
                          f"(# end: {whole.end})\n")


def test_a_control_log_over_the_limit_or_a_pipe_is_refused_before_it_is_read(
        hold_run: Path, tmp_path: Path) -> None:
    import os

    log = hold_run / "control.csv"
    size = log.stat().st_size
    res = runner.invoke(app, ["verify", "--log", str(log), "--max-file-mb", "0.01"])
    assert res.exit_code == 2
    assert res.stderr == (f"error: --log = {str(log)!r}: is {size:,} bytes, over the "
                          f"{int(0.01 * (1 << 20)):,} bytes --max-file-mb 0.01 allows; give a "
                          "larger --max-file-mb to read it\n")
    fifo = tmp_path / "control.csv"
    os.mkfifo(fifo)
    res = runner.invoke(app, ["verify", "--log", str(fifo)])
    assert res.exit_code == 2
    assert res.stderr == (f"error: --log = {str(fifo)!r}: is a named pipe (FIFO), not a "
                          "regular file: save the data to a file first\n")
