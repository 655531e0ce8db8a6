"""Start-up: the group's help and --version load no numeric stack; every command is
in the lazy table and loads.

Timing is measured in ``benchmarks/bench_cli.py``, not here; these tests check the mechanism.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from ev3drive.apps import figure_worker
from ev3drive.apps.cli.app import COMMANDS, Ev3DriveGroup, app

CLI = Path(__file__).resolve().parents[1] / "src" / "ev3drive" / "apps" / "cli"
HEAVY = ("numpy", "scipy", "matplotlib", "control", "sympy", "numba", "pydantic")

_PROBE = """
import sys
sys.argv = ["ev3drive", *{args!r}]
from ev3drive.apps.cli import app  # what main() runs, in process
try:
    app()
except SystemExit:
    pass
print("LOADED", sorted(m for m in {heavy!r} if m in sys.modules))
"""


@pytest.mark.parametrize("args", [["--help"], ["--version"]])
def test_group_help_and_version_import_no_numeric_stack(args: list[str]) -> None:
    res = subprocess.run([sys.executable, "-c", _PROBE.format(args=args, heavy=HEAVY)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "LOADED []" in res.stdout, res.stdout[-400:]
    if args == ["--help"]:
        for name in COMMANDS:
            assert name in res.stdout


def test_every_command_module_is_in_the_table_and_loads() -> None:
    declared = {}
    for f in sorted(CLI.glob("*_cmd.py")):
        text = f.read_text()
        for name in re.findall(r'@app\.command\("([\w-]+)"\)', text):
            declared[name] = f.stem
        if "app.add_typer(" in text:  # a command with subcommands: its group's name
            for name in re.findall(r'typer\.Typer\(name="([\w-]+)"', text):
                declared[name] = f.stem
    assert declared == {name: mod for name, (mod, _) in COMMANDS.items()}
    import typer.main

    group = typer.main.get_command(app)
    assert isinstance(group, Ev3DriveGroup)
    for name in COMMANDS:
        cmd = group.load(name)
        # a real command with its options, or a group with its subcommands
        assert cmd.name == name and (cmd.params or getattr(cmd, "commands", None))


def test_a_command_runs_through_the_lazy_group(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    res = CliRunner().invoke(app, ["design", "--no-figures", "--json", "--out",
                                   str(tmp_path / "d")])
    assert res.exit_code == 0, res.output
    assert '"recommended_kc"' in res.stdout


def test_a_simulation_loads_numbas_blas_check_without_scipy_linalg(tmp_path: Path) -> None:
    """A command that loads a compiled kernel imports scipy.linalg.cython_blas alone (numba's
    BLAS check), not the package scipy.linalg; numba's BLAS calls and a later
    ``from scipy.linalg import cython_blas`` still work in that process."""
    probe = _PROBE.format(args=["simulate", "--mode", "closed-loop", "--duration", "1",
                                "--no-figures", "--out", str(tmp_path / "s")],
                          heavy=("scipy.linalg", "scipy.linalg.cython_blas", "numba")) + """
import numba, numpy as np
dot = numba.njit(lambda a, b: np.dot(a, b))
print("DOT", dot(np.eye(3), np.ones(3)).tolist())
from scipy.linalg import cython_blas
import scipy.linalg
print("SAME", cython_blas is sys.modules["scipy.linalg.cython_blas"],
      scipy.linalg.solve(np.eye(2), np.ones(2)).tolist())
"""
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "LOADED ['numba', 'scipy.linalg.cython_blas']" in res.stdout, res.stdout[-400:]
    assert "DOT [1.0, 1.0, 1.0]" in res.stdout
    assert "SAME True [1.0, 1.0]" in res.stdout


def test_light_blas_import_leaves_a_process_with_scipy_linalg_alone() -> None:
    import scipy.linalg  # noqa: F401

    from ev3drive._scipy_ext import light_blas_import

    assert light_blas_import() is False


_EXIT_PROBE = """
import atexit, sys
atexit.register(lambda: print("ATEXIT RAN", flush=True))
sys.argv = ["ev3drive", *{args!r}]
from ev3drive.apps.cli import main
main()
"""


def _exit_probe(args: list[str], *, env: dict[str, str] | None = None
                ) -> subprocess.CompletedProcess[str]:
    import os

    return subprocess.run([sys.executable, "-c", _EXIT_PROBE.format(args=args)],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, **(env or {})})


def test_the_command_line_ends_with_its_exit_code_after_its_output_and_atexit_handlers() -> None:
    """``main`` ends through the interpreter's shutdown: the JSON is whole, the atexit handlers
    run after it, the exit code is the command's."""
    import json

    res = _exit_probe(["design", "--no-figures", "--json"])
    assert res.returncode == 0, res.stderr[-2000:]
    out = res.stdout
    doc = json.loads(out[: out.index("ATEXIT RAN")])
    assert doc["interval"]["recommended_kc"] == pytest.approx(3.362, abs=1e-3)
    assert out.endswith("}\nATEXIT RAN\n")
    bad = _exit_probe(["simulate", "--kc", "-1", "--no-figures"])
    assert bad.returncode == 2 and bad.stdout == "ATEXIT RAN\n"
    assert "--kc/--Kc = -1.0: must be > 0 %/deg" in bad.stderr


def _uniform_log(path: Path) -> Path:
    """A log sampled every 10 ms exactly: G = 7/(s(0.1 s+1)) on a 50 % step, in closed form."""
    import numpy as np

    t = np.arange(0, 301) * 0.01
    angle = 7.0 * 50.0 * (t - 0.1 * (1.0 - np.exp(-t / 0.1)))
    lines = ["time_s,command,angle_left,angle_right"]
    lines += [f"{a:.2f},50,{b:.6f},{b:.6f}" for a, b in zip(t, angle, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_identify_of_a_uniformly_sampled_log_loads_neither_numba_nor_the_schema(
        tmp_path: Path) -> None:
    """Such a log is filtered by scipy's compiled filter (model/_filter.py), and no robot
    option was given to check, so neither numba nor the parameter schema loads (pydantic
    does: typer's own option parsing imports it); Km and Tm come out as the closed form put
    in."""
    import json

    log = _uniform_log(tmp_path / "step.csv")
    probe = _PROBE.format(args=["identify", "--log", str(log), "--json", "--no-figures",
                                "--delay", "none", "--out", str(tmp_path / "i")],
                          heavy=("numba", "ev3drive.io.schema", "scipy.signal"))
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    out = res.stdout
    assert out.rstrip().endswith("LOADED []"), out[-400:]
    doc = json.loads(out[: out.rindex("LOADED")])
    assert sorted(doc["wheels"]) == ["left", "right"]
    for wheel in doc["wheels"].values():
        assert wheel["km"] == pytest.approx(7.0, rel=1e-6)
        assert wheel["tm_s"] == pytest.approx(0.1, rel=1e-6)


def test_identify_with_a_log_still_checks_the_robot_options_given(tmp_path: Path) -> None:
    log = _uniform_log(tmp_path / "step.csv")
    res = _exit_probe(["identify", "--log", str(log), "--battery-v", "-1", "--no-figures",
                       "--out", str(tmp_path / "i")])
    assert res.returncode == 2, res.stderr[-2000:]
    assert res.stderr.splitlines()[0].startswith("error: --battery-v = -1.0: ")
    assert not (tmp_path / "i").exists()


@pytest.mark.parametrize("command", sorted(figure_worker.FIGURE_MODULES))
def test_a_figure_process_draws_without_the_numeric_work(command: str, tmp_path: Path) -> None:
    """A figure process imports its command's plotting modules, unpickles what it draws and
    draws it; none of that needs the compiler or the fit (the parameter layout, the signals
    and the loop's channel names live in numba-free modules; ident/fit.py imports
    scipy.optimize and scipy.special where it fits), so it starts sooner beside the command
    (``benchmarks/bench_cli.py`` lists the imports)."""
    import pickle

    from ev3drive.ident.fit import identify
    from ev3drive.ident.logs import IdentData
    from ev3drive.sim.config import SimConfig
    from ev3drive.sim.run import simulate

    if command == "simulate":
        obj, draw = simulate(SimConfig.lab_run("closed-loop")), "sim:write_scopes"
    else:
        obj = identify(IdentData.from_sim(simulate(SimConfig.lab_run("identify"))))
        draw = "ident:write_figure:fit"
    data = tmp_path / "obj.pickle"
    data.write_bytes(pickle.dumps(obj))
    probe = f"""
import importlib, pickle, sys
from pathlib import Path
for name in {figure_worker.FIGURE_MODULES[command]!r}:
    importlib.import_module("ev3drive.plots." + name)
obj = pickle.loads(Path({str(data)!r}).read_bytes())
out = Path({str(tmp_path)!r})
module, name, *kind = {draw!r}.split(":")
fn = getattr(sys.modules["ev3drive.plots." + module], name)
paths = fn(*kind, obj, out / "fig.png") if kind else fn(obj, out)
print("DREW", len(paths))
print("LOADED", sorted(m for m in ("numba", "llvmlite", "scipy.optimize", "scipy.special")
                       if m in sys.modules))
"""
    res = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.rstrip().endswith("LOADED []"), res.stdout[-400:]
    assert ("DREW 3" if command == "simulate" else "DREW 1") in res.stdout
