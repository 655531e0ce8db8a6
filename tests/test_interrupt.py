"""Output folders survive interruptions: SIGTERM is handled like Ctrl-C (the staging folder is
removed, exit 143 with a line), and after SIGKILL, which nothing can handle, the next run removes
the dead process's staging folder. The target folder is never left half-written.

The CLI tests run real processes and signal them while their staging folder exists: ``simulate``
(the folder lives while the figures are drawn, about a second) and ``workshop`` (it lives for
the whole run; the signal goes when the third of nine stages starts).
"""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ev3drive.errors import ParameterError
from ev3drive.io.output import META_DIR, check_out_dir, staged_output, stale_staging

_OLD = {"keep.txt": "not ours", "closed-loop.csv": "an older run", "results.json": "{}"}


def _populate(target: Path) -> dict[str, bytes]:
    target.mkdir(parents=True)
    for name, text in _OLD.items():
        (target / name).write_text(text)
    return {name: text.encode() for name, text in _OLD.items()}


def _contents(folder: Path) -> dict[str, bytes]:
    """The user-visible files (ev3drive's own folder, manifests and staging, left out)."""
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.name != META_DIR}


def _staging(target: Path) -> list[Path]:
    """Staging folders: beside a new target, inside an existing one."""
    return sorted([*target.parent.glob(".ev3drive-staging-*"),
                   *(target / META_DIR).glob("staging-*")])


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()  # reaped: the pid names no process now
    return p.pid


# -- check_out_dir ----------------------------------------------------------------------------

@pytest.mark.parametrize(("value", "reason"), [
    ("", "is empty"),
    ("   ", "is empty"),
    ("afile", "is an existing file, not a folder"),
    ("afile/sub", "afile is a file, not a folder"),
    ("/proc/x", "cannot write in /proc"),
])
def test_check_out_dir_refuses_and_creates_nothing(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   value: str, reason: str) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ParameterError) as exc:
        check_out_dir("--out", value)
    assert str(exc.value).startswith(f"--out = {value!r}: ") and reason in str(exc.value)
    assert [p.name for p in tmp_path.iterdir()] == ["afile"]


def test_check_out_dir_accepts_new_and_existing_folders(tmp_path: Path) -> None:
    assert check_out_dir("--out", tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert check_out_dir("--out", str(tmp_path)) == tmp_path
    assert list(tmp_path.iterdir()) == []  # the write probe left nothing


# -- staged_output ----------------------------------------------------------------------------

def test_stale_staging_of_dead_and_zombie_processes_is_removed(tmp_path: Path) -> None:
    target = tmp_path / "out"
    target.mkdir()
    meta = target / META_DIR
    meta.mkdir()
    live_proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    zombie_proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        zombie_proc.kill()  # not waited for: a zombie until reaped, and it will never clean up
        for _ in range(500):
            st = Path(f"/proc/{zombie_proc.pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            if st == "Z":
                break
            time.sleep(0.01)
        dead = tmp_path / f".ev3drive-staging-{_dead_pid()}-0a1b"  # beside: a new target's
        inside = meta / f"staging-{_dead_pid()}-0a1b"  # inside: an existing target's
        live = meta / f"staging-{live_proc.pid}-0a1b"
        zombie = meta / f"staging-{zombie_proc.pid}-0a1b"
        for d in (dead, inside, live, zombie):
            d.mkdir()
            (d / "big.csv").write_text("x" * 1000)
        assert stale_staging(target) == sorted([dead, inside, zombie])
        with staged_output(target) as stage:
            (stage / "new.txt").write_text("new")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
        assert _staging(target) == [live]
        assert _contents(target) == {"new.txt": b"new"}
    finally:
        live_proc.kill()
        live_proc.wait()
        zombie_proc.wait()


def test_failed_block_removes_staging_and_the_parents_it_created(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="half way"), \
            staged_output(tmp_path / "a" / "b" / "out") as stage:
        (stage / "part.csv").write_text("1,2")
        raise RuntimeError("half way")
    assert list(tmp_path.iterdir()) == []


def test_new_target_is_one_rename_with_the_usual_mode(tmp_path: Path) -> None:
    umask = os.umask(0o022)
    os.umask(umask)
    with staged_output(tmp_path / "out") as stage:
        (stage / "sub").mkdir()
        (stage / "sub" / "x.txt").write_text("x")
    assert (tmp_path / "out" / "sub" / "x.txt").read_text() == "x"
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o777 & ~umask
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_existing_target_keeps_files_it_does_not_rewrite(tmp_path: Path) -> None:
    target = tmp_path / "out"
    _populate(target)
    with staged_output(target) as stage:
        (stage / "closed-loop.csv").write_text("new run")
    assert _contents(target) == {**{k: v.encode() for k, v in _OLD.items()},
                                 "closed-loop.csv": b"new run"}
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


# -- the CLI, interrupted -----------------------------------------------------------------------

def _env() -> dict[str, str]:
    return {**os.environ, "MPLBACKEND": "Agg"}


def _cli(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "ev3drive", *args], env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _close_pipes(proc: subprocess.Popen[str]) -> None:
    """Close the pipes of a finished process (warnings are errors: an open one is a leak)."""
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


def _wait_for_staging(proc: subprocess.Popen[str], target: Path) -> None:
    deadline = time.monotonic() + 300
    while not _staging(target):
        assert proc.poll() is None, f"finished before staging: {proc.communicate()}"
        assert time.monotonic() < deadline
        time.sleep(0.002)


_SIMULATE = ("simulate", "--mode", "closed-loop", "--duration", "10")
_INTERRUPTED = "error: interrupted by SIGTERM; unfinished output was discarded"


def test_sigterm_during_simulate_removes_the_staging_and_exits_143(tmp_path: Path) -> None:
    target = tmp_path / "out"
    before = _populate(target)
    proc = _cli(*_SIMULATE, "--out", str(target))
    _wait_for_staging(proc, target)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143, stderr
    assert stderr.splitlines()[-1] == _INTERRUPTED and stdout == ""
    assert _contents(target) == before and _staging(target) == []


def test_sigkill_during_simulate_leaves_the_target_and_the_next_run_cleans_up(
        tmp_path: Path) -> None:
    target = tmp_path / "out"
    before = _populate(target)
    proc = _cli(*_SIMULATE, "--out", str(target))
    _wait_for_staging(proc, target)
    proc.kill()
    proc.wait(timeout=60)
    _close_pipes(proc)
    assert proc.returncode == -signal.SIGKILL
    assert _contents(target) == before
    (left,) = _staging(target)  # SIGKILL cannot be handled: the staging folder stays...
    # the next run: a short one without figures (the cleanup is staged_output's, not the
    # length's)
    rerun = subprocess.run([sys.executable, "-m", "ev3drive", "simulate", "--mode",
                            "closed-loop", "--duration", "1", "--no-figures", "--out",
                            str(target)], env=_env(), capture_output=True, text=True,
                           timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert not left.exists() and _staging(target) == []  # ...until the next run
    assert _contents(target)["keep.txt"] == b"not ours"
    assert _contents(target)["closed-loop.csv"].startswith(b"time_s,")


def _workshop_until_third_stage(target: Path) -> tuple[subprocess.Popen[str], list[str]]:
    proc = _cli("workshop", "--robots", "0", "--no-svg", "--out", str(target))
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:  # stderr is a pipe: one line per stage, as it starts
        seen.append(line.rstrip("\n"))
        if seen[-1] == "[3/9] sweep":
            break
    assert _staging(target), seen
    return proc, seen


def test_sigterm_during_workshop_leaves_the_target_untouched(tmp_path: Path) -> None:
    target = tmp_path / "out"
    before = _populate(target)
    proc, seen = _workshop_until_third_stage(target)
    assert seen == ["[1/9] scenarios", "[2/9] identification", "[3/9] sweep"]
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=300)
    # read the rest through the same buffered file the stage lines came from
    stderr, stdout = proc.stderr.read(), proc.stdout.read()  # type: ignore[union-attr]
    _close_pipes(proc)
    assert proc.returncode == 143, stderr
    assert stderr.splitlines() == [_INTERRUPTED] and stdout == ""
    assert _contents(target) == before and _staging(target) == []


def test_sigkill_during_workshop_and_the_next_run_is_clean(tmp_path: Path) -> None:
    target = tmp_path / "out"
    before = _populate(target)
    proc, _ = _workshop_until_third_stage(target)
    proc.kill()
    proc.wait(timeout=60)
    _close_pipes(proc)
    assert proc.returncode == -signal.SIGKILL
    assert _contents(target) == before
    assert len(_staging(target)) == 1
    # the next run into this folder (a short one: the cleanup is staged_output's, shared by
    # every command) removes the dead workshop's staging folder
    rerun = subprocess.run([sys.executable, "-m", "ev3drive", "simulate", "--duration", "1",
                            "--no-figures", "--out", str(target)], env=_env(),
                           capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert _staging(target) == []
    assert {k: v for k, v in _contents(target).items() if k in before} == before
