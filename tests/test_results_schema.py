"""A results file is read by its schema: every malformed file is refused with exit 2, naming
the file and the entry, before anything is built from it.

The corpus starts from a workshop's real ``results.json`` (``tests/data/results``) and breaks
it the ways a file breaks: cut short, an entry removed, a wrong type, a number JSON does not
have, an unknown version, a file too large or not a file at all. Each broken file is stamped
with a fresh digest, so the refusal is the schema's and not the digest's.
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli import app
from ev3drive.errors import ParameterError
from ev3drive.io.digest import stamp_digest
from ev3drive.io.files import MAX_FILE_ENV
from ev3drive.io.results import RESULTS_VERSIONS, read_results, validate_results

runner = CliRunner()
FIXTURE = Path(__file__).parent / "data" / "results" / "workshop.json"


@pytest.fixture(scope="module")
def base() -> dict[str, Any]:
    return json.loads(FIXTURE.read_text())


def test_a_workshops_results_file_fits_its_schema(base: dict[str, Any]) -> None:
    assert validate_results(base, "--from results.json") is base
    assert RESULTS_VERSIONS["ev3drive.workshop"] == (2,)


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(doc: dict[str, Any]) -> None:
        *head, last = path.split("/")
        cur: Any = doc
        for k in head:
            cur = cur[int(k)] if isinstance(cur, list) else cur[k]
        cur[int(last) if isinstance(cur, list) else last] = value
    return edit


def _drop(path: str) -> Callable[[dict[str, Any]], None]:
    def edit(doc: dict[str, Any]) -> None:
        *head, last = path.split("/")
        cur: Any = doc
        for k in head:
            cur = cur[int(k)] if isinstance(cur, list) else cur[k]
        del cur[last]
    return edit


#: (case, the edit, what the message says after ``--from FILE: ``)
EDITS: list[tuple[str, Callable[[dict[str, Any]], None], str]] = [
    ("unknown version", _set("schema_version", 999),
     "schema_version = 999: is not a version this ev3drive reads (written by a newer "
     "ev3drive?); it reads ev3drive.workshop version 2"),
    ("old version", _set("schema_version", 1),
     "schema_version = 1: is not a version this ev3drive reads; it reads ev3drive.workshop "
     "version 2"),
    ("version as text", _set("schema_version", "2"),
     "schema_version = '2': must be a whole number; this ev3drive reads ev3drive.workshop "
     "version 2"),
    ("no version", _drop("schema_version"),
     "schema_version: is missing; this ev3drive reads ev3drive.workshop version 2"),
    ("count as a word", _set("n_robots", "many"), "n_robots = 'many': must be a whole number"),
    ("negative count", _set("n_robots", -3), "n_robots = -3: must be 0 or more"),
    ("verdict as a word", _set("passed", "yes"), "passed = 'yes': must be true or false"),
    ("no design", _drop("design"),
     "design: is missing: not a complete ev3drive.workshop file; rerun the command that "
     "wrote it"),
    ("no reference speed", _drop("lab/thdot_ref_deg_s"),
     "lab.thdot_ref_deg_s: is missing: not a complete ev3drive.workshop file; rerun the "
     "command that wrote it"),
    ("gain as text", _set("design/chosen/kc", "3.9"),
     "design.chosen.kc = '3.9': must be a finite number"),
    ("gain as a bool", _set("design/chosen/kc", True),
     "design.chosen.kc = True: must be a finite number"),
    ("a check's number as a list", _set("validation/closed-loop/nominal/checks/2/measured", [1]),
     "validation.closed-loop.nominal.checks[2].measured = [1]: must be a finite number"),
    ("checks as an object", _set("validation/open-loop/nominal/checks", {}),
     "validation.open-loop.nominal.checks = {}: must be a JSON list"),
    ("a figure as a number", _set("report_figures/bode", 5),
     "report_figures.bode = 5: must be text"),
    ("section as a list", _set("identification", []),
     "identification = []: must be a JSON object"),
    ("no box", _drop("sweep/design/ranges"),
     "sweep.design.ranges: is missing: not a complete ev3drive.workshop file; rerun the "
     "command that wrote it"),
    ("wrong kind", _set("kind", "ev3drive.identify"),
     "kind = 'ev3drive.identify': is not a results file ev3drive reads (expected "
     "'ev3drive.workshop' or 'ev3drive.grade')"),
]


def _write(tmp_path: Path, doc: Any) -> Path:
    p = tmp_path / "w" / "results.json"
    p.parent.mkdir(exist_ok=True)
    p.write_text(json.dumps(stamp_digest(doc) if isinstance(doc, dict) else doc))
    return p


@pytest.mark.parametrize(("case", "edit", "message"), EDITS, ids=[e[0] for e in EDITS])
def test_a_malformed_results_file_is_refused_naming_the_entry(
        tmp_path: Path, base: dict[str, Any], case: str, edit: Callable, message: str) -> None:
    doc = copy.deepcopy(base)
    edit(doc)
    p = _write(tmp_path, doc)
    rep = runner.invoke(app, ["report", "--from", str(p)])
    assert rep.exit_code == 2, rep.output
    assert rep.stderr.strip() == f"error: --from {p}: {message}"
    assert not (p.parent / "report").exists()  # nothing built from it
    chk = runner.invoke(app, ["check", str(p)])
    assert chk.exit_code == 2, chk.output
    assert chk.stderr.strip() == f"error: FILE {p}: {message}"


#: (case, the file's text, the message after ``--from FILE: ``)
TEXTS: list[tuple[str, str, str]] = [
    ("empty", "", "line 1: is not JSON (Expecting value); a truncated or hand-edited file? "
     "rerun the command that wrote it"),
    ("NaN", '{"kind": "ev3drive.workshop",\n "passed": NaN}',
     "line 2: NaN is not a number a results file holds"),
    ("Infinity", '{"kind": "ev3drive.workshop",\n\n "seed": -Infinity}',
     "line 3: -Infinity is not a number a results file holds"),
    ("overflow", '{"kind": "ev3drive.workshop", "seed": 1e999}',
     "line 1: 1e999 is too large for a number"),
    ("huge integer", '{"seed": ' + "9" * 5000 + "}",
     "line 1: a whole number of 5000 digits is not a number a results file holds"),
    ("deep", "[" * 50_000 + "]" * 50_000, "is nested too deeply to be a results file"),
    ("a list", "[1, 2]", "is a JSON list, not a results file (a JSON object)"),
]


@pytest.mark.parametrize(("case", "text", "message"), TEXTS, ids=[t[0] for t in TEXTS])
def test_a_results_file_that_is_not_json_of_numbers_is_refused(
        tmp_path: Path, case: str, text: str, message: str) -> None:
    p = tmp_path / "results.json"
    p.write_text(text)
    rep = runner.invoke(app, ["report", "--from", str(p)])
    assert rep.exit_code == 2, rep.output
    assert rep.stderr.strip() == f"error: --from {p}: {message}"


def test_a_truncated_results_file_names_its_line(tmp_path: Path) -> None:
    text = json.dumps(json.loads(FIXTURE.read_text()), indent=1)
    p = tmp_path / "results.json"
    p.write_text(text[: len(text) // 2])
    with pytest.raises(ParameterError) as exc:
        read_results(p, option="--from")
    line = text[: len(text) // 2].count("\n") + 1
    assert str(exc.value).startswith(f"--from {p}: line {line}: is not JSON")


def test_a_results_file_over_its_limit_is_refused_unread(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "results.json"
    p.write_bytes(FIXTURE.read_bytes())
    monkeypatch.setenv(MAX_FILE_ENV, "0.01")  # 10 kB: the fixture is larger
    rep = runner.invoke(app, ["report", "--from", str(p)])
    assert rep.exit_code == 2
    size = p.stat().st_size
    assert rep.stderr.strip() == (
        f"error: --from = {str(p)!r}: is {size:,} bytes, over the {int(0.01 * (1 << 20)):,} "
        f"bytes {MAX_FILE_ENV}=0.01 allows; give a larger --max-file-mb (or raise "
        f"{MAX_FILE_ENV}) to read it")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes")
def test_a_named_pipe_as_results_is_refused_at_once(tmp_path: Path) -> None:
    fifo = tmp_path / "results.json"
    os.mkfifo(fifo)
    for args, option in ((["report", "--from", str(fifo)], "--from"),
                         (["check", str(fifo)], "FILE")):
        res = runner.invoke(app, args)
        assert res.exit_code == 2
        assert res.stderr.strip() == (f"error: {option} = {str(fifo)!r}: is a named pipe "
                                      "(FIFO), not a regular file: save the data to a file "
                                      "first")


def test_a_grade_file_of_an_unknown_version_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "grade.json"
    p.write_text(json.dumps({"kind": "ev3drive.grade", "schema_version": 7}))
    res = runner.invoke(app, ["check", str(p)])
    assert res.exit_code == 2
    assert res.stderr.strip() == (f"error: FILE {p}: schema_version = 7: is not a version "
                                  "this ev3drive reads (written by a newer ev3drive?); it "
                                  "reads ev3drive.grade version 1")


def test_report_refuses_a_grade_file(tmp_path: Path) -> None:
    p = tmp_path / "grade.json"
    p.write_text(json.dumps({"kind": "ev3drive.grade"}))
    res = runner.invoke(app, ["report", "--from", str(p)])
    assert res.exit_code == 2
    assert res.stderr.strip() == (f"error: --from {p}: kind = 'ev3drive.grade': is not what "
                                  "this command reads (expected 'ev3drive.workshop')")
