"""A corpus of bad input files: each is refused with its exact message (the file, the line where
known, the key as written, the value), and via ``simulate --params BAD --out DIR`` with exit
code 2, that message, and no DIR (the file cases)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.apps.cli.common import build_config
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.ident.logs import read_log
from ev3drive.io.paramfile import load_param_file
from ev3drive.io.schema import ImplausibleValueError, SchemaError
from ev3drive.sim.config import SimConfig

runner = CliRunner()
ALLOW = "pass --allow-implausible (allow_implausible=True) to use it anyway"


def _one_line(text: str) -> str:
    return " ".join(text.split())


# --- motor logs: plain numbers and file lines -----------------------------------------------

def _log_lines() -> list[str]:
    lines = ["# logged on the brick", "time_s,command,angle", ""]
    lines += [f"{0.01 * k:.2f},{30 if (k // 10) % 2 == 0 else -30},{k}" for k in range(40)]
    return lines


@pytest.mark.parametrize(("line", "text", "message"), [
    (11, "0.06,-30,7", "time_s = 'log.csv:11: 0.06': repeated time stamp"),
    (13, "0.05,30,1", "time_s = 'log.csv:13: 0.05 after 0.08': time stamps go backwards "
                      "(not monotonic)"),
    (16, "0.12,nan,3", "log = 'log.csv:16': NaN or infinite value in ['0.12', 'nan', '3']"),
    (21, "0.17,30", "log = 'log.csv:21': has 2 cells, header 3"),
])
def test_log_errors_name_the_file_line_with_plain_numbers(tmp_path: Path, line: int, text: str,
                                                          message: str) -> None:
    lines = _log_lines()
    lines[line - 1] = text  # the comment and the blank line make file lines != data rows
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(ParameterError) as exc:
        read_log(tmp_path / "log.csv")
    assert str(exc.value) == message
    assert "np.float64" not in str(exc.value)


# --- parameter files ------------------------------------------------------------------------

#: (file name, content, exception type, message); ``{path}`` is the file's full path. The
#: messages name the file, the line where it is known, the key as the user wrote it and the
#: value, and say why.
CORPUS: list[tuple[str, bytes, type, str]] = [
    # encodings and binary data
    ("zip.toml", b"PK\x03\x04\x14\x00\x08\x00\x08\x00\xb7\x5e\x00\x00", ParameterError,
     "--params = '{path}': is not UTF-8 text: byte 0xB7 at line 1, column 11 is not UTF-8 "
     "(binary data, or Latin-1/Windows-1252 text?); save it as UTF-8"),
    ("utf16.toml", "[lab]\nKc = 3\n".encode("utf-16"), ParameterError,
     "--params = '{path}': is UTF-16 text (it starts with a UTF-16 byte-order mark); save it "
     "as UTF-8"),
    ("utf16le.json", '{"lab": {"Kc": 3}}'.encode("utf-16-le"), ParameterError,
     "--params = '{path}': contains NUL bytes (line 1): binary data or UTF-16/32 text, not a "
     "parameter file; save it as UTF-8 text"),
    ("latin1.m", "% r\xe9glage du moteur\nKc = 3;\n".encode("latin-1"), ParameterError,
     "--params = '{path}': is not UTF-8 text: byte 0xE9 at line 1, column 4 is not UTF-8 "
     "(binary data, or Latin-1/Windows-1252 text?); save it as UTF-8"),
    ("big.toml", b"# padding\n" * 110_000, ParameterError,
     "--params = '{path}': is 1,100,000 bytes; a parameter file is read up to 1,048,576 bytes; "
     "give --max-file-mb with a larger size in MB (or set EV3DRIVE_MAX_FILE_MB) to read it"),
    # overflow, depth and length
    ("pow.m", b"Ts = 0.005;\nKc = 10^400;\n", ParameterError,
     "pow.m:2 = 'Kc = 10^400': Kc cannot be evaluated: 10^400 overflows (beyond 1.8e+308)"),
    ("tower.m", b"Kc = 9^9^9;\n", ImplausibleValueError,  # (9^9)^9 in MATLAB: 1.97e77
     "tower.m:1: Kc = 1.9662705047555292e+77: implausible for the proportional gain Kc: "
     f"outside 0.01 to 1000 %/deg; {ALLOW}"),
    ("exp.m", b"Kc = exp(1000);\n", ParameterError,
     "exp.m:1 = 'Kc = exp(1000)': Kc cannot be evaluated: the result overflows (beyond "
     "1.8e+308) or is undefined"),
    ("sum.m", b"Kc = " + b"+".join([b"1"] * 200_000) + b";\n", ParameterError,
     "sum.m:1 = 'Kc = " + "1+" * 36 + "...': "  # the statement is cut at 77 characters
     "Kc cannot be evaluated: an expression of 399999 characters (at most 4000)"),
    ("arrays.toml", b"[lab]\nKc = " + b"[" * 5000 + b"]" * 5000 + b"\n", ParameterError,
     "arrays.toml:2 = '5000 levels': nested more than 16 levels deep; a parameter file is a "
     "few sections of settings"),
    ("tables.toml", b"[" + b".".join([b"t"] * 5000) + b"]\nx = 1\n", SchemaError,
     "tables.toml: nested more than 16 levels deep; a parameter file is a few sections of "
     "settings"),
    ("deep.json", b'{"lab": ' * 3000 + b"1" + b"}" * 3000, ParameterError,
     "deep.json:1 = '3000 levels': nested more than 16 levels deep; a parameter file is a few "
     "sections of settings"),
    # wrong shapes
    ("lab5.toml", b"lab = 5\n", SchemaError,
     "lab5.toml:1: lab = 5: must be a table of settings (a TOML table, a JSON object)"),
    ("robot.json", b'{"robot": "x"}', SchemaError,
     "robot.json: robot = 'x': must be a table of settings (a TOML table, a JSON object)"),
    ("sim.json", b'{"sim": [1]}', SchemaError,
     "sim.json: sim = [1]: must be a table of settings (a TOML table, a JSON object)"),
    ("pushes.toml", b'[sim]\ndisturbance = true\n[robot.disturbance]\npushes = "x"\n',
     SchemaError, "pushes.toml:4: robot.disturbance.pushes = 'x': must be a list"),
    ("push.toml", b"[[robot.disturbance.pushes]]\nstart_s = 1.0\nleft_n_m = -0.05\n",
     SchemaError, "push.toml:1: robot.disturbance.pushes[0].duration_s: is missing (a push "
     "needs start_s and duration_s)"),
    ("ctrl.toml", b'[sim]\nmode = "open-loop"\n[controllers.left]\nnum = [1.0, -0.5]\n',
     SchemaError, "ctrl.toml:3: controllers.left.den: is missing (a controller needs num and "
     "den)"),
    # wrong types: refused, never coerced
    ("ts.toml", b'[lab]\nTs = "0.005"\n', SchemaError,
     "ts.toml:2: lab.Ts = '0.005': must be a number, not text (write it without quotes)"),
    ("dur.toml", b'[sim]\nduration_s = "10"\n', SchemaError,
     "dur.toml:2: sim.duration_s = '10': must be a number, not text (write it without "
     "quotes)"),
    ("kc_true.toml", b"[lab]\nKc = true\n", SchemaError,
     "kc_true.toml:2: lab.Kc = True: must be a number, not true/false"),
    ("kc_text.json", b'{"lab": {"Kc": "3.5"}}', SchemaError,
     "kc_text.json: lab.Kc = '3.5': must be a number, not text (write it without quotes)"),
    ("dist.toml", b'[sim]\nmode = "closed-loop"\ndisturbance = "yes"\n', SchemaError,
     "dist.toml:3: sim.disturbance = 'yes': must be true or false"),
    ("kc_m.m", b"Kc = true;\n", ParameterError,
     "kc_m.m:1 = 'Kc = true': Kc must be a number, not a logical (true/false)"),
    # implausible physical values, with the range, the unit and the likely mix-up
    ("long.toml", b"[sim]\nduration_s = 1e12\n", ImplausibleValueError,
     "long.toml:2: sim.duration_s = 1000000000000.0: implausible for the run length: outside "
     f"0.005 to 600 s; {ALLOW}"),
    ("battery.toml", b"[robot.battery]\n\nopen_circuit_v = 7400\n", ImplausibleValueError,
     "battery.toml:3: robot.battery.open_circuit_v = 7400: implausible for the battery's "
     "open-circuit voltage: outside 5 to 10 V; likely mix-up: millivolts rather than volts "
     f"(that would be 7.4 V); {ALLOW}"),
    ("mass.json", b'{"robot": {"body": {"mass_kg": 900}}}', ImplausibleValueError,
     "mass.json: robot.body.mass_kg = 900: implausible for the robot's mass: outside 0.2 to 5 "
     f"kg; likely mix-up: grams rather than kilograms (that would be 0.9 kg); {ALLOW}"),
    ("ke.m", b"Ke = 0.487;   % back-EMF constant, V s/rad\nTm = 0.095;\nKm = Ke;\n",
     ImplausibleValueError,
     "ke.m:3: Km = 0.487: implausible for the motor gain Km of G(s) = Km/(s(Tm s+1)): outside "
     "1 to 100 deg/(s %); likely mix-up: Km = Ke copies Ke (line 1), which looks like a "
     "back-EMF or torque constant (V s/rad, N m/A), not the gain of G(s) = Km/(s(Tm s+1)) in "
     f"deg/(s %); {ALLOW}"),
    ("tm_ms.toml", b"[lab]\nTm = 95\n", ImplausibleValueError,
     "tm_ms.toml:2: lab.Tm = 95: implausible for the time constant Tm of G(s): outside 0.001 "
     f"to 10 s; likely mix-up: milliseconds rather than seconds (that would be 0.095 s); {ALLOW}"),
    # unknown entries, named as written
    ("kp.toml", b"[lab]\nKc = 4\nKp = 3\n", SchemaError,
     "kp.toml:3: lab.Kp = 3: unknown lab parameter (known: Ts, SqWaveFreq, Vm, Km, Tm, Km0, "
     "Tm0, To, ThDotRef, Kc, or their field names such as km)"),
    ("section.json", b'{"labs": {"Kc": 4}}', SchemaError,
     "section.json: labs = {'Kc': 4}: unknown section (known: sim, lab, robot, signals, "
     "controllers, versions, provenance, report)"),
    ("loop.m", b"Ts = 0.005;\nfor k = 1:3\n  Kc = 2*k;\nend\n", ParameterError,
     "loop.m:3 = 'Kc': the run needs Kc: Kc is assigned only inside the for loop at lines 2-4, "
     "which ev3drive does not run; assign it outside the block"),
    ("hard.toml", b"[lab]\nTm = -0.1\n", SchemaError, "hard.toml:2: lab.Tm = -0.1: must be > 0 s"),
]


@pytest.mark.parametrize(("name", "content", "kind", "message"), CORPUS,
                         ids=[c[0] for c in CORPUS])
def test_bad_file_is_refused_with_its_exact_message(tmp_path: Path, name: str, content: bytes,
                                                    kind: type, message: str) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(Ev3DriveError) as exc:
        SimConfig.from_dict(load_param_file(path).data)
    assert type(exc.value) is kind
    assert str(exc.value) == message.replace("{path}", str(path))


@pytest.mark.parametrize(("name", "content", "kind", "message"), CORPUS,
                         ids=[c[0] for c in CORPUS])
def test_bad_file_via_the_cli_exits_2_and_writes_nothing(tmp_path: Path, name: str,
                                                          content: bytes, kind: type,
                                                          message: str) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    out = tmp_path / "DIR"
    res = runner.invoke(app, ["simulate", "--params", str(path), "--out", str(out)],
                        env={"COLUMNS": "500"})
    assert res.exit_code == 2, res.output
    want = message.replace("{path}", str(path))
    assert _one_line(res.output) == _one_line(f"error: {want}")
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no staging folder either


# --- command-line overrides: named by the option the user typed ------------------------------

@pytest.mark.parametrize(("args", "message"), [
    (["--tm", "-0.1"], "--tm/--Tm = -0.1: must be > 0 s"),
    (["--Vm", "0"], "--vm/--Vm = 0.0: must be > 0 %"),
    (["--kc", "0"], "--kc/--Kc = 0.0: must be > 0 %/deg"),
    (["--substeps", "0"], "Invalid value for '--substeps': '0' is below the minimum 1"),
    (["--duration", "10.001"], "--duration = 10.001: must be a whole number (>= 1) of Ts = "
                               "0.005 s"),
    (["--freq", "10^400"], "Invalid value for '--freq' / '--SqWaveFreq': '10^400' is not a "
                           "number (10^400 overflows (beyond 1.8e+308))"),
    (["--tm", "1e308"], "--tm/--Tm = 1e+308: implausible for the time constant Tm of G(s): "
                        f"outside 0.001 to 10 s; {ALLOW}"),
    (["--ts", "4", "--duration", "8"], "--ts/--Ts = 4.0: implausible for the sample period Ts: "
     "outside 0.001 to 0.1 s; likely mix-up: milliseconds rather than seconds (that would be "
     f"0.004 s); {ALLOW}"),
    (["--mass-kg", "900"], "--mass-kg = 900.0: implausible for the robot's mass: outside 0.2 "
     f"to 5 kg; likely mix-up: grams rather than kilograms (that would be 0.9 kg); {ALLOW}"),
    (["--battery-v", "7400"], "--battery-v = 7400.0: implausible for the battery's "
     "open-circuit voltage: outside 5 to 10 V; likely mix-up: millivolts rather than volts "
     f"(that would be 7.4 V); {ALLOW}"),
    (["--sw5", "up", "--no-disturbance"], "--sw5 = 'up': conflicts with --no-disturbance "
     "(SW5 up is the disturbance): give one of them"),
])
def test_bad_option_exits_2_naming_the_option(tmp_path: Path, args: list[str],
                                              message: str) -> None:
    out = tmp_path / "DIR"
    res = runner.invoke(app, ["simulate", "--mode", "closed-loop", *args, "--out", str(out)],
                        env={"COLUMNS": "500"})
    assert res.exit_code == 2, res.output
    assert _one_line(res.output) == f"error: {message}"
    assert not out.exists() and not list(tmp_path.iterdir())


def test_allow_implausible_runs_what_is_physical_and_still_refuses_the_impossible() -> None:
    config, _ = build_config(None, lab={"tm_s": 1e308}, allow_implausible=True)
    assert config.lab.tm_s == 1e308
    config, _ = build_config(None, battery_v=7400.0, mass_kg=900.0, allow_implausible=True)
    assert (config.robot.battery.open_circuit_v, config.robot.body.mass_kg) == (7400.0, 900.0)
    with pytest.raises(SchemaError, match=r"^--tm/--Tm = -0\.1: must be > 0 s$"):
        build_config(None, lab={"tm_s": -0.1}, allow_implausible=True)
    # the run's length is bounded by memory, not plausibility: refused before any allocation
    with pytest.raises(ParameterError) as exc:
        build_config(None, sim={"duration_s": 1e12}, allow_implausible=True)
    assert str(exc.value) == ("--duration = 1000000000000.0: is 2e+14 samples at Ts = 0.005 s; "
                              "a run holds at most 1,000,000 (5000 s at this Ts)")


def test_a_file_value_overridden_by_an_option_is_named_by_the_option(tmp_path: Path) -> None:
    f = tmp_path / "p.toml"
    f.write_text("[lab]\nTs = 0.01\nTm = 0.1\n")
    with pytest.raises(ParameterError) as exc:
        build_config(f, sim={"duration_s": 1.005})
    assert str(exc.value) == "--duration = 1.005: must be a whole number (>= 1) of Ts = 0.01 s"
    with pytest.raises(ParameterError) as exc:
        build_config(f, sim={"duration_s": 1.0}, lab={"to_s": 0.01}, mode="open-loop")
    assert str(exc.value) == "p.toml:2: lab.Ts = 0.01: must be smaller than To = 0.01 s"


def test_an_implausible_run_reads_back_but_reruns_only_when_allowed(tmp_path: Path) -> None:
    from ev3drive.sim.results import SimResult
    from ev3drive.sim.run import simulate

    config, _ = build_config(None, sim={"duration_s": 1.0}, battery_v=12.0,
                             allow_implausible=True)
    csv, side = simulate(config).write_csv(tmp_path / "run.csv")
    # its own output is read back as it ran (the sidecar holds the defaults resolved)
    assert SimResult.read_csv(csv).config.to_dict() == config.to_dict()
    with pytest.raises(ImplausibleValueError, match=r"^run\.params\.json: "
                       r"robot\.battery\.open_circuit_v = 12\.0: implausible"):
        build_config(side)
    assert build_config(side, allow_implausible=True)[0].to_dict() == config.to_dict()
