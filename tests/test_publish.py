"""Publishing a run's output in one step: a reader sees the old output or the new, never a mix.

The cases a user meets: an output folder that is a mount point (another filesystem: a rename
from beside it would cross devices), a folder where a file of the run goes, a long but legal
folder name, a rerun that writes fewer files than the run before, and a run killed while it
published.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli import app
from ev3drive.errors import ParameterError
from ev3drive.io.output import META_DIR, staged_output

runner = CliRunner()


def _user_files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and META_DIR not in p.relative_to(folder).parts}


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_rerun_replaces_its_own_files_and_keeps_everything_else(tmp_path: Path) -> None:
    target = tmp_path / "out"
    with staged_output(target, owner="simulate") as stage:
        (stage / "run.csv").write_text("first")
        (stage / "figs").mkdir()
        (stage / "figs" / "scope.png").write_text("png")
    (target / "notes.txt").write_text("the student's")  # never written by ev3drive
    with staged_output(target, owner="design") as stage:
        (stage / "design.json").write_text("{}")
    with staged_output(target, owner="simulate") as stage:  # --no-figures this time
        (stage / "run.csv").write_text("second")
    assert _user_files(target) == {"design.json": b"{}", "notes.txt": b"the student's",
                                   "run.csv": b"second"}
    assert not (target / "figs").exists()  # emptied by the rerun, so removed
    manifest = json.loads((target / META_DIR / "written-simulate.json").read_text())
    assert manifest == {"owner": "simulate", "files": ["run.csv"]}


def test_a_manifest_cannot_make_a_run_delete_outside_its_folder(tmp_path: Path) -> None:
    target = tmp_path / "out"
    outside = tmp_path / "precious.txt"
    outside.write_text("keep")
    with staged_output(target, owner="simulate") as stage:
        (stage / "a.csv").write_text("a")
    (target / META_DIR / "written-simulate.json").write_text(json.dumps(
        {"owner": "simulate", "files": ["../precious.txt", str(outside), "a.csv"]}))
    with staged_output(target, owner="simulate") as stage:
        (stage / "b.csv").write_text("b")
    assert outside.read_text() == "keep"
    assert _user_files(target) == {"b.csv": b"b"}


def test_a_folder_where_a_file_goes_is_refused_and_nothing_moves(tmp_path: Path) -> None:
    target = tmp_path / "out"
    (target / "closed-loop.csv").mkdir(parents=True)
    (target / "old.txt").write_text("old")
    with pytest.raises(ParameterError) as exc, staged_output(target, owner="simulate") as st:
        (st / "closed-loop.csv").write_text("new")
        (st / "other.csv").write_text("new")
    assert str(exc.value) == (f"--out = {str(target)!r}: cannot take this run's files: "
                              "closed-loop.csv (a folder is there): move them away or choose "
                              "another folder")
    assert _user_files(target) == {"old.txt": b"old"}
    assert list((target / META_DIR).iterdir()) == []  # no staging left


def test_a_clash_on_the_command_line_exits_2_naming_the_option(tmp_path: Path) -> None:
    target = tmp_path / "out"
    (target / "closed-loop.csv").mkdir(parents=True)
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--duration", "1",
                              "--no-figures", "--out", str(target)])
    assert res.exit_code == 2, res.output
    assert res.stderr.startswith(f"error: --out = {str(target)!r}: cannot take this run's "
                                 "files: closed-loop.csv (a folder is there)")


def test_a_long_legal_folder_name_works_and_a_too_long_one_is_refused(tmp_path: Path) -> None:
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    ok = tmp_path / ("r" * (name_max - 15))
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--duration", "1",
                              "--no-figures", "--out", str(ok)])
    assert res.exit_code == 0, res.output
    assert (ok / "closed-loop.csv").exists()
    ok2 = ok / "again"  # an existing folder of that name: staged inside it
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--duration", "1",
                              "--no-figures", "--out", str(ok)])
    assert res.exit_code == 0 and not ok2.exists()
    bad = tmp_path / ("r" * (name_max + 1))
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--duration", "1",
                              "--no-figures", "--out", str(bad)])
    assert res.exit_code == 2
    assert res.stderr == (f"error: --out = {str(bad)!r}: has a folder name of {name_max + 1} "
                          f"bytes; this filesystem allows at most {name_max}\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == [ok.name]


def test_a_publishing_killed_half_way_is_finished_by_the_next_run(tmp_path: Path) -> None:
    """A dead run's journal lists its files: the next run moves the rest in, removes the
    obsolete ones, and only then publishes its own."""
    target = tmp_path / "out"
    with staged_output(target, owner="simulate") as stage:
        (stage / "a.csv").write_text("old a")
        (stage / "b.csv").write_text("old b")
        (stage / "c.csv").write_text("old c")
    # a run that wrote a and d, moved a, and was killed before d and the removal of b, c
    dead = target / META_DIR / f"staging-{_dead_pid()}-0a1b"
    dead.mkdir()
    (dead / "d.csv").write_text("new d")
    (target / "a.csv").write_text("new a")
    (dead / ".publishing.json").write_text(json.dumps(
        {"owner": "simulate", "files": ["a.csv", "d.csv"], "remove": ["b.csv", "c.csv"]}))
    with staged_output(target, owner="design") as stage:
        (stage / "design.json").write_text("{}")
    assert _user_files(target) == {"a.csv": b"new a", "d.csv": b"new d",
                                   "design.json": b"{}"}
    assert not dead.exists()


@pytest.fixture
def mount_point(tmp_path: Path):
    """A folder that is another filesystem (a tmpfs): what a USB stick or a bind mount is."""
    if os.geteuid() != 0 or not sys.platform.startswith("linux"):
        pytest.skip("mounting a tmpfs needs root on Linux")
    point = tmp_path / "stick"
    point.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(point)],
                         capture_output=True, text=True)
    if res.returncode:  # mount refused: no tmpfs in this sandbox
        pytest.skip(f"cannot mount a tmpfs here: {res.stderr.strip()}")
    try:
        yield point
    finally:
        subprocess.run(["umount", "-l", str(point)], check=False)


def test_output_onto_another_filesystem_is_published_whole(mount_point: Path,
                                                           tmp_path: Path) -> None:
    assert os.stat(mount_point).st_dev != os.stat(tmp_path).st_dev
    (mount_point / "keep.txt").write_text("mine")
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--duration", "1",
                              "--no-figures", "--out", str(mount_point)])
    assert res.exit_code == 0, res.output
    files = _user_files(mount_point)
    assert files["keep.txt"] == b"mine"
    assert files["closed-loop.csv"].startswith(b"time_s,")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["stick"]  # nothing beside it
    assert [p.name for p in (mount_point / META_DIR).iterdir()] == ["written-simulate.json"]
