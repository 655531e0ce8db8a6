"""One CLI convention for every command: exit codes, one-line errors, streams, options.

* Bad input exits 2 exactly with one ``error:`` line on stderr naming the option and the value,
  and writes nothing (each case runs in an empty folder that must stay empty).
* An unexpected exception exits 3 with one line and a pointer to ``--debug``, which prints the
  trace; Ctrl-C exits 130 with a line.
* Results on stdout, notes and progress on stderr; numbers accept fractions everywhere.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.params import FeedbackSpecs

runner = CliRunner()

# (command line, the option's name as the message gives it, the value as the user typed it)
BAD_OPTIONS: list[tuple[list[str], str, str]] = [
    # simulate
    (["simulate", "--freq", "10^400"], "--freq", "10^400"),
    (["simulate", "--SqWaveFreq", "1e400"], "--SqWaveFreq", "1e400"),
    (["simulate", "--kc", "abc"], "--kc", "abc"),
    (["simulate", "--ts", "1/0"], "--ts", "1/0"),
    (["simulate", "--duration", "nan"], "--duration", "nan"),
    (["simulate", "--substeps", "2.5"], "--substeps", "2.5"),
    (["simulate", "--delay", "2"], "--delay", "2"),
    # (9^9)^9, MATLAB's left-to-right power, is 1.97e77 V: refused as implausible, by value
    (["simulate", "--battery-v", "9^9^9"], "--battery-v", "1.9662705047555292e+77"),
    (["simulate", "--mass", "heavy"], "--mass-kg", "heavy"),  # the alias names the long form
    (["simulate", "--sw5", "up", "--no-disturbance"], "--sw5", "--no-disturbance"),
    (["simulate", "--sw5", "down", "--disturbance"], "--sw5", "--disturbance"),
    (["simulate", "--ts", "1+" * 60 + "1"], "--ts", "'1+1+1+1+1+1+1+1+1+1+'... is 121 characters"),
    (["simulate", "--out", ""], "--out", "''"),
    (["simulate", "--out", "/proc/x"], "--out", "/proc/x"),
    (["simulate", "--out", "afile"], "--out", "afile"),
    (["simulate", "--out", "afile/sub"], "--out", "afile/sub"),
    # identify
    (["identify", "--freq", "10^400"], "--freq", "10^400"),
    (["identify", "--Vm", "1/0"], "--Vm", "1/0"),
    (["identify", "--battery", "1e999"], "--battery-v", "1e999"),
    (["identify", "--mass-kg", "x"], "--mass-kg", "x"),
    (["identify", "--duration", "10^400"], "--duration", "10^400"),
    (["identify", "--sweep", "--sweep-vm", "10,1e400"], "--sweep-vm", "1e400"),
    (["identify", "--sweep", "--sweep-freq", "1/6,x"], "--sweep-freq", "x"),
    (["identify", "--out", ""], "--out", "''"),
    # design
    (["design", "--freq", "10^400"], "--freq", "10^400"),
    (["design", "--delay", "11"], "--delay", "11"),
    (["design", "--delay", "1/2"], "--delay", "1/2"),
    (["design", "--km-range", "1e400", "7"], "--km-range", "1e400"),
    (["design", "--Kc", "1/0"], "--Kc", "1/0"),
    (["design", "--out", "afile"], "--out", "afile"),
    # analyze
    (["analyze", "open-loop", "--kc", "x"], "--kc", "x"),
    (["analyze", "closed-loop", "--Ts", "10^400"], "--Ts", "10^400"),
    (["analyze", "open-loop", "--out", ""], "--out", "''"),
    # verify
    (["verify", "--robots", "-5"], "--robots", "-5"),
    (["verify", "--robots", "10^6"], "--robots", "10^6"),
    (["verify", "--seed", "-1"], "--seed", "-1"),
    (["verify", "--delay", "2"], "--delay", "2"),
    (["verify", "--num", "1 x", "--den", "1"], "--num", "x"),
    (["verify", "--kc", "10^400"], "--kc", "10^400"),
    (["verify", "--out", "/proc/x"], "--out", "/proc/x"),
    # workshop
    (["workshop", "--robots", "-5"], "--robots", "-5"),
    (["workshop", "--seed", "1/2"], "--seed", "1/2"),
    (["workshop", "--out", ""], "--out", "''"),
    (["workshop", "--out", "afile"], "--out", "afile"),
    # export
    (["export", "--target", "c", "--Ts", "10^400"], "--Ts", "10^400"),
    (["export", "--target", "c", "--delay", "2"], "--delay", "2"),
    (["export", "--target", "c", "--num", "1 1e400", "--den", "1"], "--num", "1e400"),
    (["export", "--target", "c", "--out", ""], "--out", "''"),
    # studio
    (["studio", "--port", "70000"], "--port", "70000"),
    (["studio", "--port", "x"], "--port", "x"),
]


@pytest.mark.parametrize(("args", "option", "value"), BAD_OPTIONS,
                         ids=[" ".join(a) for a, _, _ in BAD_OPTIONS])
def test_bad_option_exits_2_with_one_line_and_writes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], option: str,
        value: str) -> None:
    monkeypatch.chdir(tmp_path)  # default outputs (out/, out/identify, ...) would land here
    (tmp_path / "afile").write_text("keep")
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert option in lines[0] and value in lines[0], lines[0]
    assert res.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # no output, no staging
    assert (tmp_path / "afile").read_text() == "keep"


def test_unknown_option_is_one_line_naming_it_and_the_help() -> None:
    res = runner.invoke(app, ["simulate", "--bogus"])
    assert res.exit_code == 2
    assert res.stderr.startswith("error: No such option: --bogus")
    assert res.stderr.rstrip().endswith("(see 'ev3drive simulate --help')")
    assert len(res.stderr.splitlines()) == 1


# -- unexpected exceptions, --debug, interruptions ----------------------------------------------

def _boom(*_a: object, **_k: object) -> None:
    raise RuntimeError("engine [bold]exploded[/]\non two lines")


def test_unexpected_exception_exits_3_with_one_line(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("ev3drive.apps.cli.sim_cmd.simulate", _boom)
    res = runner.invoke(app, ["simulate", "--out", str(tmp_path / "o")])
    assert res.exit_code == 3
    assert res.stderr == ("error: unexpected RuntimeError: engine [bold]exploded[/] on two "
                          "lines (run with --debug for the trace)\n")
    assert res.stdout == "" and not (tmp_path / "o").exists()


@pytest.mark.parametrize("how", ["flag", "env"])
def test_debug_prints_the_trace(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                how: str) -> None:
    monkeypatch.setattr("ev3drive.apps.cli.sim_cmd.simulate", _boom)
    args = ["--debug", "simulate"] if how == "flag" else ["simulate"]
    env = {"EV3DRIVE_DEBUG": "1"} if how == "env" else {"EV3DRIVE_DEBUG": ""}
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "o")], env=env)
    assert res.exit_code == 3
    assert res.stderr.startswith("Traceback (most recent call last):")
    assert 'in _boom\n    raise RuntimeError("engine [bold]exploded[/]\\non two lines")' \
        in res.stderr
    assert res.stderr.splitlines()[-1] == ("error: unexpected RuntimeError: engine "
                                           "[bold]exploded[/] on two lines")


def test_ev3drive_error_keeps_its_brackets(monkeypatch: pytest.MonkeyPatch,
                                           tmp_path: Path) -> None:
    def refuse(*_a: object, **_k: object) -> None:
        raise Ev3DriveError("Robot_model_param.m:7: [numCOLd,denCOLd] = tfdata(COL) [bold]")

    monkeypatch.setattr("ev3drive.apps.cli.sim_cmd.simulate", refuse)
    res = runner.invoke(app, ["simulate", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.stderr == "error: Robot_model_param.m:7: [numCOLd,denCOLd] = tfdata(COL) [bold]\n"


def test_notes_keep_their_brackets(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from ev3drive.lab import resolution

    real = resolution.build_config

    def with_note(*a: object, **k: object):
        config, _ = real(*a, **k)
        return config, ("p.m:3: skipped [numCOLd,denCOLd] = tfdata(COL, 'v');",)

    monkeypatch.setattr("ev3drive.lab.resolution.build_config", with_note)
    res = runner.invoke(app, ["simulate", "--duration", "0.5", "--no-figures", "--out",
                              str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert res.stderr == "p.m:3: skipped [numCOLd,denCOLd] = tfdata(COL, 'v');\n"


def test_keyboard_interrupt_exits_130_and_removes_the_staging(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def interrupted(*_a: object, **_k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("ev3drive.plots.sim.write_scopes", interrupted)
    res = runner.invoke(app, ["simulate", "--duration", "0.5", "--out", str(tmp_path / "o")])
    assert res.exit_code == 130
    assert res.stderr == "error: interrupted; unfinished output was discarded\n"
    assert list(tmp_path.iterdir()) == []  # neither the target nor its staging folder


def test_spec_failure_still_exits_1(tmp_path: Path) -> None:
    # exit 1 is a verdict (a spec failed), not an error: no "error:" line
    res = runner.invoke(app, ["verify", "--kc", "200"])
    assert res.exit_code == 1, res.output
    assert "FAIL" in res.stdout and "error" not in res.stderr


def test_version() -> None:
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    # the installed package's version, which its build read from ev3drive.__version__
    assert res.stdout == f"ev3drive {importlib.metadata.version('ev3drive')}\n"


# -- streams: results on stdout, progress and notes on stderr -----------------------------------

def test_simulate_summary_names_both_command_signals(tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", "--kc", "12", "--duration",
                              "2", "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert res.stderr == ""
    lines = res.stdout.splitlines()
    # first what was used and where it came from, then the run
    assert lines[:4] == ["robot: built-in (built-in default)",
                         "model: built-in, Km0 = 6.95, Tm0 = 0.095 s, box Km 6.5-7.5, Tm "
                         "0.08-0.12 s (built-in default: the handout's box)",
                         "controller: Kc = 12 (--kc)",
                         "conditions: Ts = 5 ms, ThDotRef = 210 deg/s, SqWaveFreq = 0.1667 Hz "
                         "(built-in default)"]
    lines = lines[4:]
    assert lines[0] == "closed-loop run of 2 s (400 samples at Ts = 5 ms)"
    # the controller asks for more than the motor can get; the CSV's command column is clipped
    assert lines[2] == ("  peak controller output (before rounding and the +/-100 % clamp): "
                        "left 104.4 %, right 93.6 %")
    assert lines[3] == "  peak applied command (the CSV's command column): left 100 %, right 94 %"
    header = (out / "closed-loop.csv").read_text().splitlines()[0].split(",")
    assert {"controller_left_pct", "command_left_pct"} <= set(header)


@pytest.mark.parametrize(("args", "needle"), [
    (["identify", "--km", "7", "--tm", "0.1"], "By hand: Km = 7 deg/(s %), Tm = 0.1 s"),
    (["design", "--no-figures"], "Feasible Kc interval"),
    (["analyze", "open-loop", "--no-figures"], "Open-loop control (handout 3.1)"),
    (["verify"], "closed-loop on the detailed robot"),
    # (the on-brick timing note is a note: off here, tested in test_export_timing_check)
    (["export", "--target", "pybricks", "--no-timing-check"],
     "pybricks: proportional feedback P = Kc"),
])
def test_results_go_to_stdout_and_nothing_to_stderr(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, args: list[str], needle: str) -> None:
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, [*args, "--out", "o"], terminal_width=200)
    assert res.exit_code == 0, res.output
    assert needle in res.stdout
    assert res.stderr == ""


def test_progress_is_one_line_per_stage_when_stderr_is_not_a_terminal(tmp_path: Path) -> None:
    res = runner.invoke(app, ["identify", "--sweep", "--sweep-vm", "30,40", "--sweep-freq",
                              "1/6", "--out", str(tmp_path / "s")])
    assert res.exit_code == 0, res.output
    assert res.stderr == ("[0/2] simulated 2 runs of 12 s\n[1/2] fitted Vm=30 %, f=0.167 Hz\n"
                          "[2/2] fitted Vm=40 %, f=0.167 Hz\n")
    assert "Km against Vm" in res.stdout
    res = runner.invoke(app, ["verify", "--robots", "1", "--json"])
    assert res.exit_code == 0, res.output
    assert res.stderr == "checking 8 robots...\n"
    assert json.loads(res.stdout)["robustness"]["robots"] == 8


def test_design_redirected_to_a_file_holds_the_table(tmp_path: Path) -> None:
    table = tmp_path / "d.txt"
    with table.open("w") as fh:
        res = subprocess.run([sys.executable, "-m", "ev3drive", "design", "--no-figures",
                              "--out", str(tmp_path / "d")], stdout=fh, stderr=subprocess.PIPE,
                             text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    text = table.read_text()
    assert "Feasible Kc interval (%/deg)" in text and "recommended Kc = 3.362" in text
    # the controller line keeps its brackets (rich markup would have eaten "[k]")
    assert "P controller: u[k] = Kc e[k]" in text


# -- options: fractions everywhere, one name per quantity, stated bounds -----------------------

@pytest.mark.parametrize(("args", "path", "expected"), [
    (["simulate", "--mode", "closed-loop", "--kc", "7/2", "--duration", "1/2", "--no-figures"],
     ("config", "lab", "kc"), 3.5),
    (["simulate", "--mode", "closed-loop", "--thdot-ref", "420/2", "--duration", "1/2",
      "--no-figures"],
     ("config", "lab", "thdot_ref_deg_s"), 210.0),
    (["identify", "--Vm", "61/2", "--km", "7", "--tm", "1/10"], ("source", "config", "lab",
                                                                 "vm_pct"), 30.5),
    (["design", "--freq", "1/6", "--no-figures"], ("interval", "specs", "sq_wave_freq_hz"),
     1 / 6),
    (["design", "--km-range", "13/2", "15/2", "--no-figures"], ("interval", "ranges",
                                                                "km_max"), 7.5),
    (["design", "--speed", "2*105", "--no-figures"], ("interval", "specs", "speed_deg_s"),
     210.0),
    (["analyze", "closed-loop", "--Kc", "7/2", "--no-figures"], ("nominal", "kc"), 3.5),
    (["verify", "--kc", "7/2"], ("controller_left", "num"), [3.5]),
    (["export", "--target", "c", "--Ts", "1/100"], ("ts_s",), 0.01),
])
def test_fractions_are_accepted_by_every_numeric_option(
        tmp_path: Path, args: list[str], path: tuple[str, ...], expected: object) -> None:
    res = runner.invoke(app, [*args, "--json", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    for key in path:
        doc = doc[key]
    assert doc == expected


def test_battery_and_mass_have_the_same_names_in_simulate_and_identify(tmp_path: Path) -> None:
    got = []
    for cmd, extra in (("simulate", ["--duration", "1/2", "--no-figures"]),
                       ("identify", ["--km", "7", "--tm", "0.1"])):
        for names in (("--battery-v", "--mass-kg"), ("--battery", "--mass")):
            res = runner.invoke(app, [cmd, *extra, names[0], "8.2", names[1], "1.1", "--json",
                                      "--out", str(tmp_path / f"{cmd}{names[0]}")])
            assert res.exit_code == 0, res.output
            doc = json.loads(res.stdout)
            cfg = doc["config"] if cmd == "simulate" else doc["source"]["config"]
            got.append((cfg["robot"]["battery"]["open_circuit_v"],
                        cfg["robot"]["body"]["mass_kg"]))
    assert got == [(8.2, 1.1)] * 4


@pytest.mark.parametrize("cmd", ["simulate", "identify", "verify", "workshop", "export"])
def test_allow_implausible_is_offered_by_every_command_with_physical_parameters(
        cmd: str) -> None:
    res = runner.invoke(app, [cmd, "--help"], terminal_width=200, env={"COLUMNS": "200"})
    assert res.exit_code == 0
    assert "--allow-implausible" in res.stdout


def test_design_delay_help_states_the_bound_the_library_enforces() -> None:
    res = runner.invoke(app, ["design", "--help"], terminal_width=200, env={"COLUMNS": "200"})
    text = " ".join(res.stdout.translate({ord(c): " " for c in "│╭╮╰╯─"}).split())
    assert "Controller computation delay, whole samples from 0 to 10." in text
    FeedbackSpecs(delay_samples=10)
    with pytest.raises(ParameterError, match="delay_samples = 11"):
        FeedbackSpecs(delay_samples=11)


@pytest.mark.parametrize(("cmd", "names"), [
    ("simulate", ("--vm", "--Vm", "--freq", "--SqWaveFreq", "--km", "--Km", "--tm", "--Tm",
                  "--kc", "--Kc", "--km0", "--Km0", "--tm0", "--Tm0", "--to", "--To",
                  "--thdot-ref", "--ThDotRef", "--ts", "--Ts", "--battery-v", "--mass-kg")),
    ("identify", ("--vm", "--Vm", "--freq", "--SqWaveFreq", "--km", "--Km", "--tm", "--Tm",
                  "--battery-v", "--mass-kg")),
    ("design", ("--km0", "--Km0", "--tm0", "--Tm0", "--to", "--To", "--kc", "--Kc", "--ts",
                "--Ts", "--thdot-ref", "--ThDotRef", "--freq", "--SqWaveFreq")),
    ("verify", ("--kc", "--Kc", "--km0", "--Km0", "--tm0", "--Tm0", "--to", "--To", "--ts",
                "--Ts")),
    ("export", ("--kc", "--Kc", "--km0", "--Km0", "--tm0", "--Tm0", "--to", "--To", "--ts",
                "--Ts", "--vm", "--Vm", "--freq", "--SqWaveFreq", "--thdot-ref",
                "--ThDotRef")),
])
def test_the_same_quantity_has_the_same_names(cmd: str, names: tuple[str, ...]) -> None:
    from typer.main import get_command

    command = get_command(app).commands[cmd]  # type: ignore[attr-defined]
    declared = {o for p in command.params for o in p.opts}
    assert set(names) <= declared, set(names) - declared


def test_closed_stdout_exits_141_without_a_trace(tmp_path: Path) -> None:
    # `ev3drive design | head -1`: the reader is gone before the table is printed
    proc = subprocess.Popen([sys.executable, "-m", "ev3drive", "design", "--no-figures",
                             "--out", str(tmp_path / "d")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()
    stderr = proc.stderr.read()
    proc.stderr.close()
    assert proc.wait(timeout=600) == 141
    assert stderr == ""
    assert (tmp_path / "d" / "design.json").exists()  # the results were written before


def test_a_missing_choice_is_one_line_listing_the_choices() -> None:
    res = runner.invoke(app, ["analyze"])
    assert res.exit_code == 2
    assert res.stderr == ("error: Missing argument 'which'. Choose from: open-loop, closed-loop "
                          "(see 'ev3drive analyze --help')\n")


# -- repeated options, encodings, failing output devices ----------------------------------------

@pytest.mark.parametrize(("args", "message"), [
    (["simulate", "--kc", "3", "--Kc", "5"], "--kc/--Kc given 2 times (3, 5): give it once"),
    (["simulate", "--kc=3", "--duration", "1", "--kc", "4"],
     "--kc/--Kc given 2 times (3, 4): give it once"),
    (["design", "--json", "--json"], "--json given 2 times (--json, --json): give it once"),
])
def test_a_single_valued_option_given_twice_is_refused(tmp_path: Path, args: list[str],
                                                       message: str) -> None:
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.stderr == f"error: {message}\n"
    assert not (tmp_path / "o").exists()


def test_an_option_after_the_end_of_options_is_not_counted() -> None:
    import typer.main

    from ev3drive.apps.cli.app import _repeats

    cmd = typer.main.get_command(app).load("simulate")
    assert _repeats(cmd, ["--kc", "3", "--", "--kc", "4"]) == []
    # a value that looks like an option is the value, not a second option
    assert _repeats(cmd, ["--out", "--kc", "--kc", "3"]) == []


def test_an_ascii_stream_gets_ascii_tables(tmp_path: Path) -> None:
    res = subprocess.run([sys.executable, "-m", "ev3drive", "design", "--no-figures", "--out",
                          str(tmp_path / "d")], capture_output=True,
                         env={**os.environ, "PYTHONIOENCODING": "ascii", "MPLBACKEND": "Agg"},
                         timeout=600)
    assert res.returncode == 0, res.stderr.decode(errors="replace")
    text = res.stdout.decode("ascii")  # raises if a byte is not ASCII
    assert "Feasible Kc interval" in text and "recommended Kc = 3.362" in text


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_output_device_is_one_line_and_exit_74(tmp_path: Path) -> None:
    with open("/dev/full", "w") as full:
        res = subprocess.run([sys.executable, "-m", "ev3drive", "design", "--no-figures",
                              "--out", str(tmp_path / "d")], stdout=full,
                             stderr=subprocess.PIPE, text=True, timeout=600,
                             env={**os.environ, "MPLBACKEND": "Agg"})
    assert res.returncode == 74
    assert res.stderr == "error: cannot write the output: No space left on device\n"
