"""The lab: one lab.toml, one resolution of "which model, which controller, which conditions",
and the user's choice wins (option > file given on the command line > lab > built-in default).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli import app
from ev3drive.lab import (
    LAB_FILE,
    init_lab,
    load_lab,
    model_digest,
    record_choice,
    resolve,
    update_lab,
)
from ev3drive.model.params import LAB_MODEL_BOX, ModelRanges

runner = CliRunner()
SWEEP = ["identify", "--sweep", "--sweep-vm", "30,50", "--sweep-freq", "1/6", "--no-figures"]


def _run(args: list[str], code: int = 0):
    r = runner.invoke(app, [str(a) for a in args], catch_exceptions=False)
    assert r.exit_code == code, r.output
    return r


def _json(args: list[str], code: int = 0) -> dict:
    return json.loads(_run([*args, "--json"], code).stdout)


@pytest.fixture(scope="module")
def student_lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A lab driven from an empty folder as a student would: their robot's parameter file,
    identification, then `design --save` of a Kc that is not the recommended one."""
    root = tmp_path_factory.mktemp("student")
    robot = root / "robot.toml"
    robot.write_text("[robot.battery]\nopen_circuit_v = 7.6\n")
    lab = root / "mylab"
    _run(["lab", "init", lab, "--params", robot, "--author", "A. Student"])
    _run([*SWEEP, "--lab", lab])
    return lab


def test_the_students_lab_from_an_empty_folder(student_lab: Path, tmp_path: Path) -> None:
    lab = student_lab
    state = load_lab(lab)
    box = state.model
    assert state.table("model")["method"] == "identify --sweep"
    assert state.table("robot") == {"source": "file", "params": "robot.toml",
                                    "date": state.table("robot")["date"]}
    assert box != LAB_MODEL_BOX and box.km0 > LAB_MODEL_BOX.km0  # 7.6 V: a faster motor
    # design on the identified box; exploring writes nothing into lab.toml
    before = (lab / LAB_FILE).read_text()
    d = _json(["design", "--lab", lab, "--no-figures"])
    assert (lab / LAB_FILE).read_text() == before
    assert d["interval"]["ranges"] == pytest.approx(
        {k: getattr(box, k) for k in d["interval"]["ranges"]}, rel=1e-12)
    rec = d["interval"]["recommended_kc"]
    kc = round(rec + 0.15, 2)  # the student's choice, not the recommended one
    assert d["interval"]["kc_min"] < kc < d["interval"]["kc_max"]
    _run(["design", "--lab", lab, "--no-figures", "--kc", kc, "--save"])
    assert load_lab(lab).table("controller")["kc"] == kc
    # every command prints the same model, box and controller with their sources
    docs = {
        "analyze": _json(["analyze", "closed-loop", "--lab", lab, "--no-figures"]),
        "verify": _json(["verify", "--lab", lab]),
        "export": _json(["export", "--target", "pybricks", "--lab", lab, "--out",
                         tmp_path / "x"]),
        "simulate": _json(["simulate", "--mode", "closed-loop", "--duration", "1",
                           "--no-figures", "--lab", lab, "--out", tmp_path / "s"]),
    }
    for name, doc in docs.items():
        src = doc["sources"]
        assert src["model"]["digest"] == model_digest(box), name
        assert src["model"]["level"] == "lab"
        assert src["model"]["source"].startswith("mylab/identify/ranges.json"), name
        assert src["controller"]["kc"] == kc and src["controller"]["level"] == "lab", name
        assert "set by design --save" in src["controller"]["source"]
    lines = {n: [ln for ln in d["sources"]["lines"] if ln.startswith(("model:", "controller:"))]
             for n, d in docs.items()}
    assert len({tuple(v) for v in lines.values()}) == 1
    # the same lines head the human output, before the results
    text = _run(["analyze", "closed-loop", "--lab", lab, "--no-figures"]).stdout.splitlines()
    assert text[0] == lines["verify"][0]
    source = docs["verify"]["sources"]["controller"]["source"]
    assert text[1] == f"controller: Kc = {kc:.4g} ({source})"
    # the programs and the runs use that gain
    assert docs["export"]["design"]["Kc"] == kc and docs["export"]["controller"]["num"] == [kc]
    assert docs["simulate"]["config"]["controllers"]["left"]["num"] == [kc]


def test_an_option_beats_the_lab_and_a_file_beats_the_lab(student_lab: Path,
                                                           tmp_path: Path) -> None:
    import shutil

    # a copy with a chosen Kc of its own: no reliance on what another test saved
    lab = shutil.copytree(student_lab, tmp_path / "lab")
    _run(["lab", "set", "kc", "3.7", "--lab", lab])
    assert load_lab(lab).table("controller")["kc"] == 3.7
    assert resolve(lab=lab).feedback.value.kc == 3.7
    r = resolve(kc=3.1, lab=lab)
    assert (r.feedback.value.kc, r.feedback.level, r.feedback.source) == (3.1, "option", "--kc")
    f = tmp_path / "mine.toml"
    f.write_text("[lab]\nKc = 3.3\n")
    r = resolve(params=f, lab=lab)
    assert (r.feedback.value.kc, r.feedback.level) == (3.3, "file")
    assert r.feedback.source == "--params mine.toml:2: lab.Kc"
    assert r.model.level == "lab"  # the file has no model: the lab's stays
    # no lab at all: built-in, and said so
    r = resolve()
    assert r.feedback.value.kc == 4.0 and r.feedback.level == "default"
    assert r.lines()[1] == "controller: Kc = 4 (built-in default: the lab script's Kc)"


def test_workshop_in_the_lab_validates_the_students_kc(tmp_path: Path) -> None:
    from ev3drive.apps.workshop import run_workshop

    chosen = 3.9
    # the report's figures only: the stage figures are not what the gain's path is about
    res = run_workshop(tmp_path / "w", n_robots=0, kc=chosen, kc_source="lab.toml",
                       lab_figures=False).results
    ch = res["design"]["chosen"]
    assert ch["kc"] == chosen and ch["users_choice"]
    assert ch["recommended_kc"] == res["design"]["interval"]["recommended_kc"] != chosen
    cl = res["validation"]["closed-loop"]
    for part in ("nominal", "disturbance"):  # validated as chosen, never replaced
        assert cl[part]["controller_left"]["num"] == [chosen]
    assert res["design"]["kc"] == chosen
    assert res["analysis"]["closed-loop"]["nominal"]["kc"] == chosen


# --- the rules: honoured, or refused naming both ----------------------------------------------

def _ctrl_file(tmp_path: Path, body: str, name: str = "ctrl.toml") -> Path:
    f = tmp_path / name
    f.write_text(body)
    return f


def test_kc_with_a_controllers_section_that_is_not_a_gain_is_refused(tmp_path: Path) -> None:
    f = _ctrl_file(tmp_path, "[controllers.left]\nnum = [27.7, -54.0, 26.3]\nden = [1, -1.9, "
                   "0.9]\ninput = 'error'\n[controllers.right]\nnum = [27.7, -54.0, 26.3]\n"
                   "den = [1, -1.9, 0.9]\ninput = 'error'\n")
    for cmd in (["verify"], ["export", "--target", "c", "--out", tmp_path / "o"]):
        r = _run([*cmd, "--params", f, "--kc", "3"], code=2)
        assert r.stderr.startswith("error: --kc = 3.0: conflicts with --params ctrl.toml:1: "
                                   "controllers.left"), r.stderr
        assert "that controller is not a gain" in r.stderr
    assert not (tmp_path / "o").exists()


def test_lab_kc_and_controllers_of_one_file_that_disagree_are_refused(tmp_path: Path) -> None:
    f = _ctrl_file(tmp_path, "[lab]\nKc = 3.5\n[controllers.left]\nnum = [60]\nden = [1]\n"
                   "input = 'error'\n")
    r = _run(["verify", "--params", f], code=2)
    assert r.stderr == ("error: ctrl.toml:2: lab.Kc = 3.5: conflicts with ctrl.toml:3: "
                        "controllers.left (Kc = 60) in the same file: give one controller\n")


def test_params_and_design_that_both_give_a_controller_are_refused(tmp_path: Path) -> None:
    f = _ctrl_file(tmp_path, "[lab]\nKc = 3.5\n")
    d = tmp_path / "d"
    _run(["design", "--no-figures", "--out", d])
    r = _run(["verify", "--params", f, "--design", d / "design.json"], code=2)
    assert "conflicts with ctrl.toml:2: lab.Kc of --params ctrl.toml: both give the " \
           "controller" in r.stderr


def test_verify_and_export_use_a_controllers_section(tmp_path: Path) -> None:
    gain = _ctrl_file(tmp_path, "[controllers.left]\nnum = [60]\nden = [1]\ninput = 'error'\n"
                      "[controllers.right]\nnum = [60]\nden = [1]\ninput = 'error'\n")
    doc = _json(["verify", "--params", gain], code=1)  # Kc 60 saturates: it fails
    assert doc["sources"]["controller"] == {
        "kind": "closed-loop", "form": "p", "text": "Kc = 60", "kc": 60.0, "level": "file",
        "source": "--params ctrl.toml:1: controllers.left"}
    assert not doc["passed"]
    man = _json(["export", "--target", "pybricks", "--params", gain, "--out", tmp_path / "p"])
    assert man["design"]["Kc"] == 60.0 and man["controller"]["num"] == [60.0]
    # a C_OL section (on the reference): the open-loop controller, the kind it says
    from ev3drive.model.controllers import tustin_open_loop_coeffs

    n, dd = tustin_open_loop_coeffs(7.2, 0.1, 0.03, 0.005)
    col = _ctrl_file(tmp_path, "".join(f"[controllers.{s}]\nnum = {[float(v) for v in n]}\n"
                                       f"den = {[float(v) for v in dd]}\n"
                                       "input = 'reference'\n" for s in ("left", "right")),
                     "col.toml")
    man = _json(["export", "--target", "pybricks", "--params", col, "--out", tmp_path / "q"])
    assert man["sources"]["kind"] == "open-loop"
    assert man["controller"]["num"] == pytest.approx(list(n), rel=1e-12)
    r = _run(["verify", "--params", col, "--controller", "closed-loop"], code=2)
    assert "conflicts with ctrl" not in r.stderr and "open-loop controller" in r.stderr


def test_a_sidecar_runs_its_controller(tmp_path: Path) -> None:
    gain = _ctrl_file(tmp_path, "[sim]\nmode = 'closed-loop'\n[controllers.left]\nnum = [60]\n"
                      "den = [1]\ninput = 'error'\n[controllers.right]\nnum = [60]\nden = [1]\n"
                      "input = 'error'\n")
    _run(["simulate", "--params", gain, "--duration", "0.5", "--no-figures", "--out",
          tmp_path / "s"])
    sidecar = tmp_path / "s" / "closed-loop.params.json"
    doc = _json(["verify", "--params", sidecar], code=1)
    assert doc["sources"]["controller"]["kc"] == 60.0


def test_design_2dof_takes_kc_and_to_and_other_families_refuse_them(tmp_path: Path) -> None:
    d = _json(["design", "--controller", "2dof", "--kc", "1.484", "--to", "0.02765",
               "--no-figures", "--out", tmp_path / "d"])
    assert d["design"]["parameters"]["fb.kc"] == 1.484
    assert d["design"]["parameters"]["to_s"] == 0.02765
    r = _run(["design", "--controller", "lead", "--kc", "1", "--no-figures"], code=2)
    assert r.stderr == ("error: --kc = 1.0: conflicts with --controller lead: the lead "
                        "family's rule sets its own parameters; --kc and --to are taken by p "
                        "and 2dof\n")


def test_the_ts_table_names_the_gain_of_its_rows(tmp_path: Path) -> None:
    r = _run(["design", "--kc", "4", "--no-figures", "--out", tmp_path / "d"])
    d = json.loads((tmp_path / "d" / "design.json").read_text())
    assert f"Sampled-data loop vs Ts (Kc = {d['ts_study_kc']:.4g}, the recommended" in r.stdout
    assert "Kc = 4," not in r.stdout.split("Sampled-data loop vs Ts")[1].splitlines()[0]


def test_identify_with_two_logs_is_refused(tmp_path: Path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for f in (a, b):
        f.write_text("time_ms,command,angle\n0,30,0\n")
    r = _run(["identify", "--log", a, "--log", b], code=2)
    assert r.stderr.startswith(f"error: --log = '{a}, {b}': given 2 times: identify fits one "
                               "log per run")


def test_design_ranges_takes_the_file_identify_wrote(tmp_path: Path) -> None:
    _run(["identify", "--no-figures", "--out", tmp_path / "i", "--duration", "6"])
    d = _json(["design", "--ranges", tmp_path / "i" / "identify.json", "--no-figures",
               "--out", tmp_path / "d"])
    fit = json.loads((tmp_path / "i" / "identify.json").read_text())
    rg = d["interval"]["ranges"]
    assert rg["km0"] == fit["shared"]["km"] and rg["tm0_s"] == fit["shared"]["tm_s"]
    lo = min(v for w in fit["wheels"].values() for v in w["km_ci95"])
    assert rg["km_min"] == lo
    assert d["sources"]["model"]["level"] == "file"


def test_a_p_design_can_be_exported(tmp_path: Path) -> None:
    _run(["design", "--kc", "3.7", "--no-figures", "--out", tmp_path / "d"])
    man = _json(["export", "--target", "pybricks", "--design", tmp_path / "d" / "design.json",
                 "--out", tmp_path / "x"])
    assert man["design"]["Kc"] == 3.7
    assert man["sources"]["controller"]["source"].startswith("--design ")


# --- lab.toml ----------------------------------------------------------------------------------

def test_lab_toml_is_versioned_and_refuses_what_it_cannot_read(tmp_path: Path) -> None:
    init_lab(tmp_path / "l")
    f = tmp_path / "l" / LAB_FILE
    text = f.read_text()
    assert "schema_version = 1" in text
    f.write_text(text.replace("schema_version = 1", "schema_version = 9"))
    r = _run(["lab", "show", "--lab", tmp_path / "l"], code=2)
    assert r.stderr == (f"error: {f}: schema_version 9 is newer than this ev3drive reads (1); "
                        "update ev3drive\n")
    f.write_text(text + "\n[controller]\nkc = -1\n")
    r = _run(["lab", "show", "--lab", tmp_path / "l"], code=2)
    assert r.stderr == f"error: {f}: controller.kc = -1: must be a number > 0\n"


def _bump(root: str, n: int) -> None:
    for _ in range(n):
        update_lab(root, lambda doc: doc.__setitem__("conditions", {
            "vm_pct": (doc.get("conditions") or {}).get("vm_pct", 0) + 1}))


def test_two_processes_changing_the_lab_lose_no_change(tmp_path: Path) -> None:
    init_lab(tmp_path / "l")
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_bump, args=(str(tmp_path / "l"), 25)) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    assert [p.exitcode for p in procs] == [0, 0]
    assert load_lab(tmp_path / "l").table("conditions")["vm_pct"] == 50
    assert not [p for p in (tmp_path / "l").iterdir() if p.suffix == ".tmp"]


def test_lab_set_and_stale_choices(tmp_path: Path) -> None:
    lab = tmp_path / "l"
    _run(["lab", "init", lab])
    _run(["lab", "set", "kc", "3.6", "--lab", lab])
    _run(["lab", "set", "to", "0.03", "--lab", lab])
    r = resolve(lab=lab)
    assert (r.feedback.value.kc, r.open_loop.value.to_s) == (3.6, 0.03)
    assert r.open_loop.source.startswith("Km0 and Tm0 built-in default; To l/lab.toml, set "
                                         "by lab set")
    r = _run(["lab", "set", "kc", "0", "--lab", lab], code=2)
    assert r.stderr == "error: VALUE = '0': kc must be > 0\n"
    # identification after the choice: the choice stays (the user's), marked stale
    _run([*SWEEP, "--lab", lab])
    show = _run(["lab", "show", "--lab", lab]).stdout
    assert "controller: Kc = 3.6 (l/lab.toml, set by lab set" in show
    assert "stale: the model was identified again after this choice" in show
    assert "results: identify/sweep.json" not in show  # no sources: not a stage with inputs


def test_lab_show_prints_the_margin_targets(tmp_path: Path) -> None:
    lab = tmp_path / "l"
    _run(["lab", "init", lab])
    assert "targets:" not in _run(["lab", "show", "--lab", lab]).stdout  # none saved
    record_choice(lab, {"controller": {"kc": 3.8}}, set_by="studio", model=LAB_MODEL_BOX,
                  targets={"gain_margin_db": 6.0, "phase_margin_deg": None})
    line, = (ln for ln in _run(["lab", "show", "--lab", lab]).stdout.splitlines()
             if ln.startswith("targets:"))
    assert line.startswith("targets: gain margin at least 6 dB (set by studio, ")
    record_choice(lab, {}, set_by="studio", model=LAB_MODEL_BOX,
                  targets={"gain_margin_db": 7.5, "phase_margin_deg": 45.0})
    show = _run(["lab", "show", "--lab", lab]).stdout
    assert "targets: gain margin at least 7.5 dB, phase margin at least 45 deg (set by " \
           "studio, " in show
    # the JSON carries the table as lab.toml holds it
    doc = json.loads(_run(["lab", "show", "--lab", lab, "--json"]).stdout)
    assert {k: doc["lab"]["targets"][k] for k in ("gain_margin_db", "phase_margin_deg")} == \
        {"gain_margin_db": 7.5, "phase_margin_deg": 45.0}


def test_bare_lab_prints_the_path(tmp_path: Path) -> None:
    out = _run(["lab"]).stdout
    for step in ("2.2 identification", "3.2 feedback Kc", "design --lab", "ranges.json"):
        assert step in out
    assert max(len(ln) for ln in out.splitlines()) <= 80


# --- calibrate records its robot; the commands in the lab simulate it -------------------------

STEP = Path(__file__).parent / "data" / "real_logs" / "ev3dev_step_m50.txt"
BOX = ModelRanges(7.4, 0.09, 6.1, 7.9, 0.08, 0.10)


def _walk_lab(root: Path) -> Path:
    """A lab with a robot file (7.6 V), an identified model (from a log), a chosen Kc 3.8 and
    C_OL To 0.03 s, and conditions ThDotRef 200 deg/s, SqWaveFreq 0.2 Hz, Vm 40 %: every
    value differs from the built-in one, so each source shows."""
    robot = root / "robot.toml"
    robot.write_text("[robot.battery]\nopen_circuit_v = 7.6\n")
    lab = root / "lab"
    init_lab(lab, robot_params=robot)

    def change(doc: dict) -> None:
        doc["model"] = {**dataclasses.asdict(BOX), "method": "identify --log", "runs": "x.csv",
                        "digest": model_digest(BOX), "file": "identify/identify.json"}
        doc["conditions"] = {"thdot_ref_deg_s": 200.0, "sq_wave_freq_hz": 0.2, "vm_pct": 40.0}

    update_lab(lab, change)
    record_choice(lab, {"controller": {"kc": 3.8},
                        "open_loop": {"km0": 7.4, "tm0_s": 0.09, "to_s": 0.03}},
                  set_by="lab set", model=BOX)
    return lab


@pytest.fixture(scope="module")
def walk_lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _walk_lab(tmp_path_factory.mktemp("walk"))


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The walk lab, then `calibrate --preset bench` in it (one fit for every test here)."""
    lab = _walk_lab(tmp_path_factory.mktemp("cal"))
    doc = _json(["calibrate", "--log", STEP, "--lab", lab, "--preset", "bench"])
    return lab, doc


def test_calibrate_records_its_robot_with_the_logs_digest(calibrated: tuple[Path, dict]
                                                          ) -> None:
    import hashlib

    lab, doc = calibrated
    cal = load_lab(lab).table("calibration")
    assert cal["file"] == "calibrate/calibrated.toml" and cal["preset"] == "bench"
    assert cal["logs"] == [str(STEP.resolve())]
    assert cal["log_digests"] == ["sha256:" + hashlib.sha256(STEP.read_bytes()).hexdigest()[:16]]
    assert cal["fit_pct"] == doc["fit_after_pct"]
    # the fit started from the lab's robot with --preset over it, and said so
    assert doc["sources"]["robot"]["level"] == "option"
    assert doc["sources"]["robot"]["source"] == "--preset; below: lab/robot.toml"
    assert (lab / "calibrate" / "calibrated.toml").is_file()


def test_simulate_verify_and_design_in_the_lab_use_the_calibrated_robot(
        calibrated: tuple[Path, dict], tmp_path: Path) -> None:
    lab, doc = calibrated
    ke = next(p["value"] for p in doc["parameters"] if p["name"] == "ke_v_s_rad")
    sim = _json(["simulate", "--mode", "closed-loop", "--duration", "0.05", "--no-figures",
                 "--lab", lab, "--out", tmp_path / "s"])
    robot = sim["config"]["robot"]
    assert robot["left"]["ke_v_s_rad"] == robot["right"]["ke_v_s_rad"] == ke
    assert robot["battery"]["open_circuit_v"] == 7.6  # the student's robot under it
    src = sim["sources"]["robot"]
    assert src["robot"] == "calibrated on ev3dev_step_m50.txt over robot.toml"
    assert src["level"] == "lab" and src["source"].startswith(
        "lab/calibrate/calibrated.toml; lab/lab.toml, set by calibrate, ")
    ver = _json(["verify", "--lab", lab, "--epsilon", "0.1", "--dry-run"])
    assert ver["sources"]["robot"] == src
    text = _run(["verify", "--lab", lab, "--epsilon", "0.1", "--dry-run"]).stdout
    assert text.splitlines()[0].startswith("robot: calibrated on ev3dev_step_m50.txt over "
                                           "robot.toml (lab/calibrate/calibrated.toml; ")
    # design works on the model: a model identified on the simulator before the calibration
    # is marked stale in every command's model line; one from a log is not
    d = _json(["design", "--no-figures", "--lab", lab, "--out", tmp_path / "d"])
    assert "note" not in d["sources"]["model"]
    update_lab(lab, lambda doc: doc["model"].__setitem__("method", "identify --sweep"))
    try:
        d = _json(["design", "--no-figures", "--lab", lab, "--out", tmp_path / "d"])
        assert d["sources"]["model"]["note"] == ("stale: identified on the robot before "
                                                 "calibrate; identify again")
        # a family design's certificate pushes the lab's robot
        fam = _json(["design", "--controller", "lead", "--no-figures", "--lab", lab, "--out",
                     tmp_path / "f"])
        assert fam["sources"]["lines"][0] == text.splitlines()[0]
        assert fam["sources"]["lines"][2].startswith("controller: lead (")
    finally:
        update_lab(lab, lambda doc: doc["model"].__setitem__("method", "identify --log"))


def test_fidelity_judges_the_labs_robot_and_params_wins(calibrated: tuple[Path, dict],
                                                         tmp_path: Path) -> None:
    lab, _ = calibrated
    f = _json(["fidelity", "--log", STEP, "--lab", lab])
    assert f["robot"] == "robot calibrated on ev3dev_step_m50.txt over robot.toml"
    assert f["angle_fit_pct"] > 99.5  # the calibrated robot reproduces its own log
    other = tmp_path / "other.toml"
    other.write_text("[robot.battery]\nopen_circuit_v = 7.0\n")
    g = _json(["fidelity", "--log", STEP, "--lab", lab, "--params", other, "--preset",
               "bench"])
    assert g["sources"]["robot"] == {"robot": "from other.toml; preset bench",
                                     "level": "option",
                                     "source": "--preset; below: --params other.toml"}
    assert g["angle_fit_pct"] < f["angle_fit_pct"]


def test_a_joint_calibration_records_every_log_and_the_lab_says_so(tmp_path: Path) -> None:
    import hashlib

    sine = STEP.parent / "ev3dev_sine_3pi.txt"
    lab = _walk_lab(tmp_path)
    doc = _json(["calibrate", "--log", STEP, "--log", sine, "--lab", lab, "--preset", "bench",
                 "--no-cross-validate"])
    assert doc["cross_validation"]["note"] == "leave-one-out skipped (--no-cross-validate)"
    cal = load_lab(lab).table("calibration")
    assert cal["logs"] == [str(STEP.resolve()), str(sine.resolve())]
    assert cal["log_digests"] == ["sha256:" + hashlib.sha256(p.read_bytes()).hexdigest()[:16]
                                  for p in (STEP, sine)]
    assert cal["fit_pct"] == doc["fit_after_pct"]
    line = "robot: calibrated on ev3dev_step_m50.txt, ev3dev_sine_3pi.txt over robot.toml ("
    sim = _run(["simulate", "--mode", "closed-loop", "--duration", "0.05", "--no-figures",
                "--lab", lab, "--out", tmp_path / "s"]).stdout
    assert line in sim
    ver = _run(["verify", "--lab", lab, "--epsilon", "0.1", "--dry-run"]).stdout
    assert ver.splitlines()[0].startswith(line)
    des = _json(["design", "--no-figures", "--lab", lab, "--out", tmp_path / "d"])
    assert des["sources"]["robot"]["robot"] == ("calibrated on ev3dev_step_m50.txt, "
                                                "ev3dev_sine_3pi.txt over robot.toml")


def test_simulate_refuses_a_controllers_section_of_the_other_kind(tmp_path: Path) -> None:
    col = _ctrl_file(tmp_path, "[controllers.left]\nnum = [1.0, -0.9]\nden = [1.0, -0.5]\n"
                     "input = 'reference'\n[controllers.right]\nnum = [1.0, -0.9]\n"
                     "den = [1.0, -0.5]\ninput = 'reference'\n", "col.toml")
    gain = _ctrl_file(tmp_path, "[controllers.left]\nnum = [60]\nden = [1]\ninput = 'error'\n"
                      "[controllers.right]\nnum = [60]\nden = [1]\ninput = 'error'\n")
    base = ["simulate", "--duration", "0.05", "--no-figures", "--out", tmp_path / "s"]
    r = _run([*base, "--mode", "closed-loop", "--params", col], code=2)
    assert r.stderr == ("error: --mode = 'closed-loop': conflicts with --params col.toml:1: "
                        "controllers.left, an open-loop controller (on the reference): run "
                        "--mode open-loop, or give a closed-loop controller\n")
    r = _run([*base, "--sw1", "down", "--sw2", "up", "--sw3", "up", "--sw4", "down",
              "--params", gain], code=2)
    assert r.stderr == ("error: --sw1..--sw4 = 'open-loop': conflicts with --params "
                        "ctrl.toml:1: controllers.left, a closed-loop controller (on the "
                        "error): run --mode closed-loop, or give an open-loop controller\n")
    side = _ctrl_file(tmp_path, "[sim]\nmode = 'open-loop'\n[controllers.left]\nnum = [60]\n"
                      "den = [1]\ninput = 'error'\n", "side.toml")
    r = _run([*base, "--params", side], code=2)
    assert r.stderr.startswith("error: side.toml:2: sim.mode = 'open-loop': conflicts with "
                               "--params side.toml:3: controllers.left, a closed-loop")
    assert not (tmp_path / "s").exists()
    # the kind that matches runs the file's controller
    doc = _json([*base, "--mode", "open-loop", "--params", col])
    assert doc["sources"]["controller"]["source"] == "--params col.toml:1: controllers.left"
    assert doc["config"]["controllers"]["left"]["num"] == [1.0, -0.9]


def test_the_studio_in_a_lab_starts_from_it_and_save_records_the_design(
        walk_lab: Path, tmp_path: Path) -> None:
    import shutil
    import urllib.request

    from ev3drive.apps.studio.labstate import studio_lab
    from ev3drive.apps.studio.server import start_background

    lab = tmp_path / "lab"
    shutil.copytree(walk_lab, lab)
    sl = studio_lab(load_lab(lab))
    srv, _ = start_background("127.0.0.1", 0, warm=False, lab=sl)
    base = srv.url.rstrip("/")

    def post(path: str, body: dict) -> dict:
        req = urllib.request.Request(base + path, data=json.dumps(body).encode(), headers={
            "Content-Type": "application/json", "Origin": base})
        with urllib.request.urlopen(req, timeout=60) as resp:
            return json.loads(resp.read())

    try:
        with urllib.request.urlopen(base + "/api/schema", timeout=60) as resp:
            schema = json.loads(resp.read())
        d = schema["defaults"]
        assert (d["km"], d["tm_s"], d["km_min"], d["km_max"], d["tm_min_s"], d["tm_max_s"]) \
            == (BOX.km0, BOX.tm0_s, BOX.km_min, BOX.km_max, BOX.tm_min_s, BOX.tm_max_s)
        assert (d["kc"], d["to_s"], d["thdot_ref_deg_s"], d["battery_v"]) == (3.8, 0.03, 200,
                                                                                7.6)
        lines = schema["lab"]["lines"]
        assert lines[0] == f"lab: {lab}"
        assert lines[2].startswith("model: identified, Km0 = 7.4, Tm0 = 0.09 s, box Km 6.1-7.9")
        assert schema["lab"]["sources"]["model"]["digest"] == model_digest(BOX)
        before = load_lab(lab).table("open_loop")
        saved = post("/api/save", {**d, "kc": 3.6})
        assert saved["lab"] == {"file": str(lab / LAB_FILE), "saved": "Kc = 3.6"}
        assert "[lab]" in saved["toml"]  # the file to download, as without a lab
        state = load_lab(lab)
        assert state.table("controller")["kc"] == 3.6
        assert state.table("controller")["set_by"] == "studio save"
        assert state.table("open_loop") == before  # only the mode's design
        post("/api/save", {**d, "mode": "open-loop", "to_s": 0.04})
        assert load_lab(lab).table("open_loop")["to_s"] == 0.04
        assert resolve(lab=lab).feedback.value.kc == 3.6
    finally:
        srv.shutdown()
        srv.server_close()


def test_the_studio_saves_its_margin_targets_in_the_lab_and_reads_them_back(
        walk_lab: Path, tmp_path: Path) -> None:
    """Save records the page's margin targets in [targets] (none set: the table goes), a lab
    opened in the studio starts from them, and a bad saved target is refused naming the lab."""
    import shutil

    from ev3drive.apps.studio.api import api_save, controls_of, validate_body
    from ev3drive.apps.studio.labstate import lab_save, lab_schema, studio_lab
    from ev3drive.errors import ParameterError

    lab = tmp_path / "lab"
    shutil.copytree(walk_lab, lab)
    save = lab_save(api_save, controls_of, studio_lab(load_lab(lab)))
    body = {"controls": {"kc": 3.6}, "targets": {"gain_margin_db": "6", "phase_margin_deg": "1/2"}}
    said = save(validate_body("/api/save", body))["lab"]["saved"]
    assert said == "Kc = 3.6, gain margin at least 6 dB, phase margin at least 0.5 deg"
    t = load_lab(lab).table("targets")
    assert (t["gain_margin_db"], t["phase_margin_deg"], t["set_by"]) == (6.0, 0.5, "studio save")
    sl = studio_lab(load_lab(lab))
    assert sl.targets == {"gain_margin_db": 6.0, "phase_margin_deg": 0.5}
    assert lab_schema({}, sl)["lab"]["targets"] == sl.targets
    # a save without targets leaves them; one with none set removes them
    save(validate_body("/api/save", {"kc": 3.7}))
    assert load_lab(lab).table("targets")["gain_margin_db"] == 6.0
    save(validate_body("/api/save", {"controls": {"kc": 3.7}, "targets": {"gain_margin_db": None}}))
    assert "targets" not in load_lab(lab).data
    assert studio_lab(load_lab(lab)).targets == {"gain_margin_db": None, "phase_margin_deg": None}
    text = (lab / LAB_FILE).read_text()
    (lab / LAB_FILE).write_text(text + "\n[targets]\nphase_margin_deg = 95\n")
    with pytest.raises(ParameterError) as exc:
        studio_lab(load_lab(lab))
    assert str(exc.value) == (f"{lab / LAB_FILE}: targets.phase_margin_deg = 95: "
                              "must be in [0, 90] deg")
    (lab / LAB_FILE).write_text(text + "\n[targets]\ngain_margin_db = -1\n")
    with pytest.raises(ParameterError, match=r"targets.gain_margin_db = -1: must be a number >= 0"):
        load_lab(lab)


# --- the walk: every option of every command against the resolution rules --------------------

#: The options that give a value the resolution resolves (a model, a controller, a condition,
#: the robot, or a file or lab they come from). Each one a command takes is walked below.
RESOLVED = {"--kc", "--num", "--den", "--km0", "--tm0", "--to", "--ts", "--thdot-ref", "--freq",
            "--vm", "--km", "--tm", "--km-range", "--tm-range", "--ranges", "--params",
            "--design", "--lab", "--controller", "--preset", "--battery-v", "--mass-kg",
            "--mode", "--sw1", "--sw2", "--sw3", "--sw4"}
#: The other options, and why they are not a source of the resolution.
NOT_RESOLVED = {
    **dict.fromkeys(("--out", "--json", "--figures", "--svg", "--store"), "where and how "
                    "results are written"),
    **dict.fromkeys(("--duration", "--substeps", "--delay", "--disturbance", "--sw5", "--sync",
                     "--timing", "--reference", "--left-port", "--right-port", "--target"),
                    "how this run or program runs, not which model or controller"),
    **dict.fromkeys(("--robots", "--seed", "--epsilon", "--delta", "--bound", "--dry-run",
                     "--workers", "--scheduler", "--chunk-size", "--population", "--families",
                     "--metric", "--optimise", "--min-headroom", "--evals", "--region",
                     "--grid", "--min-fit", "--wheel", "--cross-validate", "--window"),
                    "what the command studies or checks"),
    **dict.fromkeys(("--sweep", "--sweep-vm", "--sweep-freq", "--sweep-battery",
                     "--sweep-mass", "--log", "--columns", "--command", "--strict"),
                    "the identification's data"),
    **dict.fromkeys(("--author", "--group", "--date", "--from", "--handout-map", "--compare",
                     "--map", "--reset"), "the report"),
    **dict.fromkeys(("--port", "--host", "--open"), "the studio's server, or the brick's"),
    **dict.fromkeys(("--identity", "--known-hosts", "--accept-host-key", "--password-stdin"),
                    "the SSH link to the brick"),
    "--run": "which kept run of the lab `brick verify` judges",
    **dict.fromkeys(("--left-polarity", "--right-polarity", "--motor", "--wheel-diameter",
                     "--start-delay", "--start-button", "--min-battery", "--abort-error",
                     "--abort-command", "--abort-after", "--timing-check"),
                    "how the program runs on the brick, not which model or controller"),
    "--export": "with --log: the program's own export.json carries its controller "
                "(tests/test_verify_log.py refuses the resolution's options beside it)",
    **dict.fromkeys(("--conditions", "--roster"), "the instructor's grading: every "
                    "submission is resolved under them (tests/test_grade.py)"),
    "--save": "writes the lab (test_the_students_lab_from_an_empty_folder)",
    "--allow-implausible": "widens what is accepted, not where a value comes from",
    "--max-file-mb": "how large a file is read, not what it holds",
    "--max-steps": "how much work one run may take, not which model or controller",
}
#: (command, option) walked by a test of its own, or not this walk's business, and why.
ELSEWHERE = {
    ("calibrate", "--lab"): "test_calibrate_records_its_robot_with_the_logs_digest",
    ("calibrate", "--preset"): "test_calibrate_records_its_robot_with_the_logs_digest",
    **dict.fromkeys((("brick " + c, "--lab") for c in ("identify", "run", "verify")),
                    "every brick run is kept in the lab: tests/test_brick.py"),
    ("calibrate", "--battery-v"): "each log's own battery (a value per --log): "
                                  "tests/test_calibrate_joint.py",
    **dict.fromkeys((("fidelity", o) for o in ("--lab", "--params", "--preset")),
                    "test_fidelity_judges_the_labs_robot_and_params_wins"),
    ("studio", "--lab"): "test_the_studio_in_a_lab_starts_from_it_and_save_records_the_design",
    ("lab set", "--lab"): "test_lab_set_and_stale_choices",
    ("lab init", "--params"): "test_the_students_lab_from_an_empty_folder",
    ("lab init", "--preset"): "test_lab_init_with_a_preset",
    ("workshop", "--kc"): "test_workshop_in_the_lab_validates_the_students_kc",
    ("workshop", "--params"): "the whole lab in one run: tests/test_workshop.py",
    ("workshop", "--preset"): "the whole lab in one run: tests/test_workshop.py",
    ("grade", "--preset"): "the instructor's nominal robot of every submission: "
                           "tests/test_grade.py",
}

SIM = ["simulate", "--duration", "0.05", "--no-figures", "--out", "{out}/s", "--lab", "{lab}"]
VER = ["verify", "--epsilon", "0.1", "--dry-run", "--lab", "{lab}"]
EXP = ["export", "--target", "pybricks", "--out", "{out}/x", "--lab", "{lab}"]
DES = ["design", "--no-figures", "--out", "{out}/d", "--lab", "{lab}"]
ANA = ["analyze", "closed-loop", "--no-figures", "--out", "{out}/a", "--lab", "{lab}"]
CMP = ["compare-designs", "--families", "p", "--robots", "0", "--out", "{out}/c", "--lab",
       "{lab}"]
MAP = ["map", "--robots", "1", "--lab", "{lab}"]
IDF = ["identify", "--km", "7", "--tm", "0.1", "--duration", "1", "--no-figures", "--out",
       "{out}/i", "--lab", "{lab}"]
CL, OL = ["--mode", "closed-loop"], ["--mode", "open-loop"]
C_OL = ["--km0", "7", "--tm0", "0.1", "--to", "0.04"]
CONDS = ["--ts", "0.01", "--thdot-ref", "150", "--freq", "0.25"]
BOXES = ["--km-range", "6", "8", "--tm-range", "0.07", "0.11"]
ROBOT = ["--preset", "bench", "--battery-v", "7", "--mass-kg", "1.1"]


def _lab_values(cmd: str, *, robot: bool = True, model: bool = True) -> dict:
    """What a command in the walk lab reports with no option given."""
    out = {"sources.conditions.thdot_ref_deg_s": 200.0, "sources.conditions.level": "lab"}
    if robot:
        out |= {"sources.robot.level": "lab", "sources.robot.source": "lab/robot.toml"}
    if model:
        out |= {"sources.model.level": "lab", "sources.model.digest": model_digest(BOX)}
    return out


#: (command, the options it walks, arguments, exit code, what must hold): a dict of JSON paths
#: to values for a run, or the text the refusal on stderr holds (naming both sources).
CASES: list[tuple[str, tuple[str, ...], list[str], int, dict | str]] = [
    # simulate: a short run
    ("simulate", ("--lab", "--mode"), [*SIM, *CL], 0, {
        **_lab_values("simulate", model=False), "sources.controller.kc": 3.8,
        "sources.controller.level": "lab", "config.robot.battery.open_circuit_v": 7.6,
        "config.lab.vm_pct": 40.0, "config.controllers.left.num": [3.8]}),
    ("simulate", ("--kc",), [*SIM, *CL, "--kc", "3.1"], 0, {
        "sources.controller.kc": 3.1, "sources.controller.level": "option",
        "config.controllers.left.num": [3.1]}),
    ("simulate", ("--km0", "--tm0", "--to"), [*SIM, *OL, *C_OL], 0, {
        "sources.controller.km0": 7.0, "sources.controller.tm0_s": 0.1,
        "sources.controller.to_s": 0.04, "sources.controller.level": "option",
        "config.lab.km0": 7.0, "config.lab.to_s": 0.04}),
    ("simulate", ("--ts", "--thdot-ref", "--freq"), [*SIM, *CL, *CONDS], 0, {
        "sources.conditions.ts_s": 0.01, "sources.conditions.thdot_ref_deg_s": 150.0,
        "sources.conditions.sq_wave_freq_hz": 0.25, "sources.conditions.level": "option",
        "config.lab.ts_s": 0.01, "config.lab.thdot_ref_deg_s": 150.0}),
    ("simulate", ("--vm",), [*SIM, "--mode", "identify", "--vm", "35"], 0, {
        "sources.conditions.vm_pct": 35.0, "config.lab.vm_pct": 35.0}),
    # a value the resolved scenario does not use is refused (USED_ONLY_BY), never dropped
    ("simulate", ("--vm",), [*SIM, *CL, "--vm", "35"], 2,
     "error: --vm is the identification test's voltage: --mode closed-loop does not use it "
     "(it runs the feedback on the angle error, with no C_OL and no test voltage); leave it "
     "out, or give --mode identify\n"),
    ("simulate", ("--kc",), [*SIM, "--kc", "3"], 2,
     "error: --kc is the feedback gain Kc: the default scenario identify (no --mode given) "
     "does not use it (it runs the test voltage, with no controller and no reference); leave "
     "it out, or give --mode closed-loop\n"),
    ("simulate", ("--thdot-ref",), [*SIM, "--mode", "identify", "--thdot-ref", "150"], 2,
     "error: --thdot-ref is the speed of the triangle reference: --mode identify does not use "
     "it"),
    ("simulate", ("--km0",), [*SIM, "--sw1", "up", "--sw2", "down", "--sw3", "up", "--sw4",
                              "down", "--km0", "7"], 2,
     "error: --km0 is Km0 of the open-loop inverse C_OL: the switches' closed-loop "
     "(--sw1..--sw4) does not use it"),
    ("simulate", ("--to",), [*SIM, *OL, "--params", "{files}/col.toml", "--to", "0.04"], 2,
     "error: --to is To of the open-loop inverse C_OL: the open-loop controller is C(z) num = "
     "[1, -0.9], den = [1, -0.5] on the reference, not the built-in inverse, so it is not "
     "used; leave it out\n"),
    ("simulate", ("--tm0", "--params"), [*SIM, "--params", "{files}/cl.toml", "--tm0", "0.1"], 2,
     "error: --tm0 is Tm0 of the open-loop inverse C_OL: cl.toml:3: sim.mode = closed-loop "
     "does not use it"),
    ("simulate", ("--km", "--tm"), [*SIM, "--km", "7.1", "--tm", "0.11"], 0, {
        "config.lab.km": 7.1, "config.lab.tm_s": 0.11}),
    ("simulate", ("--params",), [*SIM, *CL, "--params", "{files}/k.toml"], 0, {
        "sources.controller.kc": 3.3, "sources.controller.level": "file",
        "config.controllers.left.num": [3.3]}),
    ("simulate", ("--preset", "--battery-v", "--mass-kg"), [*SIM, *ROBOT], 0, {
        "sources.robot.level": "option",
        "sources.robot.robot": "from robot.toml; preset bench, battery 7 V, mass 1.1 kg",
        "config.robot.battery.open_circuit_v": 7.0, "config.robot.body.mass_kg": 1.1}),
    ("simulate", ("--sw1", "--sw2", "--sw3", "--sw4"), [
        *SIM, "--sw1", "up", "--sw2", "down", "--sw3", "up", "--sw4", "down", "--params",
        "{files}/col.toml"], 2, "--sw1..--sw4 = 'closed-loop': conflicts with --params col.toml:1:"
        " controllers.left, an open-loop controller"),
    # verify: the certificate's dry run (the resolution, nothing simulated)
    ("verify", ("--lab",), VER, 0, {**_lab_values("verify", model=False),
                                    "sources.controller.kc": 3.8,
                                    "sources.controller.level": "lab"}),
    ("verify", ("--kc",), [*VER, "--kc", "3.1"], 0, {"sources.controller.kc": 3.1,
                                                     "sources.controller.level": "option"}),
    ("verify", ("--num", "--den"), [*VER, "--num", "3.2 -3", "--den", "1 -0.9"], 0, {
        "sources.controller.num": [3.2, -3.0], "sources.controller.level": "option"}),
    ("verify", ("--controller", "--km0", "--tm0", "--to"), [
        *VER, "--controller", "open-loop", *C_OL], 0, {
        "sources.kind": "open-loop", "sources.controller.km0": 7.0,
        "sources.controller.to_s": 0.04, "sources.controller.level": "option"}),
    ("verify", ("--km0",), [*VER, "--km0", "7"], 2,
     "error: --km0 is Km0 of the open-loop inverse C_OL: the closed-loop controller ("),
    ("verify", ("--controller", "--to"), [*VER, "--controller", "closed-loop", "--to", "0.04"],
     2, "error: --to is To of the open-loop inverse C_OL: --controller closed-loop does not "
     "use it (it is feedback on the angle error); leave it out, or give --controller "
     "open-loop\n"),
    ("verify", ("--ts",), [*VER, "--ts", "0.01"], 0, {"sources.conditions.ts_s": 0.01,
                                                      "sources.conditions.level": "option"}),
    ("verify", ("--params",), [*VER, "--params", "{files}/k.toml"], 0, {
        "sources.controller.kc": 3.3, "sources.controller.level": "file"}),
    ("verify", ("--design",), [*VER, "--design", "{files}/design.json"], 0, {
        "sources.controller.kc": 3.7, "sources.controller.level": "file"}),
    ("verify", ("--preset",), [*VER, "--preset", "bench"], 0, {
        "sources.robot.level": "option", "sources.robot.source": "--preset; below: "
        "lab/robot.toml"}),
    ("verify", ("--kc", "--num"), [*VER, "--kc", "3", "--num", "3", "--den", "1"], 2,
     "--kc = 3.0: give either --kc or --num/--den, not both"),
    ("verify", ("--params", "--design"), [*VER, "--params", "{files}/k.toml", "--design",
                                          "{files}/design.json"], 2,
     "--design = '{files}/design.json': conflicts with k.toml:3: lab.Kc of --params "
     "k.toml: both give the controller"),
    # export: writes the program (cheap)
    ("export", ("--lab",), EXP, 0, {**_lab_values("export", model=False, robot=False),
                                    "sources.controller.kc": 3.8, "design.Kc": 3.8}),
    ("export", ("--kc",), [*EXP, "--kc", "3.1"], 0, {"design.Kc": 3.1,
                                                     "sources.controller.level": "option"}),
    ("export", ("--num", "--den"), [*EXP, "--num", "3.2 -3", "--den", "1 -0.9"], 0, {
        "sources.controller.num": [3.2, -3.0], "controller.num": [3.2, -3.0]}),
    ("export", ("--controller", "--km0", "--tm0", "--to"), [
        *EXP, "--controller", "open-loop", *C_OL], 0, {
        "sources.controller.to_s": 0.04, "sources.controller.level": "option"}),
    ("export", ("--ts", "--vm", "--freq", "--thdot-ref"), [*EXP, *CONDS, "--vm", "35"], 0, {
        "sources.conditions.ts_s": 0.01, "sources.conditions.vm_pct": 35.0,
        "sources.conditions.sq_wave_freq_hz": 0.25,
        "sources.conditions.thdot_ref_deg_s": 150.0, "sources.conditions.level": "option"}),
    ("export", ("--params",), [*EXP, "--params", "{files}/k.toml"], 0, {
        "design.Kc": 3.3, "sources.controller.level": "file"}),
    ("export", ("--design",), [*EXP, "--design", "{files}/design.json"], 0, {
        "design.Kc": 3.7, "sources.controller.level": "file"}),
    ("export", ("--controller", "--tm0", "--num", "--den"), [
        *EXP, "--controller", "open-loop", "--num", "1", "--den", "1", "--tm0", "0.1"], 2,
     "error: --tm0 is Tm0 of the open-loop inverse C_OL: the open-loop controller is C(z) num "
     "= [1], den = [1] on the reference, not the built-in inverse, so it is not used; leave "
     "it out\n"),
    ("export", ("--kc", "--controller"), [*EXP, "--controller", "open-loop", "--kc", "3"], 2,
     "--kc = 3.0: Kc is for closed-loop; open-loop uses C_OL"),
    # design and analyze: the box, the gain, C_OL, the conditions
    ("design", ("--lab",), DES, 0, {**_lab_values("design", robot=False),
                                    "sources.controller.kc": 3.8,
                                    "sources.open_loop.to_s": 0.03}),
    ("design", ("--kc",), [*DES, "--kc", "3.5"], 0, {"sources.controller.kc": 3.5,
                                                     "sources.controller.level": "option"}),
    ("design", ("--km0", "--tm0"), [*DES, "--km0", "7.2", "--tm0", "0.1"], 0, {
        "sources.model.km0": 7.2, "sources.model.tm0_s": 0.1, "sources.model.km_min": 6.1}),
    ("design", ("--to",), [*DES, "--to", "0.04"], 0, {"sources.open_loop.to_s": 0.04,
                                                      "sources.open_loop.level": "option"}),
    ("design", ("--ts", "--thdot-ref", "--freq"), [*DES, *CONDS], 0, {
        "sources.conditions.ts_s": 0.01, "sources.conditions.thdot_ref_deg_s": 150.0,
        "sources.conditions.sq_wave_freq_hz": 0.25, "sources.conditions.level": "option"}),
    ("design", ("--km-range", "--tm-range"), [*DES, *BOXES], 0, {
        "sources.model.km_min": 6.0, "sources.model.tm_max_s": 0.11,
        "sources.model.level": "option"}),
    ("design", ("--ranges",), [*DES, "--ranges", "{files}/ranges.json"], 0, {
        "sources.model.km_min": 6.3, "sources.model.level": "file"}),
    ("design", ("--ranges", "--km-range"), [*DES, "--ranges", "{files}/ranges.json",
                                            "--km-range", "6", "8"], 2,
     "give either --ranges or --km-range/--tm-range, not both"),
    ("design", ("--controller",), [*DES, "--controller", "lead", "--kc", "1"], 2,
     "--kc = 1.0: conflicts with --controller lead"),
    ("analyze", ("--lab",), ANA, 0, {**_lab_values("analyze", robot=False),
                                     "sources.controller.kc": 3.8}),
    ("analyze", ("--kc",), [*ANA, "--kc", "3.5"], 0, {"sources.controller.kc": 3.5,
                                                      "sources.controller.level": "option"}),
    ("analyze", ("--km0", "--tm0", "--to"), [*ANA, *C_OL], 0, {
        "sources.model.km0": 7.0, "sources.open_loop.to_s": 0.04}),
    ("analyze", ("--ts",), [*ANA, "--ts", "0.01"], 0, {"sources.conditions.ts_s": 0.01}),
    ("analyze", ("--km-range", "--tm-range"), [*ANA, *BOXES], 0, {
        "sources.model.km_min": 6.0, "sources.model.level": "option"}),
    ("analyze", ("--ranges",), [*ANA, "--ranges", "{files}/ranges.json"], 0, {
        "sources.model.km_min": 6.3, "sources.model.level": "file"}),
    # compare-designs: P only, no sampled robots
    ("compare-designs", ("--lab",), CMP, 0, {**_lab_values("compare-designs"),
                                             "ranges.km_min": 6.1}),
    ("compare-designs", ("--km-range", "--tm-range", "--km0", "--tm0", "--ts", "--preset"), [
        *CMP, *BOXES, "--km0", "7.2", "--tm0", "0.1", "--ts", "0.01", "--preset", "bench"], 0, {
        "sources.model.level": "option", "ranges.km_min": 6.0, "ranges.km0": 7.2,
        "sources.conditions.ts_s": 0.01, "timings.0.ts_s": 0.01,
        "sources.robot.level": "option"}),
    ("compare-designs", ("--ranges",), [*CMP, "--ranges", "{files}/ranges.json", "--km-range",
                                        "6", "8"], 2,
     "give either --ranges or --km-range/--tm-range, not both"),
    # map: one robot a cell; --kc is the grid, not a chosen gain
    ("map", ("--lab", "--kc"), [*MAP, "--kc", "3.8"], 0, {
        **_lab_values("map", model=False), "kc": [3.8]}),
    ("map", ("--ts", "--params", "--preset"), [*MAP, "--kc", "3,4", "--ts", "0.01",
                                               "--params", "{files}/r.toml", "--preset",
                                               "bench"], 0, {
        "kc": [3.0, 4.0], "ts_s": [0.01], "sources.conditions.ts_s": 0.01,
        "sources.robot.robot": "from r.toml; preset bench", "sources.robot.level": "option"}),
    # identify: the simulated test by hand (the robot and the test signal)
    ("identify", ("--lab", "--km", "--tm"), IDF, 0, {
        "mode": "by_hand", "source.config.lab.vm_pct": 40.0,
        "source.config.lab.sq_wave_freq_hz": 0.2, "source.config.lab.km": 7.0,
        "source.config.robot.battery.open_circuit_v": 7.6}),
    ("identify", ("--vm", "--freq"), [*IDF, "--vm", "35", "--freq", "0.25"], 0, {
        "source.config.lab.vm_pct": 35.0, "source.config.lab.sq_wave_freq_hz": 0.25}),
    ("identify", ("--preset", "--battery-v", "--mass-kg"), [*IDF, *ROBOT], 0, {
        "source.config.robot.battery.open_circuit_v": 7.0,
        "source.config.robot.body.mass_kg": 1.1,
        "source.config.robot.left.static_friction_n_m": 0.04}),
    ("identify", ("--vm",), ["identify", "--log", str(STEP), "--vm", "35", "--lab", "{lab}"],
     2, "--vm = 35.0: sets the simulated test's signal; not with --log"),
    ("lab show", ("--lab",), ["lab", "show", "--lab", "{lab}"], 0, {
        **_lab_values("lab show"), "sources.controller.kc": 3.8}),
]


def _commands() -> dict[str, set[str]]:
    """Every command (``lab init`` for a subcommand) and the first name of each option."""
    import typer.main

    from ev3drive.apps.cli.app import COMMANDS

    group = typer.main.get_command(app)
    out: dict[str, set[str]] = {}

    def walk(cmd, name: str) -> None:
        if getattr(cmd, "commands", None):
            for sub, c in cmd.commands.items():
                walk(c, f"{name} {sub}")
            return
        out[name] = {p.opts[0] for p in cmd.params
                     if p.param_type_name == "option" and p.opts[0] != "--help"}

    for name in COMMANDS:
        walk(group.load(name), name)
    return out


def test_every_option_of_every_command_is_walked() -> None:
    commands = _commands()
    walked = {(c, o) for c, opts, *_ in CASES for o in opts}
    for cmd, opts in commands.items():
        for opt in opts:
            if opt not in RESOLVED:
                assert opt in NOT_RESOLVED, f"{cmd} {opt}: a source of the resolution?"
            elif cmd != "report":  # report reads the lab's results: tests/test_report.py
                assert (cmd, opt) in walked or (cmd, opt) in ELSEWHERE, f"{cmd} {opt}"
    for cmd, opt in walked | set(ELSEWHERE):
        assert opt in commands[cmd], f"{cmd} has no {opt}"
    # every command the lab concerns takes --lab
    for cmd in ("identify", "simulate", "design", "analyze", "verify", "export",
                "compare-designs", "map", "calibrate", "fidelity", "studio", "lab show"):
        assert "--lab" in commands[cmd], cmd


def _at(doc, path: str):
    for part in path.split("."):
        doc = doc[int(part)] if isinstance(doc, list) else doc[part]
    return doc


@pytest.fixture(scope="module")
def walk_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("files")
    (d / "k.toml").write_text("# a gain\n[lab]\nKc = 3.3\n")
    (d / "r.toml").write_text("[robot.battery]\nopen_circuit_v = 7.0\n")
    (d / "col.toml").write_text("".join(
        f"[controllers.{s}]\nnum = [1.0, -0.9]\nden = [1.0, -0.5]\ninput = 'reference'\n"
        for s in ("left", "right")))
    (d / "cl.toml").write_text("# a closed-loop run\n[sim]\nmode = 'closed-loop'\n")
    (d / "design.json").write_text(json.dumps({"command": "design", "kc": 3.7}))
    (d / "ranges.json").write_text(json.dumps({
        "km0": 7.0, "tm0_s": 0.1, "km_min": 6.3, "km_max": 7.7, "tm_min_s": 0.08,
        "tm_max_s": 0.12}))
    return d


@pytest.mark.parametrize(("cmd", "opts", "args", "code", "want"), CASES,
                         ids=[f"{c[0]}:{','.join(c[1])}:{c[3]}" for c in CASES])
def test_an_option_is_honoured_or_refused_naming_both(
        walk_lab: Path, walk_files: Path, tmp_path: Path, cmd: str, opts: tuple[str, ...],
        args: list[str], code: int, want: dict | str) -> None:
    full = [a.replace("{lab}", str(walk_lab)).replace("{out}", str(tmp_path))
            .replace("{files}", str(walk_files)) for a in args]
    before = (walk_lab / LAB_FILE).read_text()
    if code == 2:
        r = _run(full, code=2)
        text = want.replace("{files}", str(walk_files))
        assert r.stderr.startswith("error: ") and text in r.stderr, r.stderr
    else:
        doc = _json(full, code)
        got = {k: _at(doc, k) for k in want}
        assert got == pytest.approx(want, rel=1e-12) if all(
            isinstance(v, float) for v in want.values()) else got == want
    assert (walk_lab / LAB_FILE).read_text() == before  # exploring never writes the lab


def test_lab_init_with_a_preset(tmp_path: Path) -> None:
    _run(["lab", "init", tmp_path / "l", "--preset", "bench"])
    r = resolve(lab=tmp_path / "l", config={})
    assert (r.robot.value, r.robot.level) == ("built-in (bench)", "lab")
    assert r.config.robot.left.static_friction_n_m == 0.04  # the bench preset's


def test_identify_of_a_real_log_records_its_digest_and_flags_in_the_lab(tmp_path: Path) -> None:
    """A fit of a real log goes into the lab with the log's SHA-256 and the fit's flags, so the
    design built on it can say what it stands on."""
    import hashlib

    log = Path(__file__).parent / "data" / "real_logs" / "ev3dev_step_p40_ms.txt"
    lab = tmp_path / "lab"
    _run(["lab", "init", lab])
    doc = _json(["identify", "--log", log, "--command", "40", "--no-figures", "--lab", lab])
    model = load_lab(lab).table("model")
    assert model["method"] == "identify --log" and model["runs"] == str(log)
    assert model["log_sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()
    assert model["flags"] == [f"{f['wheel']} {f['subject']}: {f['reason']}"
                              for f in doc["flags"]]
    assert model["supported"] is (not doc["flags"])


def test_a_lab_given_as_the_current_folder_is_shown_by_its_folders_name(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ev3drive.lab.state import init_lab, load_lab

    init_lab(tmp_path / "mylab")
    monkeypatch.chdir(tmp_path / "mylab")
    assert load_lab(Path(".")).shown("lab.toml") == "mylab/lab.toml"
    assert load_lab(Path(".")).shown("/abs/ranges.json") == "/abs/ranges.json"


def test_the_python_lab_api_leaves_the_lab_the_commands_leave(tmp_path: Path) -> None:
    # open_lab, record_identification and record_design write what `lab init`,
    # `identify --sweep --lab` and `design --save --lab` write; a second lab is the CLI's
    import ev3drive
    from ev3drive.lab.state import model_digest

    sweep = ev3drive.run_sweep(vm_pct=[30, 40], freq_hz=[1 / 6])
    lab = ev3drive.open_lab(tmp_path / "py")
    assert ev3drive.open_lab(tmp_path / "py").data == lab.data  # opened again, not restarted
    with pytest.raises(ev3drive.ParameterError, match="holds no identified model yet"):
        ev3drive.record_design(lab, kc=3.5)
    lab = ev3drive.record_identification(lab, sweep)
    assert lab.model == sweep.ranges
    from ev3drive.lab import read_ranges_file

    assert read_ranges_file(tmp_path / "py" / "identify" / "ranges.json")[0] == sweep.ranges
    m = lab.table("model")
    assert (m["file"], m["digest"], m["runs"]) == (
        "identify/ranges.json", model_digest(sweep.ranges),
        "sweep of 2 runs: Vm 30,40 %, SqWaveFreq 0.1667 Hz")
    lab = ev3drive.record_design(tmp_path / "py", kc=3.5, to_s=0.035)
    assert lab.table("controller")["kc"] == 3.5 and not lab.stale("controller")
    ol = lab.table("open_loop")
    assert (ol["km0"], ol["tm0_s"], ol["to_s"]) == (sweep.ranges.km0, sweep.ranges.tm0_s, 0.035)
    for bad in ({}, {"kc": 0.0}, {"to_s": float("nan")}):
        with pytest.raises(ev3drive.ParameterError):
            ev3drive.record_design(lab, **bad)
    with pytest.raises(ev3drive.ParameterError, match="already holds a lab"):
        ev3drive.open_lab(tmp_path / "py", preset="bench")
    # the command's lab from the same ranges file: the same [model] and [controller]
    cli = tmp_path / "cli"
    assert runner.invoke(app, ["lab", "init", str(cli)]).exit_code == 0
    from ev3drive.lab.recording import record_model

    record_model(ev3drive.open_lab(cli), tmp_path / "py" / "identify" / "ranges.json",
                 "identify --sweep", m["runs"])
    res = runner.invoke(app, ["design", "--lab", str(cli), "--kc", "3.5", "--save",
                              "--out", str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    theirs = ev3drive.open_lab(cli)
    assert theirs.model == lab.model and theirs.table("controller")["kc"] == 3.5
    assert theirs.table("controller")["model_digest"] == lab.table("controller")["model_digest"]
