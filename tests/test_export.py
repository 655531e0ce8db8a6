"""``ev3drive export``: the generated brick programs, in the loop against the simulator.

Software in the loop: each generated program runs (Python under CPython with stand-in
``pybricks``/``ev3dev2`` packages and a virtual clock; the C core compiled with gcc and a test
driver) on the encoder angles of an ev3drive simulation of the same controller and reference,
and its commands must equal the simulation's ``command_pct`` at every sample, bit for bit.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.design.families import PIDesign, ProportionalDesign, TwoDOFDesign
from ev3drive.export import build_spec, programs, write_programs
from ev3drive.export.c_target import CFLAGS
from ev3drive.export.runlog import read_control_log
from ev3drive.export.sil import fake_sysfs, find_c_compiler, run_c_core, run_python_program
from ev3drive.export.sil_c import run_c_program
from ev3drive.export.spec import PHASE_EPS, ExportSpec, c_float, py_float
from ev3drive.ident.logs import read_log
from ev3drive.model import signals
from ev3drive.model.params import LabParams
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate

runner = CliRunner()
CC = find_c_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (gcc, cc, clang or $CC) on PATH")

# a non-trivial controller on the error: two zeros, poles 0.5 and 0.4, den[0] != 1
NUM_ERR = [10.0, -14.0, 4.8]
DEN_ERR = [2.0, -1.8, 0.4]

CASES = {
    "P4": dict(controller="closed-loop", kc=4.0),
    "P12-saturating": dict(controller="closed-loop", kc=12.0),
    "C_OL": dict(controller="open-loop"),
    "numden-error": dict(controller="closed-loop", num=NUM_ERR, den=DEN_ERR),
    "P4-delay": dict(controller="closed-loop", kc=4.0, delay_samples=1),
    # open loop on a ramp drifts from the reference by more than the abort's 90 deg in 10 s
    "C_OL-ramp": dict(controller="open-loop", reference="ramp", ramp_slope_deg_s=150.0,
                      abort_error_deg=0.0),
    # the families with the extra paths: 2DOF's feedforward on the reference (the optimised
    # design of the comparison) and a PI whose integrator winds up against the saturation
    "2DOF": dict(family=TwoDOFDesign(0.005, feedback=ProportionalDesign(0.005, kc=1.484),
                                     to_s=0.0277)),
    "PI-aw-saturating": dict(family=PIDesign(0.005, kp=12.0, ti_s=0.3, aw_beta=1.0)),
    "PI-aw-half-delay": dict(family=PIDesign(0.005, kp=12.0, ti_s=0.3, aw_beta=0.5),
                             delay_samples=1),
}


def _sim(spec: ExportSpec):
    mode = "open-loop" if spec.controller.input == "reference" else "closed-loop"
    cfg = SimConfig(mode=mode, lab=spec.lab, reference=spec.reference,
                    controller_left=spec.controller, controller_right=spec.controller,
                    delay_samples=spec.delay_samples, duration_s=spec.duration_s)
    return simulate(cfg)


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request, tmp_path_factory):
    name = request.param
    spec = build_spec(**CASES[name])
    res = _sim(spec)
    assert np.isfinite(res.angle_deg).all()
    return name, spec, res, tmp_path_factory.mktemp(name)


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    header = [h.strip() for h in lines[0].split(",")]
    data = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
    return {h: data[:, j] for j, h in enumerate(header)}


@pytest.mark.parametrize("name", ["P12-saturating", "PI-aw-saturating", "PI-aw-half-delay"])
def test_saturating_case_saturates(name: str) -> None:
    res = _sim(build_spec(**CASES[name]))
    assert np.abs(res.controller_pct).max() > 100.0
    assert np.abs(res.command_pct).max() == 100.0


# --- the families' feedforward and anti-windup: test vectors from the simulator ------------

FAMILY_CASES = {"2DOF": CASES["2DOF"], "PI-aw-saturating": CASES["PI-aw-saturating"],
                "PI-aw-half-delay": CASES["PI-aw-half-delay"]}


def _program_core(path: Path, **override: object) -> dict:
    """Execute the controller core of a generated program (its hardware-free part)."""
    text = path.read_text()
    start = text.index("# ---- controller core")
    end = text.index("# ---- end of the controller core")
    ns: dict = {"math": math}
    exec(text[start:end], ns)  # noqa: S102 - our own generated code
    ns.update(override)
    return ns


@pytest.fixture(scope="module", params=sorted(FAMILY_CASES))
def family_vectors(request, tmp_path_factory):
    from ev3drive.export.vectors import controller_vectors

    spec = build_spec(**FAMILY_CASES[request.param])
    vec = controller_vectors(spec)
    d = tmp_path_factory.mktemp(request.param)
    write_programs(spec, "pybricks", d / "pybricks")
    write_programs(spec, "ev3dev", d / "ev3dev")
    return request.param, spec, vec, d


def _step_through(ns: dict, vec) -> tuple[np.ndarray, np.ndarray]:
    ctrl = ns["Controller"]()
    out = [ctrl.update(r, a) for r, a in zip(vec.ref_deg, vec.angle_deg, strict=True)]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


@pytest.mark.parametrize("target", ["pybricks", "ev3dev"])
def test_program_step_function_matches_the_simulators_controller_on_test_vectors(
        family_vectors, target: str) -> None:
    name, spec, vec, d = family_vectors
    # the sequence saturates both ways: +-150 deg steps against a +-100 % command
    assert vec.limit_pct == spec.command_limit_pct == 100.0
    assert vec.saturated_samples >= 10, name
    assert vec.command_pct.max() == 100.0 and vec.command_pct.min() == -100.0
    u, cmd = _step_through(_program_core(d / target / "control_loop.py"), vec)
    np.testing.assert_allclose(u, vec.u_pct, rtol=0, atol=1e-9)
    assert np.array_equal(cmd, vec.command_pct)


def test_without_the_extra_path_the_program_would_run_another_law(family_vectors) -> None:
    # the check above can fail: drop the feedforward (2DOF) or the back-calculation (PI) from
    # the generated core and the outputs leave the simulator's by whole percents
    name, spec, vec, d = family_vectors
    drop = {"NF": 0} if name == "2DOF" else {"AW_BETA": 0.0}
    u, _ = _step_through(_program_core(d / "ev3dev" / "control_loop.py", **drop), vec)
    assert float(np.max(np.abs(u - vec.u_pct))) > 10.0, name


def test_family_export_carries_feedforward_and_anti_windup_in_every_target() -> None:
    spec2 = build_spec(**CASES["2DOF"])
    c2 = spec2.controller
    assert len(c2.ff_num) == 3 and c2.aw_beta == 0.0
    spec_pi = build_spec(**CASES["PI-aw-saturating"])
    assert spec_pi.controller.aw_beta == 1.0 and spec_pi.controller.ff_num == ()
    for target in ("pybricks", "ev3dev", "c"):
        files = programs(spec2, target)
        core = files["controller.c"] if target == "c" else files["control_loop.py"]
        for v in c2.ff_num:
            assert (c_float(v) if target == "c" else py_float(v)) in core, (target, v)
        assert "acc += ff[i] * rin[i]" in core
        manifest = json.loads(files["export.json"])
        assert manifest["controller"]["ff_num"] == list(c2.ff_num)
        assert manifest["design"]["family"] == "2dof"
        assert manifest["design"]["name"].startswith("two degrees of freedom")
        pi_core = programs(spec_pi, target)["controller.c" if target == "c"
                                             else "control_loop.py"]
        assert ("EV3_AW_BETA = 0x1.0000000000000p+0;" if target == "c"
                else "AW_BETA = 1.0  # 1.0") in pi_core, target


@pytest.mark.parametrize("target", ["pybricks", "ev3dev"])
def test_python_control_loop_equals_simulator_bit_for_bit(case, target: str) -> None:
    name, spec, res, tmp = case
    prog = tmp / target
    write_programs(spec, target, prog)
    run = run_python_program(prog / "control_loop.py", res.angle_deg, tmp / f"run-{target}")
    k = res.time_s.size
    assert run.reads == (k, k)
    # every sample's command equals the simulated run's, exactly
    mismatch = np.flatnonzero((run.commands != res.command_pct).any(axis=1))
    assert mismatch.size == 0, f"{name}/{target}: first mismatch at sample {mismatch[:1]}"
    log = _read_csv(run.workdir / "control.csv")
    for w, side in enumerate(("left", "right")):
        assert np.array_equal(log[f"controller_{side}_pct"], res.controller_pct[:, w])
        assert np.array_equal(log[f"ref_{side}_deg"], res.ref_deg[:, w])
        assert np.array_equal(log[f"command_{side}_pct"], res.command_pct[:, w])
        assert np.array_equal(log[f"angle_{side}_deg"], res.angle_deg[:, w])
    assert not log["overrun"].any() and "0 skipped after overruns" in run.stdout
    assert np.array_equal(log["sample"], np.arange(k))


@needs_cc
def test_c_core_equals_simulator_bit_for_bit(case) -> None:
    name, spec, res, tmp = case
    d = tmp / "c"
    write_programs(spec, "c", d)
    out = run_c_core(d, res.angle_deg, cc=CC)
    mismatch = np.flatnonzero((out["command"] != res.command_pct).any(axis=1))
    assert mismatch.size == 0, f"{name}/c: first mismatch at sample {mismatch[:1]}"
    assert np.array_equal(out["u"], res.controller_pct)
    assert np.array_equal(out["ref"], res.ref_deg[:, 0])


@needs_cc
@pytest.mark.parametrize("controller", ["closed-loop", "open-loop"])
def test_c_programs_compile_with_werror(tmp_path: Path, controller: str) -> None:
    d = tmp_path / "c"
    write_programs(build_spec(controller=controller), "c", d)
    for prog in ("control_loop", "ident_test", "loop_probe"):
        r = subprocess.run([CC, *CFLAGS, "-o", str(d / prog), str(d / f"{prog}.c"),
                            str(d / "controller.c"), "-lm"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    assert "-Werror" in (d / "Makefile").read_text()


@pytest.fixture(scope="module")
def ident_run():
    spec = build_spec()
    res = simulate(SimConfig(mode="identify", lab=spec.lab))
    return spec, res


@pytest.mark.parametrize("target", ["pybricks", "ev3dev"])
def test_ident_program_log_reads_back(ident_run, tmp_path: Path, target: str) -> None:
    spec, res = ident_run
    write_programs(spec, target, tmp_path / "p")
    run = run_python_program(tmp_path / "p" / "ident_test.py", res.angle_deg, tmp_path / "run")
    assert np.array_equal(run.commands, res.command_pct)
    data = read_log(run.workdir / "ident.csv")
    assert data.wheels == ("left", "right")
    assert data.uniform and data.ts_s == pytest.approx(spec.lab.ts_s, rel=1e-9)
    assert np.array_equal(data.angle_deg, res.angle_deg)
    assert np.array_equal(data.command_pct, res.command_pct)


@needs_cc
def test_the_c_ident_test_logs_the_python_tests_rows(ident_run, tmp_path: Path) -> None:
    """The C identification test on the same replayed angles: the ev3dev2 test's log, row for
    row and with its end line, written as it runs; identify reads it."""
    spec, res = ident_run
    write_programs(spec, "c", tmp_path / "c")
    write_programs(spec, "ev3dev", tmp_path / "py")
    run, rc = run_c_program(tmp_path / "c", res.angle_deg, tmp_path / "rc",
                            program="ident_test", cc=CC)
    assert rc == 0 and np.array_equal(run.commands, res.command_pct), run.stdout
    run_python_program(tmp_path / "py" / "ident_test.py", res.angle_deg, tmp_path / "rp")
    assert_same_log(tmp_path / "rc" / "ident.csv", tmp_path / "rp" / "ident.csv")
    data = read_log(tmp_path / "rc" / "ident.csv")
    assert np.array_equal(data.angle_deg, res.angle_deg)


def test_ident_program_log_is_identified_by_the_cli(ident_run, tmp_path: Path) -> None:
    spec, res = ident_run
    write_programs(spec, "pybricks", tmp_path / "p")
    run = run_python_program(tmp_path / "p" / "ident_test.py", res.angle_deg, tmp_path / "run")
    r = runner.invoke(app, ["identify", "--log", str(run.workdir / "ident.csv"), "--out",
                            str(tmp_path / "id"), "--json", "--no-figures"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["data"]["n_samples"] == res.time_s.size


def test_overruns_skip_to_the_next_grid_sample_and_are_logged(tmp_path: Path) -> None:
    # the replayed angles lag a reference that now runs twice as fast: no abort here
    spec = build_spec(duration_s=1.0, ident_duration_s=1.0, abort_error_deg=0.0,
                      abort_command_pct=0.0)
    res = _sim(spec)
    write_programs(spec, "ev3dev", tmp_path / "p")
    # each angle read costs 3 ms of virtual time: 6 ms of work per 5 ms period, so every
    # sample ends after the next one's instant and the program goes on with the one after
    run = run_python_program(tmp_path / "p" / "control_loop.py", res.angle_deg, tmp_path / "r",
                             read_cost_s=0.003)
    log = _read_csv(run.workdir / "control.csv")
    assert np.array_equal(log["sample"], np.arange(0, 201, 2))
    assert (log["overrun"] == 1).all() and "101 samples, 101 skipped" in run.stdout
    assert log["period_s"][1:] == pytest.approx(0.010)
    assert np.array_equal(log["ref_left_deg"], spec.reference(log["sample"] * spec.lab.ts_s))
    on_time = run_python_program(tmp_path / "p" / "control_loop.py", res.angle_deg,
                                 tmp_path / "r0")
    log0 = _read_csv(on_time.workdir / "control.csv")
    assert log0["period_s"][1:] == pytest.approx(spec.lab.ts_s)
    assert log0["overrun"].sum() == 0


def test_exact_literals_and_signal_constants() -> None:
    rng = np.random.default_rng(0)
    for x in [*rng.normal(0, 50, 200), 1 / 6, 0.005, -1e-300, 1e300, 1.0, 100.0, 1e-9]:
        x = float(x)
        assert eval(py_float(x), {"_f": math.ldexp}) == x  # noqa: S307
        assert float.fromhex(c_float(x)) == x
    assert PHASE_EPS == signals._PHASE_EPS


def test_headers_name_the_provenance() -> None:
    spec = build_spec(controller="open-loop", lab=LabParams(km0=7.1, tm0_s=0.09, to_s=0.02))
    for target in ("pybricks", "ev3dev", "c"):
        files = programs(spec, target)
        main = files["control_loop.c" if target == "c" else "control_loop.py"]
        core = files["controller.c"] if target == "c" else main
        for text in ("Tustin", "Km0=7.1", "Tm0=0.09", "To=0.02", "Ts=0.005", "ev3drive 0.1.0",
                     "acc -= den[i] * out[i]", "round half away from zero"):
            assert text in core, (target, text)
        manifest = json.loads(files["export.json"])
        assert manifest["controller"]["num"] == list(spec.controller.num)


# --- CLI ---------------------------------------------------------------------------------

@pytest.mark.parametrize("target,files", [
    ("pybricks", {"ident_test.py", "control_loop.py", "loop_probe.py", "export.json"}),
    ("ev3dev", {"ident_test.py", "control_loop.py", "loop_probe.py", "export.json"}),
    ("c", {"controller.h", "controller.c", "ev3_sysfs.h", "control_loop.c", "ident_test.c",
           "loop_probe.c", "Makefile", "export.json"}),
])
def test_cli_writes_the_programs(tmp_path: Path, target: str, files: set[str]) -> None:
    out = tmp_path / "o"
    r = runner.invoke(app, ["export", "--target", target, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert {p.name for p in out.iterdir() if p.name != ".ev3drive"} == files
    # the resolved model, controller and conditions come first, then the summary and the paths
    sources = ("robot:", "model:", "controller:", "conditions:")
    summary, *paths = [ln for ln in r.stdout.splitlines() if not ln.startswith(sources)]
    assert summary == (f"{target}: proportional feedback P = Kc on the angle error; "
                       f"{len(files)} files in {out}")
    assert paths == [str(out / f) for f in sorted(files)]


def test_cli_json_and_options(tmp_path: Path) -> None:
    out = tmp_path / "o"
    r = runner.invoke(app, ["export", "--target", "ev3dev", "--controller", "open-loop",
                            "--Km0", "7", "--Tm0", "0.1", "--To", "0.02", "--Ts", "0.01",
                            "--left-port", "a", "--right-port", "D", "--out", str(out),
                            "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["design"]["Km0"] == 7.0 and doc["ts_s"] == 0.01
    assert doc["ports"] == {"left": "A", "right": "D"}
    assert "OUTPUT_A, OUTPUT_D" in (out / "control_loop.py").read_text()
    r = runner.invoke(app, ["export", "--target", "c", "--num", "10 -14 4.8", "--den",
                            "2 -1.8 0.4", "--out", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    assert "0x1.4000000000000p+3" in (tmp_path / "c" / "controller.c").read_text()


@pytest.mark.parametrize("args,option,value", [
    (["--target", "arduino"], "--target", "arduino"),
    (["--target", "c", "--Ts", "0"], "--Ts", "0"),
    (["--target", "c", "--Ts", "-0.005"], "--Ts", "-0.005"),
    (["--target", "pybricks", "--num", "1 2"], "--num", "1 2"),
    (["--target", "ev3dev", "--den", "1 -0.5"], "--den", "1 -0.5"),
    (["--target", "c", "--left-port", "C"], "--right-port", "C"),
    (["--target", "pybricks", "--Ts", "0.0025"], "--Ts", "0.0025"),
    (["--target", "c", "--controller", "open-loop", "--Ts", "0.025"], "--Ts", "0.025"),
    (["--target", "c", "--num", "1", "--den", "1 -2"], "den", "-2"),
])
def test_cli_bad_input_exit_2_nothing_written(tmp_path: Path, args: list[str], option: str,
                                              value: str) -> None:
    out = tmp_path / "o"
    r = runner.invoke(app, ["export", *args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    msg = " ".join(r.output.split())
    assert option in msg and value in msg, msg
    assert not out.exists()
    assert not list(tmp_path.iterdir())  # no staging folder left either


@pytest.fixture(scope="module")
def pi_design_json(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("design") / "pi"
    r = runner.invoke(app, ["design", "--controller", "pi", "--out", str(d)])
    assert r.exit_code == 0, r.output
    return d / "design.json"


@pytest.mark.parametrize("target", ["pybricks", "ev3dev", "c"])
def test_cli_exports_a_family_design_json_exactly(pi_design_json: Path, tmp_path: Path,
                                                  target: str) -> None:
    doc = json.loads(pi_design_json.read_text())["design"]
    out = tmp_path / "o"
    r = runner.invoke(app, ["export", "--target", target, "--design", str(pi_design_json),
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.stdout)
    # the coefficients the design certified, bit for bit, and the design's Ts
    assert m["controller"]["num"] == doc["num_z"] and m["controller"]["den"] == doc["den_z"]
    assert m["controller"]["aw_beta"] == doc["aw_beta"] == 1.0
    assert m["ts_s"] == doc["ts_s"] == 0.005
    assert m["design"]["name"] == ("PI on the angle error, back-calculation anti-windup "
                                   "(aw_beta = 1)")


@pytest.mark.parametrize("extra,option,value", [
    (["--kc", "3"], "--kc", "3"),
    (["--Ts", "0.01"], "--Ts", "0.01"),
    (["--controller", "open-loop"], "--controller", "open-loop"),
])
def test_cli_design_conflicts_exit_2_nothing_written(pi_design_json: Path, tmp_path: Path,
                                                     extra: list[str], option: str,
                                                     value: str) -> None:
    out = tmp_path / "o"
    r = runner.invoke(app, ["export", "--target", "c", "--design", str(pi_design_json),
                            *extra, "--out", str(out)])
    assert r.exit_code == 2, r.output
    msg = " ".join(r.output.split())
    assert option in msg and value in msg, msg
    assert not out.exists() and not list(tmp_path.iterdir())


def test_cli_design_that_is_not_a_family_design_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "p.json"
    bad.write_text(json.dumps({"command": "design", "interval": {}}))
    nojson = tmp_path / "x.json"
    nojson.write_text("{not json")
    for path, why in ((bad, "is not a family design"), (nojson, "is not JSON"),
                      (tmp_path / "missing.json", "no such file")):
        out = tmp_path / "o"
        r = runner.invoke(app, ["export", "--target", "ev3dev", "--design", str(path),
                                "--out", str(out)])
        assert r.exit_code == 2, r.output
        msg = " ".join(r.output.split())
        assert "--design" in msg and path.name in msg and why in msg, msg
        assert not out.exists()


# --- identify --log on ev3drive's own CSVs ------------------------------------------------

def test_simulate_csv_is_read_back_and_identified(tmp_path: Path) -> None:
    # no figures: they are drawn from the run and change nothing in its CSV
    r = runner.invoke(app, ["simulate", "--mode", "identify", "--no-figures", "--out",
                            str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    csv = tmp_path / "s" / "identify.csv"
    header = csv.read_text().splitlines()[0]
    assert "model_angle_left_deg" in header and "ref_left_deg" in header
    data = read_log(csv)
    res = simulate(SimConfig(mode="identify"))
    assert data.wheels == ("left", "right")
    assert np.array_equal(data.angle_deg, res.angle_deg)
    assert np.array_equal(data.command_pct, res.command_pct)
    r = runner.invoke(app, ["identify", "--log", str(csv), "--out", str(tmp_path / "i"),
                            "--json", "--no-figures"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["data"]["n_samples"] == res.time_s.size


@pytest.mark.parametrize("target", ["pybricks", "ev3dev"])
def test_python_programs_avoid_syntax_the_brick_lacks(target: str) -> None:
    """Pybricks 2.x is MicroPython 1.11-era and ev3dev-stretch ships Python 3.5: no f-strings,
    annotations or assignment expressions."""
    import ast

    for name, text in programs(build_spec(), target).items():
        if not name.endswith(".py"):
            continue
        for node in ast.walk(ast.parse(text)):
            assert not isinstance(node, ast.JoinedStr | ast.AnnAssign | ast.NamedExpr), (
                name, ast.dump(node)[:80])
            if isinstance(node, ast.FunctionDef):
                assert node.returns is None and all(a.annotation is None
                                                    for a in node.args.args), name


def assert_same_log(c_log: Path, py_log: Path) -> None:
    """The two logs have the same header, the same rows (every cell equal as a double: C
    prints ``8``, Python ``8.0``) and the same end line."""
    def parts(path: Path) -> tuple[str, np.ndarray, list[str]]:
        lines = path.read_text().splitlines()
        rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]
                         if not ln.startswith("#")])
        return lines[0], rows, [ln for ln in lines if ln.startswith("#")]

    (ch, cr, ce), (ph, pr, pe) = parts(c_log), parts(py_log)
    assert ch == ph and ce == pe
    assert cr.shape == pr.shape, (cr.shape, pr.shape)
    bad = np.argwhere(cr != pr)
    assert bad.size == 0, f"first difference at row {bad[0, 0]}: {cr[bad[0, 0]]} vs {pr[bad[0, 0]]}"


def _fake_sysfs(sys_root: Path, battery_v: float = 8.0) -> tuple[Path, list[str]]:
    """The fake tree's tacho-motor folder, and the -D options that point a C program at it."""
    fake_sysfs(sys_root, {"B": "lego-ev3-l-motor", "C": "lego-ev3-l-motor"},
               battery_v=battery_v)
    root = sys_root / "tacho-motor"
    battery = sys_root / "power_supply" / "lego-ev3-battery" / "voltage_now"
    return root, [f'-DEV3_SYSFS_ROOT="{root}"', f'-DEV3_BATTERY_FILE="{battery}"']


@needs_cc
def test_c_programs_run_against_a_fake_sysfs(tmp_path: Path) -> None:
    """The whole C programs (sysfs lookup by address, run-direct, duty, position, timing, CSV)
    run for 20 samples on a directory laid out like /sys/class/tacho-motor."""
    d = tmp_path / "c"
    write_programs(build_spec(), "c", d)
    root, where = _fake_sysfs(tmp_path / "sys")
    flags = [*CFLAGS, *where, "-DEV3_N_STEPS=20", "-DEV3_IDENT_N_STEPS=20",
             "-DEV3_START_DELAY_S=0.0"]
    for prog in ("control_loop", "ident_test"):
        r = subprocess.run([CC, *flags, "-o", str(d / prog), str(d / f"{prog}.c"),
                            str(d / "controller.c"), "-lm"], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        run = subprocess.run([str(d / prog), str(tmp_path / f"{prog}.csv")], capture_output=True,
                             text=True, timeout=30)
        assert run.returncode == 0, run.stderr
        assert (root / "motor0" / "command").read_text() == "stop"
        assert (root / "motor1" / "duty_cycle_sp").read_text().startswith("0")
    # the log every control loop writes, read by the one reader; on a busy machine a late
    # sample is skipped, so the rows and the skipped samples together count the grid
    log = read_control_log(tmp_path / "control_loop.csv")
    assert log.outcome == "completed" and log.sample[-1] == 20
    assert log.n_rows + log.overrun[:-1].sum() == 21
    assert np.array_equal(log.ref_deg[:, 0], build_spec().reference(log.sample * 0.005))
    assert (log.battery_v == 8.0).all()
    # the identification log's columns are recognised; 0.1 s of a 1/6 Hz square wave on a motor
    # that never moves is refused by the data checks, not by the column detection
    with pytest.raises(Exception, match="command is constant"):
        read_log(tmp_path / "ident_test.csv")
    head = (tmp_path / "ident_test.csv").read_text().splitlines()[0]
    assert head == "time_s,command_left_pct,command_right_pct,angle_left_deg,angle_right_deg"


def _compile_c(tmp_path: Path, spec, n_steps: int, *extra: str,
               battery_v: float = 8.0) -> tuple[Path, Path]:
    d = tmp_path / "c"
    write_programs(spec, "c", d)
    root, where = _fake_sysfs(tmp_path / "sys", battery_v)
    flags = [*CFLAGS, *where, f"-DEV3_N_STEPS={n_steps}", "-DEV3_START_DELAY_S=0.0", *extra]
    r = subprocess.run([CC, *flags, "-o", str(d / "control_loop"), str(d / "control_loop.c"),
                        str(d / "controller.c"), "-lm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return d / "control_loop", root


@needs_cc
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_the_c_loop_stops_its_motors_on_a_signal_and_keeps_its_log(tmp_path: Path,
                                                                   sig: int) -> None:
    """Rows are written as they come, so the log of an interrupted run holds every sample run;
    the signal ends the loop at the next sample, the motors stop, the exit is 128 + signal."""
    prog, root = _compile_c(tmp_path, build_spec(abort_error_deg=0, abort_command_pct=0),
                            n_steps=200_000)  # 1000 s: only the signal ends it
    log = tmp_path / "control.csv"
    proc = subprocess.Popen([str(prog), str(log)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for _ in range(30_000):  # until a few samples are logged (a bound, not a timing)
        if log.exists() and log.read_text().count("\n") >= 4:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert (root / "motor0" / "command").read_text() == "stop"
    assert (root / "motor1" / "duty_cycle_sp").read_text().startswith("0")
    lines = log.read_text().splitlines()
    rows = [ln for ln in lines[1:] if not ln.startswith("#")]
    assert lines[-1] == f"# end: interrupted (signal {int(sig)}) after {len(rows)} samples"
    got = read_control_log(log)
    assert got.n_rows == len(rows) >= 3 and got.outcome == "interrupted"


@needs_cc
def test_the_c_loop_aborts_a_stalled_motor_as_the_python_loop_does(tmp_path: Path) -> None:
    """The motors never turn (every angle read is 0): the error grows with the reference (210
    deg/s), Kc = 4 drives the command to its 100 % limit once the error passes 25 deg, and
    0.5 s of the grid later the loop aborts and stops the motors, saying why, at the sample
    and with the end line of the ev3dev2 program on the same (virtual) run."""
    spec = build_spec(duration_s=2.0)
    write_programs(spec, "c", tmp_path / "c")
    stalled = np.zeros((401, 2))
    run, rc = run_c_program(tmp_path / "c", stalled, tmp_path / "rc", cc=CC)
    assert rc == 1
    ref = spec.reference(np.arange(401) * 0.005)
    first = int(np.argmax(np.minimum(np.floor(4.0 * np.abs(ref) + 0.5), 100.0) >= 100.0))
    log = read_control_log(tmp_path / "rc" / "control.csv")
    k = log.sample[-1]
    assert k * 0.005 - first * 0.005 >= 0.5 > (k - 1) * 0.005 - first * 0.005
    assert log.end == (f"aborted: at sample {k} (t = {k * 0.005:.3f} s): |command| of the left "
                       "wheel at or above 100 % for 0.5 s (a stall or a runaway)")
    assert run.stdout == log.end + "\n"
    rec = json.loads((tmp_path / "rc" / "_record.json").read_text())
    assert rec["writes"]["B"][-2:] == [[k + 1, "stop"], [k + 1, 0]]  # stopped, then 0 %
    # the ev3dev2 program on the same run (the stand-ins of python-ev3dev2)
    write_programs(spec, "ev3dev", tmp_path / "py")
    with pytest.raises(Exception, match="failed in the loop"):
        run_python_program(tmp_path / "py" / "control_loop.py", stalled, tmp_path / "rp")
    assert_same_log(tmp_path / "rc" / "control.csv", tmp_path / "rp" / "control.csv")


@needs_cc
def test_the_c_loop_sets_each_motors_polarity(tmp_path: Path) -> None:
    prog, root = _compile_c(tmp_path, build_spec(left_polarity="inversed"), n_steps=5)
    run = subprocess.run([str(prog), str(tmp_path / "c.csv")], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    assert (root / "motor0" / "polarity").read_text() == "inversed"
    assert (root / "motor1" / "polarity").read_text() == "normal"


@needs_cc
def test_the_c_loop_refuses_a_low_battery_before_anything_moves(tmp_path: Path) -> None:
    # 6.0 V, below the 6.5 V default
    prog, root = _compile_c(tmp_path, build_spec(), 5, battery_v=6.0)
    log = tmp_path / "c.csv"
    run = subprocess.run([str(prog), str(log)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 1
    assert run.stderr == ("control: the battery reads 6.00 V, below 6.50 V: charge it (not "
                          "starting)\n")
    assert (root / "motor0" / "command").read_text() == ""  # never opened: never moved
    assert log.read_text().splitlines()[-1] == "# end: refused before the start"


@needs_cc
def test_the_c_loop_equals_the_simulator_bit_for_bit(case) -> None:
    """The whole C control loop (not only its core), on the simulated run's encoder angles:
    every command written to the motors and every logged controller output, reference and
    angle equal the simulation's, and the log reads back as a program log."""
    name, spec, res, tmp = case
    write_programs(spec, "c", tmp / "c-loop")
    run, rc = run_c_program(tmp / "c-loop", res.angle_deg, tmp / "run-c", cc=CC)
    k = res.time_s.size
    assert rc == 0 and run.reads == (k, k), run.stdout
    mismatch = np.flatnonzero((run.commands != res.command_pct).any(axis=1))
    assert mismatch.size == 0, f"{name}/c: first mismatch at sample {mismatch[:1]}"
    log = read_control_log(run.workdir / "control.csv")
    assert np.array_equal(log.sample, np.arange(k)) and not log.overrun.any()
    assert np.array_equal(log.controller_pct, res.controller_pct)
    assert np.array_equal(log.ref_deg, res.ref_deg)
    assert np.array_equal(log.command_pct, res.command_pct)
    assert np.array_equal(log.angle_deg, res.angle_deg)
    assert log.end == f"completed: {k} samples, 0 skipped after overruns, written to control.csv"


@needs_cc
@pytest.mark.parametrize("costs", [(0.003,), (0.0004, 0.0003, 0.004, 0.0011, 0.0001, 0.0072)],
                         ids=["every-pass-late", "jitter"])
def test_the_c_loop_skips_after_an_overrun_and_logs_the_python_loops_rows(
        tmp_path: Path, costs: tuple[float, ...]) -> None:
    """Late passes (angle reads that cost virtual time): the C loop goes on with the first grid
    sample not yet begun, as the ev3dev2 program does, and the two write the same rows, cell
    for cell (sample, time, period, u, command, overrun, battery) and the same end line, with
    the synchronisation layer and one sample of delay on wheels that drift apart."""
    spec = build_spec(duration_s=2.0, abort_error_deg=0.0, abort_command_pct=0.0,
                      sync_kp=0.5, sync_ki=2.0, delay_samples=1)
    res = _sim(spec)
    # the right wheel lags: the layer acts (e_left - e_right is not 0)
    angles = np.column_stack([res.angle_deg[:, 0], np.floor(0.9 * res.angle_deg[:, 1])])
    write_programs(spec, "c", tmp_path / "c")
    write_programs(spec, "ev3dev", tmp_path / "py")
    run, rc = run_c_program(tmp_path / "c", angles, tmp_path / "rc", read_costs_s=costs, cc=CC)
    assert rc == 0, run.stdout
    py = run_python_program(tmp_path / "py" / "control_loop.py", angles, tmp_path / "rp",
                            read_costs_s=costs)
    assert_same_log(tmp_path / "rc" / "control.csv", tmp_path / "rp" / "control.csv")
    assert np.array_equal(run.commands, py.commands, equal_nan=True)
    log = read_control_log(tmp_path / "rc" / "control.csv")
    # (the last row's overrun counts grid samples past the end too)
    assert log.overrun.sum() > 0 and log.n_rows + log.overrun[:-1].sum() == 401
    assert log.controller_pct[:, 0].tolist() != log.controller_pct[:, 1].tolist()  # the layer
    if costs == (0.003,):  # 6 ms of work a 5 ms period: every other grid sample runs
        assert np.array_equal(log.sample, np.arange(0, 401, 2)) and (log.overrun == 1).all()
        assert log.end == "completed: 201 samples, 201 skipped after overruns, written to " \
                          "control.csv"


def _events(*keys: tuple[int, int, int]) -> bytes:
    """Linux input events (struct input_event on this machine: timeval, type, code, value)."""
    import struct

    return b"".join(struct.pack("llHHi", 0, 0, t, c, v) for t, c, v in keys)


EV_SYN, EV_KEY, KEY_ENTER, KEY_BACKSPACE = 0, 1, 28, 14


@needs_cc
@pytest.mark.parametrize("events,starts", [
    # backspace is not a start key (python-ev3dev2's wait_for_bump takes the other five)
    ([(EV_KEY, KEY_BACKSPACE, 1), (EV_KEY, KEY_BACKSPACE, 0), (EV_KEY, KEY_ENTER, 1),
      (EV_SYN, 0, 0), (EV_KEY, KEY_ENTER, 0)], True),
    ([(EV_KEY, KEY_ENTER, 1)], False),  # pressed, never released: the device ends
    (None, False),  # no button device
], ids=["press-release", "press-only", "no-device"])
def test_the_c_loop_waits_for_a_brick_button(tmp_path: Path, events, starts: bool) -> None:
    device = tmp_path / "gpio_keys-event"
    if events is not None:
        device.write_bytes(_events(*events))
    prog, root = _compile_c(tmp_path, build_spec(start_button=True), 5,
                            f'-DEV3_BUTTON_DEVICE="{device}"')
    log = tmp_path / "c.csv"
    run = subprocess.run([str(prog), str(log)], capture_output=True, text=True, timeout=60)
    if starts:
        assert run.returncode == 0, run.stderr
        assert "control: press a brick button to start\n" in run.stderr
        assert read_control_log(log).outcome == "completed"
        return
    assert run.returncode == 1
    assert run.stderr.splitlines()[-1] == (
        f"control: the brick buttons cannot be read ({device}): export with --start-delay "
        "instead of --start-button (not starting)" if events is None else
        f"control: the brick buttons ({device}) ended before a press and release (not "
        "starting)")
    assert (root / "motor0" / "command").read_text() == ""  # never opened: never moved
    assert log.read_text().splitlines()[-1] == "# end: refused before the start"


@needs_cc
@pytest.mark.parametrize("motor,runs", [("medium", False), ("auto", True), ("large", True)])
def test_the_c_loop_opens_the_motor_type_it_was_exported_for(tmp_path: Path, motor: str,
                                                             runs: bool) -> None:
    """Large motors on B and C (their driver_name): a program exported for medium motors
    refuses them by name before anything moves; auto takes any tacho motor."""
    prog, root = _compile_c(tmp_path, build_spec(motor=motor), 5)
    log = tmp_path / "c.csv"
    run = subprocess.run([str(prog), str(log)], capture_output=True, text=True, timeout=60)
    if runs:
        assert run.returncode == 0, run.stderr
        return
    assert run.returncode == 1
    assert run.stderr.splitlines()[-1] == ("the motor on port B is lego-ev3-l-motor, not "
                                           "lego-ev3-m-motor: export with --motor auto or the "
                                           "motor's type")
    assert (root / "motor0" / "command").read_text() == ""
    assert log.read_text().splitlines()[-1] == ("# end: error: the motors are missing or of "
                                                "another type")
