"""Grading a class: the instructor's conditions, every submission read, marks, integrity.

The populations are tiny (epsilon 0.5, delta 0.2: 3 robots) so the class grades in seconds;
the verdicts asserted are the ones the nominal robot and the box decide.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.encoding import dumps

runner = CliRunner()
DATA = Path(__file__).parent / "data"
CONDITIONS = 'seed = 11\nTs = 0.005\nThDotRef = 210\ndelay = 0\ndisturbance = false\n' \
             'epsilon = 0.5\ndelta = 0.2\n'
STUDIO_SAVE = """# ev3drive design saved by `ev3drive studio`
[sim]
mode = "closed-loop"
disturbance = false
[lab]
Kc = 3.6
"""


def _workshop_doc(kc: float, **edits: object) -> dict:
    """A workshop's results.json as the workshop writes it, with its chosen Kc set to ``kc``
    and top-level ``edits`` (a malformed or other-version submission)."""
    doc = json.loads((DATA / "results" / "workshop.json").read_text())
    doc["design"]["chosen"]["kc"] = kc
    return {**doc, **edits}


def _class(root: Path) -> Path:
    """A class folder with every kind of submission (one folder per group, LMS style)."""
    cls = root / "class"

    def put(rel: str, text: str | bytes) -> None:
        p = cls / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text, encoding="utf-8")

    put("g01/design.toml", STUDIO_SAVE)                                     # good
    put("g02/ol_tab.toml", '[sim]\nmode = "open-loop"\n[lab]\nKc = 3.5\nThDotRef = 120\n'
        'Km0 = 7.0\n')                                                     # open-loop tab
    put("g03/params.toml", "[lab]\nKc = 8\n")                              # failing
    shutil.copy(DATA / "lab_scripts" / "Robot_model_param_2020.m", cls / "g04.m")  # .m script
    put("g05/coef.json", '{"num_z": [3.4], "den_z": [1], "input": "error", "ts_s": 0.01}')
    put("g06/export.json", json.dumps({
        "kind": "ev3drive.export", "target": "pybricks", "ts_s": 0.01, "delay_samples": 1,
        "controller": {"num": [3.7, -3.2], "den": [1.0, -0.5], "input": "error",
                       "ff_num": [], "aw_beta": 0.0}}))                     # other Ts, delay
    put("g07/design.json", json.dumps({"design": {
        "family": "pid", "num_z": [3.9], "den_z": [1.0], "ts_s": 0.005,
        "parameters": {"kp": 3.9}}}))                                       # family design
    put("g08/lab/lab.toml", "schema_version = 1\n[controller]\nkc = 3.3\n"
        '[conditions]\nts_s = 0.008\n')                                    # a lab folder
    put("g09/results.json", json.dumps(_workshop_doc(kc=3.6)))              # same as g01
    put("g10/broken.toml", "[lab\nKc = 3")                                 # broken
    put("g11/deep.json", "[" * 5000 + "]" * 5000)                          # hostile: nesting
    put("g12/hostile.toml", '[report]\ngroup = "{{ cycler.__init__.__globals__.os.system('
        '\'touch PWNED\') }}"\n[lab]\nKc = 3.6\nThDotRef = 100\n'
        '[robot.battery]\nopen_circuit_v = 8.2\n')                          # hostile template
    put("g13/studio_export.json", '{"feedback": {"num_z": [3.5]}, "open_loop": {}}')  # no den
    put("g14/copy.toml", STUDIO_SAVE.replace("\n", "\n\n").replace("# ev3drive", "#  copied"))
    put("g15/week3/final/design.toml", "[lab]\nKc = 3.8\n[sim]\ndelay_samples = 1\n")  # nested
    put("g16/typo.json", '{"num_z": [3.5], "den_z": [1], "input": "eror"}')
    put("g17/wheels.toml", '[controllers.left]\nnum = [3.5]\nden = [1]\ninput = "error"\n'
        '[controllers.right]\nnum = [60]\nden = [1]\ninput = "error"\n')
    put("g18/binary.toml", bytes(range(256)))
    put("g30/results.json", json.dumps(_workshop_doc(kc=3.6, schema_version=999)))  # newer
    put("g31/results.json", json.dumps(_workshop_doc(kc=3.6, n_robots="many")))     # edited
    put("g19/notes.txt", "our report is in the PDF")
    put("g20/hostile.m", "Ts = 0.005;\nKc = 3.7;\nsystem('touch PWNED');\n!touch PWNED\n"
        "eval('delete(\\'x\\')');\n")                                     # hostile script
    (cls / "g21").mkdir()
    (cls / "g21" / "link.toml").symlink_to(root / "conditions.toml")      # a link out
    put(".DS_Store", b"\x00\x01")
    return cls


@pytest.fixture(scope="module")
def graded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    root = tmp_path_factory.mktemp("grade")
    cls = _class(root)
    (root / "conditions.toml").write_text(CONDITIONS)
    res = runner.invoke(app, ["grade", str(cls), "--conditions", str(root / "conditions.toml"),
                              "--out", str(root / "out")])
    return root, res


def _rows(root: Path) -> dict[str, dict]:
    doc = json.loads((root / "out" / "grade.json").read_text())
    return {r["file"]: r for r in doc["rows"]}


def test_every_submission_is_a_row_naming_its_file(graded) -> None:
    root, res = graded
    assert res.exit_code == 2, res.output  # some files could not be read: that wins
    rows = _rows(root)
    assert sorted(rows) == [
        "g01/design.toml", "g02/ol_tab.toml", "g03/params.toml", "g04.m", "g05/coef.json",
        "g06/export.json", "g07/design.json", "g08/lab/", "g09/results.json",
        "g10/broken.toml", "g11/deep.json", "g12/hostile.toml", "g13/studio_export.json",
        "g14/copy.toml", "g15/week3/final/design.toml", "g16/typo.json", "g17/wheels.toml",
        "g18/binary.toml", "g20/hostile.m", "g30/results.json", "g31/results.json"]
    assert "skipped g19/notes.txt (not .toml/.json/.m)" in res.stderr
    assert "skipped .DS_Store (hidden)" in res.stderr
    assert "skipped g21/link.toml (a symbolic link: not followed)" in res.stderr
    # the group is the LMS folder, however deep the design sits
    assert rows["g15/week3/final/design.toml"]["group"] == "g15"
    assert rows["g04.m"]["group"] == "g04"  # a file at the top: its own name
    # counts printed, the exit code the unreadable files decide
    assert "21 submissions: 11 pass, 2 fail, 8 unreadable; 1 cluster(s) of copies" in res.stdout


def test_the_controller_each_submission_gives_is_the_one_graded(graded) -> None:
    root, _ = graded
    rows = _rows(root)
    kc = {f: r["controller"]["kc"] for f, r in rows.items()
          if r["controller"] and r["controller"]["form"] == "p"}
    assert kc == {"g01/design.toml": 3.6, "g02/ol_tab.toml": 3.5, "g03/params.toml": 8.0,
                  "g04.m": 4.0, "g05/coef.json": 3.4, "g08/lab/": 3.3,
                  "g09/results.json": 3.6, "g12/hostile.toml": 3.6, "g14/copy.toml": 3.6,
                  "g15/week3/final/design.toml": 3.8, "g20/hostile.m": 3.7}
    assert rows["g06/export.json"]["controller"]["num"] == [3.7, -3.2]
    assert rows["g07/design.json"]["controller"]["form"] == "family"
    # the studio's open-loop tab holds the lab's Kc: graded, with a note
    assert rows["g02/ol_tab.toml"]["notes"] == [
        "saved from the open-loop tab: its feedback Kc is graded (C_OL is not)"]
    assert [r["status"] for f, r in rows.items() if f.startswith("g03")] == ["fail"]
    assert rows["g03/params.toml"]["failing"] == ["no_saturation"]


def test_the_instructors_conditions_apply_and_deviations_are_listed(graded) -> None:
    root, res = graded
    doc = json.loads((root / "out" / "grade.json").read_text())
    c = doc["conditions"]
    assert (c["seed"], c["lab"]["ts_s"], c["lab"]["thdot_ref_deg_s"], c["delay_samples"],
            c["plan"]["n_robots"]) == (11, 0.005, 210.0, 0, 3)
    assert c["source"] == "--conditions conditions.toml"
    assert "conditions (--conditions conditions.toml): Ts = 5 ms, ThDotRef = 210 deg/s" \
        in res.stdout
    assert "population (the lab preset's robots): battery_v uniform in [7, 8.2]" in res.stdout
    rows = _rows(root)
    dev = {f: r["deviations"] for f, r in rows.items() if r["deviations"]}
    assert dev == {
        "g02/ol_tab.toml": ["ThDotRef 120 deg/s (graded at 210 deg/s)"],
        "g05/coef.json": ["controller designed at Ts 10 ms (graded at 5 ms)"],
        "g06/export.json": ["controller designed at Ts 10 ms (its coefficients graded as "
                            "submitted at 5 ms)", "delay 1 sample(s) (graded at 0)"],
        "g08/lab/": ["lab.toml Ts 8 ms (graded at 5 ms)"],
        "g12/hostile.toml": ["ThDotRef 100 deg/s (graded at 210 deg/s)",
                             "robot battery.open_circuit_v 8.2 (graded on the instructor's "
                             "robots)"],
        "g15/week3/final/design.toml": ["delay 1 sample(s) (graded at 0)"]}
    # the deviation is not applied: the same Kc graded as a TOML or as a results file gives
    # the same numbers
    assert rows["g12/hostile.toml"]["nominal"] == rows["g01/design.toml"]["nominal"]
    with open(root / "out" / "grade.csv", encoding="utf-8") as f:
        table = {r["file"]: r for r in csv.DictReader(f)}
    assert table["g02/ol_tab.toml"]["deviations"] == "ThDotRef 120 deg/s (graded at 210 deg/s)"


def test_unreadable_files_say_why_in_the_users_words(graded) -> None:
    root, _ = graded
    rows = _rows(root)
    why = {f: r["reason"] for f, r in rows.items() if r["status"] == "unreadable"}
    assert why.pop("g18/binary.toml").startswith("is not UTF-8 text: byte 0x80")
    assert why == {
        "g10/broken.toml": "malformed TOML: Expected ']' at the end of a table declaration "
                           "(at line 1, column 5)",
        "g11/deep.json": "is nested too deeply to be a design or ranges file",
        "g13/studio_export.json": "studio_export.json: feedback.den_z = None: is missing",
        "g16/typo.json": "typo.json: input = 'eror': must be \"error\" (feedback on the angle "
                         "error) or \"reference\" (open loop)",
        "g17/wheels.toml": "wheels.toml:1: controllers.left = 'left != right': the two "
                           "wheels' controllers differ; this command runs one controller on "
                           "both wheels",
        # a workshop's results.json is read through the results schema, not for its Kc alone
        "g30/results.json": "results.json: schema_version = 999: is not a version this "
                            "ev3drive reads (written by a newer ev3drive?); it reads "
                            "ev3drive.workshop version 2",
        "g31/results.json": "results.json: n_robots = 'many': must be a whole number",
    }


def test_nothing_a_submission_holds_is_run_or_rendered(graded) -> None:
    root, _ = graded
    assert not list(root.rglob("PWNED"))
    assert not (Path.cwd() / "PWNED").exists()
    rows = _rows(root)
    # the template text is the group's name as written, never evaluated
    assert rows["g12/hostile.toml"]["group"] == "g12"
    # the script's calls are read, named and skipped, its gain graded
    assert rows["g20/hostile.m"]["notes"][0] == (
        "hostile.m:3: 'system('touch PWNED')' calls system, which ev3drive does not run; "
        "skipped")
    assert rows["g20/hostile.m"]["status"] == "pass"


def test_copies_are_clustered_with_their_files(graded) -> None:
    root, _ = graded
    rows = _rows(root)
    copies = {f: (r["copy_kind"], r["copies"]) for f, r in rows.items() if r["copies"]}
    same = ["g01/design.toml", "g09/results.json", "g12/hostile.toml", "g14/copy.toml"]
    assert sorted(copies) == same
    # the reformatted copy is the same file but for whitespace and comments
    assert copies["g14/copy.toml"] == ("same controller", [
        "g01/design.toml (identical file)", "g09/results.json", "g12/hostile.toml"])
    assert copies["g09/results.json"][1] == ["g01/design.toml", "g12/hostile.toml",
                                             "g14/copy.toml"]
    doc = json.loads((root / "out" / "grade.json").read_text())
    assert doc["summary"]["cluster_files"] == [same]


def test_marks_feedback_and_summary_are_written(graded) -> None:
    root, _ = graded
    out = root / "out"
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "grade.csv", "grade.html", "grade.json", "marks.csv", "summary.png"]
    with open(out / "grade.csv", encoding="utf-8") as f:
        table = list(csv.DictReader(f))
    text = (out / "grade.csv").read_text()
    assert "inf" not in text and "nan" not in text.lower()
    bad = next(r for r in table if r["file"] == "g03/params.toml")
    assert bad["failing"] == "spec 3 (no saturation)"
    assert float(bad["no_saturation_margin"]) < 0 < float(bad["ramp_error_margin"])
    assert bad["no_saturation_limit"] == "100.0" and bad["box"] == "fails"
    assert bad["worst_robot"].startswith("#") and float(bad["worst_battery_v"]) > 6.9
    good = next(r for r in table if r["file"] == "g01/design.toml")
    assert (good["status"], good["box"], good["robots"], good["robots_failed"]) == \
        ("pass", "holds", "3", "0")
    with open(out / "marks.csv", encoding="utf-8") as f:
        marks = {r["file"]: r for r in csv.DictReader(f)}
    assert (marks["g01/design.toml"]["total"], marks["g01/design.toml"]["out_of"]) == \
        ("10.0", "10.0")
    # specs 1 and 2 hold on every robot; spec 3, the nominal robot and the box do not
    assert marks["g03/params.toml"]["total"] == "4.0"
    assert marks["g10/broken.toml"]["total"] == "0.0"
    fb = marks["g03/params.toml"]["feedback"]
    assert fb.startswith("Graded: Kc = 8, at Ts 5 ms, ThDotRef 210 deg/s")
    assert "It fails spec 3 (no saturation)" in fb
    assert "Not applied" in marks["g02/ol_tab.toml"]["feedback"]
    summary = json.loads((out / "grade.json").read_text())["summary"]
    assert (summary["submissions"], summary["passed"], summary["failed"],
            summary["unreadable"]) == (21, 11, 2, 8)
    lo, hi = summary["feasible_kc"]["kc_min"], summary["feasible_kc"]["kc_max"]
    assert 2.5 < lo < 3.6 < hi < 8
    page = (out / "grade.html").read_text()
    assert '<img src="summary.png"' in page and page.count('<tr class="unread">') == 8


def test_grade_needs_the_instructors_seed(tmp_path: Path) -> None:
    cls = tmp_path / "c"
    cls.mkdir()
    (cls / "a.toml").write_text("[lab]\nKc = 3.6\n")
    res = runner.invoke(app, ["grade", str(cls), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.stderr.strip() == (
        "error: --seed = 'not given': grading needs the instructor's seed: give --seed N or "
        "`seed = N` in --conditions (there is no default, so a student cannot reproduce the "
        "robots)")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(("text", "message"), [
    ("seed = 1\nTs = -1\n", "--conditions c.toml: Ts"),
    ("seed = 1\nrobots = 3\n", "--conditions c.toml: robots = 3: unknown setting"),
    ("seed = 1\ndelay = 2\n", "c.toml: delay = 2: must be 0 or 1"),
    ("seed = -1\n", "c.toml: seed = -1: must be a whole number >= 0"),
    ("seed = 1\n[rubric]\nstyle = 2\n", "rubric.style = 2: unknown item"),
    ("seed = [1\n", "malformed"),
])
def test_a_bad_conditions_file_is_refused_naming_the_setting(tmp_path: Path, text: str,
                                                              message: str) -> None:
    cls = tmp_path / "cls"
    cls.mkdir()
    (cls / "a.toml").write_text("[lab]\nKc = 3.6\n")
    (tmp_path / "c.toml").write_text(text)
    res = runner.invoke(app, ["grade", str(cls), "--conditions", str(tmp_path / "c.toml"),
                              "--out", str(tmp_path / "o")])
    assert res.exit_code == 2, res.output
    assert message in res.stderr and res.stderr.startswith("error: ")
    assert not (tmp_path / "o").exists()


def test_an_option_that_contradicts_the_conditions_file_is_refused(tmp_path: Path) -> None:
    from ev3drive.errors import ParameterError
    from ev3drive.lab.grading import load_conditions

    (tmp_path / "c.toml").write_text("seed = 5\n")
    with pytest.raises(ParameterError, match="--seed = 6: conflicts with seed = 5"):
        load_conditions(tmp_path / "c.toml", seed=6)
    c = load_conditions(tmp_path / "c.toml", seed=5)
    assert c.seed == 5 and c.source == "--conditions c.toml"
    d = load_conditions(seed=3)
    assert d.source == "the lab's defaults (no --conditions given)"
    assert (d.lab.ts_s, d.lab.thdot_ref_deg_s, d.delay_samples, d.plan.n_robots) == \
        (0.005, 210.0, 0, 135)  # the default certificate: epsilon 0.05, delta 1e-3


def test_exit_code_precedence_and_counts() -> None:
    from ev3drive.lab.grading import ClassGrade, GradeRow, Submission, load_conditions

    cond = load_conditions(seed=1)
    s = Submission("g", Path("x.toml"), "x.toml", "file name")

    def grade(*statuses: str) -> ClassGrade:
        rows = tuple(GradeRow(s, st) for st in statuses)
        summary = {"submissions": len(rows), "passed": statuses.count("pass"),
                   "failed": statuses.count("fail"), "unreadable": statuses.count("unreadable"),
                   "clusters": 0}
        return ClassGrade(cond, rows, (), summary)

    assert grade("pass", "pass").exit_code == 0
    assert grade("pass", "fail").exit_code == 1
    assert grade("fail", "unreadable").exit_code == 2
    assert grade("unreadable").counts_line() == \
        "1 submissions: 0 pass, 0 fail, 1 unreadable; 0 cluster(s) of copies"


def test_a_roster_names_the_groups(tmp_path: Path) -> None:
    from ev3drive.lab.grading import find_submissions

    cls = tmp_path / "cls"
    (cls / "s1234").mkdir(parents=True)
    (cls / "s1234" / "a.toml").write_text("[lab]\nKc = 3\n")
    (cls / "b.toml").write_text('[report]\ngroup = "Team B"\n[lab]\nKc = 3\n')
    (cls / "c.json").write_text("{}")
    (tmp_path / "roster.csv").write_text("folder,group\ns1234,Team A\n")
    subs, _ = find_submissions(cls, tmp_path / "roster.csv")
    assert [(s.file, s.group, s.group_source) for s in subs] == [
        ("b.toml", "Team B", "[report] group"), ("c.json", "c", "file name"),
        ("s1234/a.toml", "Team A", "roster")]


# --- the resolution reads every controller file ------------------------------------------------

@pytest.mark.parametrize(("doc", "what", "text", "ts"), [
    ({"num_z": [3.4], "den_z": [1], "input": "error", "ts_s": 0.01}, "coefficients",
     "Kc = 3.4", 0.01),
    ({"num_z": [1.0, -0.9], "den_z": [1.0, -1.0], "input": "reference"}, "coefficients",
     "C(z) num = [1, -0.9], den = [1, -1] on the reference", None),
    ({"feedback": {"num_z": [3.8], "den_z": [1.0], "input": "error"},
      "open_loop": {"num_z": [1.0], "den_z": [1.0], "input": "reference"}, "ts_s": 0.005},
     "studio controller export", "Kc = 3.8", 0.005),
    ({"kind": "ev3drive.export", "ts_s": 0.01, "delay_samples": 1,
      "controller": {"num": [2.0, -1.5], "den": [1.0, -0.5], "input": "error"}},
     "export.json", "C(z) num = [2, -1.5], den = [1, -0.5] on the error", 0.01),
    ("workshop", "workshop results.json", "Kc = 3.36", 0.005),
    ({"command": "design", "kc": 3.5}, "Kc design.json", "Kc = 3.5", None),
])
def test_read_controller_file_reads_every_kind(tmp_path: Path, doc: dict, what: str,
                                               text: str, ts: float | None) -> None:
    from ev3drive.lab import read_controller_file, resolve

    p = tmp_path / "d.json"
    p.write_text(json.dumps(_workshop_doc(kc=3.36) if doc == "workshop" else doc))
    cf = read_controller_file(p)
    assert (cf.what, cf.controller.describe(), cf.ts_s) == (what, text, ts)
    r = resolve(controller_file=p)
    assert r.controller.value == cf.controller
    assert r.controller.source == f"d.json ({what})"
    # a transfer function's coefficients hold at their own period unless Ts is given
    if cf.controller.form == "tf" and ts is not None:
        assert r.conditions.value["ts_s"] == ts
    assert resolve(controller_file=p, conditions={"ts_s": 0.005}).conditions.value[
        "ts_s"] == 0.005


def test_read_controller_file_refuses_what_it_cannot_use(tmp_path: Path) -> None:
    from ev3drive.errors import ParameterError
    from ev3drive.lab import NotAControllerFile, read_controller_file, resolve

    p = tmp_path / "x.json"
    p.write_text('{"ts_s": "abc", "num_z": [1], "den_z": [1]}')
    with pytest.raises(ParameterError) as err:
        read_controller_file(p)
    assert str(err.value) == "--design x.json: ts_s = 'abc': must be a finite number > 0"
    p.write_text('{"versions": {}}')
    with pytest.raises(NotAControllerFile):
        read_controller_file(p)
    p.write_text('{"num_z": [1], "den_z": [0]}')
    with pytest.raises(ParameterError, match=r"den_z\[0\] = 0: must not be 0"):
        read_controller_file(p)
    p.write_text('{"num_z": [3], "den_z": [1], "input": "error"}')
    (tmp_path / "p.toml").write_text("[lab]\nKc = 3\n")
    with pytest.raises(ParameterError, match="conflicts with --params"):
        resolve(controller_file=p, params=tmp_path / "p.toml")
    with pytest.raises(ParameterError, match="conflicts with x.json"):
        resolve("open-loop", controller_file=p)


# --- integrity: the digest, check and report --from --------------------------------------------

def _workshop_results(tmp_path: Path) -> Path:
    """A workshop's results file as the workshop writes it (stamped with its digest)."""
    p = tmp_path / "w" / "results.json"
    p.parent.mkdir()
    p.write_bytes((Path(__file__).parent / "data" / "results" / "workshop.json").read_bytes())
    return p


def test_an_edited_results_file_is_caught_by_check_and_refused_by_report(
        tmp_path: Path) -> None:
    p = _workshop_results(tmp_path)
    ok = runner.invoke(app, ["check", str(p)])
    assert ok.exit_code == 0, ok.output
    assert "digest: matches" in ok.stdout and ": 0 do not reproduce" in ok.stdout
    doc = json.loads(p.read_text())
    doc["design"]["chosen"]["kc"] = 5.2  # the edit of the story: a better-looking gain
    p.write_text(json.dumps(doc))
    bad = runner.invoke(app, ["check", str(p), "--json"])
    assert bad.exit_code == 1
    got = json.loads(bad.stdout)
    assert got["digest"].startswith("its digest does not match its contents")
    wrong = {m["where"] for m in got["mismatches"]}
    # the feedback's numbers no longer come from its stated gain, and each is named
    assert "validation.closed-loop.nominal.checks[2].measured" in wrong
    assert all(w.startswith("validation.closed-loop") for w in wrong)
    rep = runner.invoke(app, ["report", "--from", str(p)])
    assert rep.exit_code == 2
    assert "its digest does not match its contents: the file was edited" in rep.stderr
    assert "detects editing, not a determined forger" in rep.stderr
    assert not (p.parent / "report").exists()


def test_check_names_a_grade_number_that_does_not_reproduce(tmp_path: Path) -> None:
    cls = tmp_path / "cls"
    cls.mkdir()
    (cls / "a.toml").write_text("[lab]\nKc = 3.6\n")
    res = runner.invoke(app, ["grade", str(cls), "--seed", "4", "--epsilon", "0.5",
                              "--delta", "0.2", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    g = tmp_path / "o" / "grade.json"
    assert runner.invoke(app, ["check", str(g)]).exit_code == 0
    doc = json.loads(g.read_text())
    doc["rows"][0]["population"]["worst"]["no_saturation"]["measured"] = 12.0
    g.write_text(json.dumps(doc))
    bad = runner.invoke(app, ["check", str(g)])
    assert bad.exit_code == 1
    assert "rows[0] (a.toml).population.worst.no_saturation.measured: the file says 12, " \
        in bad.stdout


def test_grade_resumes_from_its_store_with_the_same_marks(tmp_path: Path) -> None:
    cls = tmp_path / "cls"
    cls.mkdir()
    (cls / "a.toml").write_text("[lab]\nKc = 3.6\n")
    (cls / "b.json").write_text('{"num_z": [3.6], "den_z": [1], "input": "error"}')
    args = ["grade", str(cls), "--seed", "4", "--epsilon", "0.5", "--delta", "0.2",
            "--chunk-size", "2", "--store", str(tmp_path / "st")]
    first = runner.invoke(app, [*args, "--out", str(tmp_path / "o1")])
    assert first.exit_code == 0, first.output
    # the two files are one design: one folder of chunks (3 robots in chunks of 2)
    folders = list((tmp_path / "st").iterdir())
    assert len(folders) == 1
    assert sorted(p.name for p in folders[0].iterdir()) == [
        "chunk-000000.parquet", "chunk-000001.parquet", "manifest.json"]
    (folders[0] / "chunk-000001.parquet").unlink()  # a run stopped before its last chunk
    again = runner.invoke(app, [*args, "--out", str(tmp_path / "o2")])
    assert again.exit_code == 0, again.output
    assert (tmp_path / "o1" / "grade.csv").read_bytes() == \
        (tmp_path / "o2" / "grade.csv").read_bytes()
    other = runner.invoke(app, [*args[:3], "5", *args[4:], "--out", str(tmp_path / "o3")])
    assert other.exit_code == 2
    assert "holds chunks of another run" in other.stderr


def test_digest_round_trip_and_missing_digest() -> None:
    from ev3drive.errors import Ev3DriveError
    from ev3drive.io.digest import results_digest, stamp_digest, verify_results_digest

    doc = stamp_digest({"kind": "k", "x": [1.0, 2.5], "y": {"b": 1, "a": None}})
    verify_results_digest(json.loads(dumps(doc)), "f")  # survives its JSON round trip
    assert doc["digest"]["sha256"] == results_digest({"y": {"a": None, "b": 1}, "kind": "k",
                                                      "x": [1.0, 2.5]})
    with pytest.raises(Ev3DriveError, match="carries no digest"):
        verify_results_digest({"kind": "k"}, "f")


# --- properties ------------------------------------------------------------------------------

_values = st.floats(-1e6, 1e6, allow_nan=False) | st.integers(-1000, 1000) | st.text(max_size=5)


@given(st.dictionaries(st.text(min_size=1, max_size=6), _values, min_size=1, max_size=8),
       st.data())
def test_any_edit_of_a_stamped_document_is_caught(doc: dict, data: st.DataObject) -> None:
    from ev3drive.errors import Ev3DriveError
    from ev3drive.io.digest import stamp_digest, verify_results_digest

    doc.pop("digest", None)
    stamped = json.loads(dumps(stamp_digest(doc)))
    verify_results_digest(stamped, "f")
    key = data.draw(st.sampled_from(sorted(doc)))
    new = data.draw(_values.filter(lambda v: json.loads(dumps(v)) != stamped[key]))
    with pytest.raises(Ev3DriveError, match="does not match"):
        verify_results_digest({**stamped, key: new}, "f")


@given(st.lists(st.floats(-10, 10, allow_nan=False).filter(lambda v: abs(v) > 1e-3),
                min_size=1, max_size=3),
       # |a1| + |a2| < 1: every pole inside the unit circle (the controller is refused otherwise)
       st.lists(st.floats(-0.45, 0.45, allow_nan=False), max_size=2),
       st.floats(0.1, 10))
def test_the_same_law_scaled_is_the_same_design(num: list, den_tail: list,
                                                scale: float) -> None:
    from ev3drive.lab import Controller
    from ev3drive.lab.grading import design_key

    a = Controller("closed-loop", "tf", num=tuple(num), den=(1.0, *den_tail))
    b = Controller("closed-loop", "tf", num=tuple(scale * v for v in num),
                   den=tuple(scale * v for v in (1.0, *den_tail)))
    assert design_key(a, 0.005) == design_key(b, 0.005)
    c = Controller("closed-loop", "tf", num=tuple(2 * v for v in num), den=(1.0, *den_tail))
    assert design_key(a, 0.005) != design_key(c, 0.005)
