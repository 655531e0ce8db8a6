"""Shared test setup: headless plotting and a hypothesis profile that keeps the suite quick."""

from __future__ import annotations

import fcntl
import os
import resource
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib
import pytest
from hypothesis import settings

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")

# derandomize: the same examples on every run, so CI cannot fail on a lucky draw; the
# examples still span the strategies (hypothesis picks them from a fixed seed)
settings.register_profile("ev3drive", max_examples=25, deadline=None, derandomize=True)
settings.load_profile("ev3drive")

# The costliest files first (CPU seconds per file on a fresh clone, measured with --cpu-report
# below), so the last files to run are short ones and neither worker ends long before the
# other: `make test` runs the files on two workers (pytest-xdist, --dist loadfile, with
# --no-loadscope-reorder, since xdist otherwise orders the files by their number of tests), each
# file going to the next free worker in this order. test_workshop.py comes first: it computes
# the suite's shared workshop run, which test_report.py and test_brick.py read; they come after
# files that keep the other worker busy meanwhile, so they do not wait for it. Within a file the
# order is kept (the sort is stable); files not listed follow in collection order.
_SLOW_FILES = ("test_workshop.py", "test_readme_tour.py", "test_lab.py", "test_studio_e2e.py",
               "test_report.py", "test_notebooks.py", "test_studio_api.py", "test_brick.py",
               "test_calibrate_joint.py", "test_cli_conventions.py", "test_export.py",
               "test_physics_presets.py", "test_figure_worker.py", "test_engine_variants.py",
               "test_option_fuzz.py", "test_real_logs.py", "test_interrupt.py",
               "test_synthetic_logs.py", "test_docs.py", "test_cli_design.py",
               "test_map_grade.py", "test_export_brick.py", "test_fidelity.py", "test_repr.py",
               "test_cli_startup.py", "test_symbolic.py", "test_engine_accuracy.py",
               "test_verify_log.py")


def pytest_collection_modifyitems(items: list) -> None:
    rank = {name: i for i, name in enumerate(_SLOW_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


# -- one finished workshop for the whole suite ---------------------------------------------
#: The one workshop run the files share (tests/test_workshop.py's options: the robustness
#: study's seed 7 and its 200 robots, PNG figures only). Tests that need only "a finished
#: workshop's output" read it; a test that changes it copies it first.
WORKSHOP_ARGS = ("--no-svg", "--seed", "7")


@pytest.fixture(scope="session")
def workshop_args() -> tuple[str, ...]:
    """The options of :func:`finished_workshop`'s run (for a test that runs it again)."""
    return WORKSHOP_ARGS

_WARM = ("from ev3drive.sim.config import SimConfig\n"
         "from ev3drive.sim.run import simulate, simulate_batch\n"
         "simulate(SimConfig(duration_s=0.1))\n"
         "simulate_batch(SimConfig(duration_s=0.1), {'Vm': [20.0, 30.0]})\n")


def _run_workshop(out: Path) -> None:
    env = {**os.environ, "PYTHONHASHSEED": "0", "MPLBACKEND": "Agg"}
    # Compile (or load) the simulator before the workshop process: numba's freshly compiled
    # machine code and the same code loaded from its cache differ in the last bits
    # (sim/engine.py, model/plant.py), so a cold cache must not make this run differ from a
    # later one for a reason that is not the workshop's.
    warm = subprocess.run([sys.executable, "-c", _WARM], capture_output=True, text=True,
                          env=env, timeout=900)
    assert warm.returncode == 0, warm.stderr
    done = subprocess.run([sys.executable, "-m", "ev3drive", "workshop", "--out", str(out),
                           *WORKSHOP_ARGS], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, env=env, timeout=900)
    assert done.returncode == 0, done.stdout
    (out.parent / "stdout.txt").write_text(done.stdout)  # beside the folder: its last lines


@pytest.fixture(scope="session")
def finished_workshop(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``ev3drive workshop --out DIR --no-svg --seed 7`` run once per suite, in a subprocess as
    a student runs it (hash seed 0): its output folder, read-only by agreement (copy it with
    ``shutil.copytree`` to change it).

    Under pytest-xdist every worker would compute a session fixture itself; the workers share
    the parent of their base temporary folders, so the first to take the lock runs the
    workshop there and the others find its done-marker (pytest-xdist's documented pattern).
    """
    if os.environ.get("PYTEST_XDIST_WORKER") is None:  # one process: its own temp folder
        out = tmp_path_factory.mktemp("workshop") / "out"
        _run_workshop(out)
        return out
    root = tmp_path_factory.getbasetemp().parent / "finished-workshop"
    root.mkdir(exist_ok=True)
    out, marker = root / "out", root / "done"
    with (root / "lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not marker.exists():
            if out.exists():  # a worker that failed here left a partial folder
                import shutil

                shutil.rmtree(out)
            _run_workshop(out)
            marker.write_text("finished\n")
    return out


# -- --cpu-report FILE: the CPU seconds of each test file ---------------------------------
# CPU time, not wall time, so the measure holds on a busy machine: user + system seconds of the
# test process and of its children that were waited for (a subprocess test waits for its
# command), summed over the file's tests, their setup (a module fixture's cost goes to the file)
# and teardown. A session fixture is counted in the first file that asks for it.

def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--cpu-report", metavar="FILE", default=None,
                     help="append 'seconds file' per test file to FILE (CPU time: user + "
                          "system, this process and its waited-for children)")
    parser.addoption("--cpu-report-tests", action="store_true",
                     help="with --cpu-report: a line per test too ('seconds file::test')")


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


_CPU: defaultdict[str, float] = defaultdict(float)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    if not item.config.getoption("--cpu-report"):
        yield
        return
    start = _cpu_s()
    yield
    spent = _cpu_s() - start
    _CPU[item.path.name] += spent
    if item.config.getoption("--cpu-report-tests"):
        _CPU[f"{item.path.name}::{item.name}"] += spent


def pytest_sessionfinish(session: pytest.Session) -> None:
    path = session.config.getoption("--cpu-report")
    if not path or not _CPU:
        return
    with Path(path).open("a") as f:  # one line per file; xdist workers append side by side
        fcntl.flock(f, fcntl.LOCK_EX)
        f.writelines(f"{s:8.1f} {name}\n" for name, s in sorted(_CPU.items()))
