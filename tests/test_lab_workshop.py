"""The workshop on a lab from Python (``run_lab_workshop``) and what a workshop run records in
the lab: in-process and without running the workshop (its run is covered by the notebooks'
test, which builds notebook 4's report with it, and by ``tests/test_workshop.py``).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from ev3drive import open_lab, record_design, run_lab_workshop
from ev3drive.apps.workshop import record_workshop_lab
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.lab.recording import record_model
from ev3drive.lab.state import load_lab
from ev3drive.model.params import LAB_MODEL_BOX, ModelRanges


def _ranges(path: Path, box: ModelRanges) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"kind": "ev3drive.model_ranges", "schema_version": 1,
                                "ranges": dataclasses.asdict(box)}))
    return path


@pytest.fixture
def lab(tmp_path: Path):
    """A lab whose model is the handout's box, identified by ``identify --sweep``, and a Kc
    chosen on it."""
    state = open_lab(tmp_path / "lab")
    record_model(state, _ranges(state.root / "identify" / "ranges.json", LAB_MODEL_BOX),
                 "identify --sweep", "sweep of 15 runs")
    return record_design(state.root, kc=3.4)


@pytest.mark.parametrize("kw, message", [
    ({"n_robots": -1}, "n_robots = '-1': must be a whole number >= 0"),
    ({"n_robots": 2.5}, "n_robots = '2.5': must be a whole number >= 0"),
    ({"n_robots": True}, "n_robots = 'True': must be a whole number >= 0"),
    ({"seed": -3}, "seed = '-3': must be a whole number >= 0"),
    ({"date": "25/12/2026"}, "report date = '25/12/2026' is not a date YYYY-MM-DD"),
])
def test_bad_arguments_are_refused_before_anything_runs(lab, kw, message) -> None:
    before = sorted(p.relative_to(lab.root) for p in lab.root.rglob("*"))
    with pytest.raises(Ev3DriveError) as err:
        run_lab_workshop(lab, **kw)
    assert message in str(err.value).replace('"', "'")
    assert sorted(p.relative_to(lab.root) for p in lab.root.rglob("*")) == before


def test_a_folder_without_a_lab_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="lab"):
        run_lab_workshop(tmp_path / "nowhere")


def test_the_same_box_keeps_the_labs_record_of_it(lab) -> None:
    # the workshop wrote the box it identified; equal to the lab's, nothing changes
    assert record_workshop_lab(lab.root, lab, {}) is None
    after = load_lab(lab.root)
    assert after.table("model")["method"] == "identify --sweep"
    assert after.table("controller")["kc"] == 3.4 and not after.stale("controller")


def test_a_different_box_replaces_the_labs_model_and_says_so(lab) -> None:
    other = dataclasses.replace(LAB_MODEL_BOX, km_max=7.9)
    _ranges(lab.root / "identify" / "ranges.json", other)
    said = record_workshop_lab(lab.root, lab, {})
    assert said is not None and "replaces the model the lab held (Km0 = 6.95)" in said
    assert "stale" in said
    after = load_lab(lab.root)
    assert after.model == other and after.table("model")["method"] == "workshop"
    assert after.stale("controller")


def test_a_new_folder_becomes_a_lab_with_the_runs_box(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _ranges(out / "identify" / "ranges.json", LAB_MODEL_BOX)
    assert record_workshop_lab(out, None, {}, meta={"author": "A. Student"}) is None
    state = load_lab(out)
    assert state.model == LAB_MODEL_BOX and state.table("report") == {"author": "A. Student"}
