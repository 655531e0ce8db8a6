"""Every file a user gives is opened by one reader: regular files only, bounded, in their words.

A named pipe would block a reader forever and ``/dev/zero`` would fill the memory; both are
refused at once, naming the option and the path, as are folders and files over their kind's
limit (``EV3DRIVE_MAX_FILE_MB`` lifts it).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli import app
from ev3drive.errors import ParameterError
from ev3drive.io.files import LIMITS_BYTES, MAX_FILE_ENV, read_user_bytes, read_user_text

runner = CliRunner()


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    if not hasattr(os, "mkfifo"):
        pytest.skip("no named pipes on this platform")
    path = tmp_path / "pipe.toml"
    os.mkfifo(path)
    return path


def test_a_named_pipe_is_refused_at_once(fifo: Path) -> None:
    with pytest.raises(ParameterError) as exc:
        read_user_bytes(fifo, option="--params", kind="parameter file")
    assert str(exc.value) == (f"--params = {str(fifo)!r}: is a named pipe (FIFO), not a "
                              "regular file: save the data to a file first")


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
def test_a_device_is_refused_without_reading_it() -> None:
    with pytest.raises(ParameterError, match=r"^--log = '/dev/zero': is a device, not a "
                                             r"regular file$"):
        read_user_bytes("/dev/zero", option="--log", kind="log")


def test_a_folder_and_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="is a folder, not a file$"):
        read_user_bytes(tmp_path, option="--ranges", kind="ranges file")
    with pytest.raises(ParameterError, match="no such file$"):
        read_user_bytes(tmp_path / "none.json", option="--ranges", kind="ranges file")


def test_the_size_limit_and_the_variable_that_lifts_it(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (LIMITS_BYTES["ranges file"] + 1))
    with pytest.raises(ParameterError) as exc:
        read_user_bytes(big, option="--ranges", kind="ranges file")
    assert str(exc.value) == (f"--ranges = {str(big)!r}: is {LIMITS_BYTES['ranges file'] + 1:,} "
                              f"bytes; a ranges file is read up to "
                              f"{LIMITS_BYTES['ranges file']:,} bytes; give --max-file-mb with "
                              f"a larger size in MB (or set {MAX_FILE_ENV}) to read it")
    monkeypatch.setenv(MAX_FILE_ENV, "32")
    assert len(read_user_bytes(big, option="--ranges", kind="ranges file")) == big.stat().st_size
    monkeypatch.setenv(MAX_FILE_ENV, "0.5")
    with pytest.raises(ParameterError) as exc:
        read_user_bytes(big, option="--ranges", kind="ranges file")
    assert str(exc.value).endswith(f"over the {1 << 19:,} bytes {MAX_FILE_ENV}=0.5 allows; give "
                                   f"a larger --max-file-mb (or raise {MAX_FILE_ENV}) to read it")
    for bad in ("lots", "0", "-3", "nan", "1e300"):
        monkeypatch.setenv(MAX_FILE_ENV, bad)
        with pytest.raises(ParameterError) as exc:
            read_user_bytes(big, option="--ranges", kind="ranges file")
        assert str(exc.value) == (f"{MAX_FILE_ENV} = {bad!r}: must be a size in MB, > 0 and at "
                                  "most 1.04858e+06 (or unset it)")


def test_text_that_is_not_utf8_names_the_line(tmp_path: Path) -> None:
    f = tmp_path / "latin1.json"
    f.write_bytes(b'{"a": 1,\n"b": "r\xe9"}')
    with pytest.raises(ParameterError, match=r"is not UTF-8 text \(byte 0xE9 on line 2\)"):
        read_user_text(f, option="--design", kind="design file")


@pytest.mark.parametrize(("command", "option"), [("simulate", "--params"),
                                               ("design", "--ranges")])
def test_the_commands_refuse_a_named_pipe_naming_the_option(fifo: Path, tmp_path: Path,
                                                            command: str, option: str) -> None:
    res = runner.invoke(app, [command, option, str(fifo), "--no-figures", "--out",
                              str(tmp_path / "d")])
    assert res.exit_code == 2
    assert res.stderr == (f"error: {option} = {str(fifo)!r}: is a named pipe (FIFO), not a "
                          "regular file: save the data to a file first\n")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("command", ["identify", "calibrate", "fidelity"])
def test_a_log_that_is_a_pipe_or_a_device_is_refused_at_once(fifo: Path, tmp_path: Path,
                                                             command: str) -> None:
    for path, why in ((str(fifo), "is a named pipe (FIFO), not a regular file: save the data "
                       "to a file first"), ("/dev/zero", "is a device, not a regular file")):
        if not Path(path).exists():
            continue
        res = runner.invoke(app, [command, "--log", path, "--out", str(tmp_path / "o")])
        assert res.exit_code == 2, res.output
        assert res.stderr == f"error: --log = {path!r}: {why}\n"
        assert not (tmp_path / "o").exists()


def test_a_log_over_its_limit_is_refused_unread(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "big.csv"
    log.write_text("time_s,command,angle\n" + "0.0,30,0\n" * 200_000)
    monkeypatch.setenv(MAX_FILE_ENV, "1")
    res = runner.invoke(app, ["identify", "--log", str(log), "--no-figures"])
    assert res.exit_code == 2
    size = log.stat().st_size
    assert res.stderr == (f"error: --log = {str(log)!r}: is {size:,} bytes, over the "
                          f"{1 << 20:,} bytes {MAX_FILE_ENV}=1 allows; give a larger "
                          f"--max-file-mb (or raise {MAX_FILE_ENV}) to read it\n")
    # the option wins over the variable, and the refusal says which set the limit
    res = runner.invoke(app, ["identify", "--log", str(log), "--no-figures",
                              "--max-file-mb", "0.5"])
    assert res.exit_code == 2
    assert res.stderr == (f"error: --log = {str(log)!r}: is {size:,} bytes, over the "
                          f"{1 << 19:,} bytes --max-file-mb 0.5 allows; give a larger "
                          "--max-file-mb to read it\n")
    monkeypatch.delenv(MAX_FILE_ENV)
    res = runner.invoke(app, ["identify", "--log", str(log), "--no-figures",
                              "--max-file-mb", "0"])
    assert res.exit_code == 2
    assert res.stderr == ("error: Invalid value for '--max-file-mb': '0' is not a size in MB, "
                          "> 0 and at most 1048576\n")


def test_max_file_mb_reads_a_file_over_the_default_limit(tmp_path: Path) -> None:
    big = tmp_path / "big.toml"
    big.write_bytes(b"# padding\n" * 110_000 + b"[lab]\nKc = 3\n")  # over the 1 MB of a .toml
    res = runner.invoke(app, ["simulate", "--params", str(big), "--max-file-mb", "2",
                              "--duration", "0.01", "--no-figures", "--out", str(tmp_path / "o"),
                              "--json"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["simulate", "--params", str(big), "--duration", "0.01",
                              "--no-figures", "--out", str(tmp_path / "p")])
    assert res.exit_code == 2  # the next run in the same process is back to the default
    assert "a parameter file is read up to 1,048,576 bytes" in res.stderr


def test_every_command_that_reads_a_user_file_takes_max_file_mb() -> None:
    import typer.main

    from ev3drive.apps.cli.app import COMMANDS

    group = typer.main.get_command(app)
    missing = []
    for name in COMMANDS:
        cmd = group.load(name)
        for sub, c in (getattr(cmd, "commands", None) or {name: cmd}).items():
            opts = {o for p in c.params for o in p.opts}
            reads = opts & {"--params", "--log", "--ranges", "--design", "--lab", "--from",
                            "--population", "--conditions", "--roster", "--compare", "--map",
                            "--timing"} or any(p.param_type_name == "argument" and
                                               p.name in ("file", "folder") for p in c.params)
            if reads and "--max-file-mb" not in opts:
                missing.append(f"{name} {sub}" if sub != name else name)
    assert missing == []


@pytest.mark.parametrize("cell", ["1_000", "\uff11\uff12", "0x10", "1e5e3", "--1"])
def test_a_log_cell_is_a_number_as_the_options_read_one(tmp_path: Path, cell: str) -> None:
    from ev3drive.ident.logs import read_log

    lines = ["time_s,command,angle"] + [f"{0.01 * k:.2f},30,{k}" for k in range(20)]
    lines[5] = f"0.04,30,{cell}"
    log = tmp_path / "log.csv"
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(ParameterError) as exc:
        read_log(log)
    assert str(exc.value) == f"log = 'log.csv:6': non-numeric cell in ['0.04', '30', {cell!r}]"


def test_verify_log_refuses_a_named_pipe_at_once(fifo: Path) -> None:
    # the probe for a program's log header must not open the pipe (it would block forever)
    res = runner.invoke(app, ["verify", "--log", str(fifo)])
    assert res.exit_code == 2
    assert res.stderr == (f"error: --log = {str(fifo)!r}: is a named pipe (FIFO), not a "
                          "regular file: save the data to a file first\n")


def test_a_long_read_reports_its_progress_and_reads_what_the_whole_file_holds(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import ev3drive.io.files as files

    log = tmp_path / "log.csv"
    text = "time_s,command,angle\r\n" + "".join(f"{0.01 * k:.2f},30,{k}\r\n"
                                                 for k in range(3000))
    log.write_text(text, newline="")
    monkeypatch.setattr(files, "PROGRESS_MIN_BYTES", 1000)
    monkeypatch.setattr(files, "_BLOCK", 4096)  # lines cut by the blocks, \r\n too
    calls: list[tuple[str, int, int]] = []
    files.set_read_progress(lambda *a: calls.append(a))
    try:
        lines = [ln for block in files.iter_user_lines(log, option="--log", kind="log")
                 for ln in block]
    finally:
        files.set_read_progress(None)
    assert lines == text.splitlines()
    size = log.stat().st_size
    assert calls[-1] == (str(log), size, size)
    assert [d for _, d, _ in calls] == sorted(d for _, d, _ in calls)
    assert len(calls) >= size // 4096


def test_the_progress_line_is_on_a_terminal_only(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    import ev3drive.io.files as files
    from ev3drive.apps.cli.app import read_progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty = Tty()
    monkeypatch.setattr("sys.stderr", tty)
    read_progress("big.csv", 3 << 20, 12 << 20)
    read_progress("big.csv", 12 << 20, 12 << 20)
    assert tty.getvalue() == "\rreading big.csv: 3 of 12 MB (25 %)\r\x1b[K"
    monkeypatch.undo()
    # through the command line, stderr a pipe: no progress, and never on stdout
    monkeypatch.setattr(files, "PROGRESS_MIN_BYTES", 100)
    log = tmp_path / "log.csv"
    log.write_text("time_s,command,angle\n" + "".join(f"{0.01 * k:.2f},{30 if k < 50 else 0},"
                                                      f"{k if k < 50 else 50}\n"
                                                      for k in range(100)))
    res = runner.invoke(app, ["identify", "--log", str(log), "--no-figures", "--out",
                              str(tmp_path / "o")])
    assert "reading" not in res.stderr and "reading" not in res.stdout


@pytest.mark.parametrize("name", ["ev3dev_step_m50.txt", "ev3dev_sine_1pi.txt"])
def test_a_log_read_in_small_blocks_is_the_log_read_whole(name: str,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    import numpy as np

    import ev3drive.ident.logs as logs
    import ev3drive.io.files as files

    path = Path(__file__).parent / "data" / "real_logs" / name
    whole = logs.read_log(path)
    monkeypatch.setattr(files, "_BLOCK", 333)  # lines cut by the blocks
    monkeypatch.setattr(logs, "_CHUNK_LINES", 7)
    small = logs.read_log(path)
    for field in ("time_s", "command_pct", "angle_deg"):
        np.testing.assert_array_equal(getattr(small, field), getattr(whole, field))
    assert (small.notes, small.parts, small.restarts) == (whole.notes, whole.parts,
                                                          whole.restarts)


def test_brick_passes_max_file_mb_on_to_the_command_it_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``brick identify`` and ``brick run`` start ``export`` and ``identify`` in this process,
    each of which starts from the default limit: the user's --max-file-mb goes on to them."""
    import typer

    from ev3drive.apps.cli.brick_cmd import _sub

    log = tmp_path / "ident.csv"
    log.write_text("time,command,angle\n" + "".join(f"{k * 0.01:.2f},30,{k}\n"
                                                    for k in range(20)))
    size = log.stat().st_size
    from ev3drive.io.files import set_max_file_mb

    try:
        with pytest.raises(typer.Exit) as exc:
            _sub(["identify", "--log", str(log), "--no-figures", "--out", str(tmp_path / "i")],
                 quiet=True, max_file_mb=0.0001)
    finally:
        set_max_file_mb(None)  # the limit a command sets holds in this process until the next
    assert exc.value.exit_code == 2
    assert capsys.readouterr().err == (
        f"error: --log = {str(log)!r}: is {size:,} bytes, over the {int(0.0001 * (1 << 20))} "
        "bytes --max-file-mb 0.0001 allows; give a larger --max-file-mb to read it\n")
