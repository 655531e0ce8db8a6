"""Refusals in the user's words, bounds said up front, and notes where a file is probably not
what the user meant.

Each case runs the command in-process and is refused (or noted) before any simulation.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.apps.cli.words import option_for_field
from ev3drive.sim.bounds import MAX_LIST_ENTRIES, WORK_LIMITS

runner = CliRunner()
ALLOW = "pass --allow-implausible (allow_implausible=True) to use it anyway"


@pytest.mark.parametrize(("args", "message"), [
    (["identify", "--sweep", "--sweep-vm", "10,200"], "--sweep-vm = 200.0: must be <= 100 %"),
    (["identify", "--sweep", "--sweep-freq", "0"], "--sweep-freq = 0.0: must be > 0 Hz"),
    (["identify", "--sweep", "--sweep-battery", "7400"],
     "--sweep-battery = 7400.0: implausible for the battery's open-circuit voltage: outside 5 "
     "to 10 V; likely mix-up: millivolts rather than volts (that would be 7.4 V); " + ALLOW),
    (["identify", "--sweep", "--sweep-vm", "10,,20"],
     "--sweep-vm = '10,,20': has an empty value between commas"),
    (["design", "--freq", "0", "--no-figures"], "--freq = 0: must be > 0"),
    (["design", "--thdot-ref", "-1", "--no-figures"], "--thdot-ref = -1: must be > 0"),
    (["verify", "--num", "1", "--den", "0"],
     "--den = 0: den[0] (the z^0 coefficient) must be non-zero"),
    (["simulate", "--ts", "0.007", "--no-figures"],
     "--duration = 10 (the value used; --duration was not given): must be a whole number "
     "(>= 1) of Ts = 0.007 s (you gave --ts 0.007)"),
    (["design", "--tm0=-3", "--no-figures"], "--tm0 = -3: must be > 0"),
])
def test_a_refusal_names_the_option_not_the_field(tmp_path: Path, args: list[str],
                                                  message: str) -> None:
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "o")] if args[0] != "verify"
                        else args)
    assert res.exit_code == 2, res.output
    assert res.stderr.strip().splitlines()[-1] == f"error: {message}"
    assert not (tmp_path / "o").exists()


def test_a_field_finds_the_option_the_user_gave() -> None:
    import typer.main

    ident = typer.main.get_command(app).load("identify")
    assert option_for_field("vm_pct", ident.params, ["--sweep", "--sweep-vm", "10"]) == \
        ("--sweep-vm", "10")
    assert option_for_field("vm_pct", ident.params, ["--vm", "30"]) == ("--vm", "30")
    assert option_for_field("vm_pct", ident.params, []) == ("--vm", None)
    assert option_for_field("no_such_field", ident.params, []) is None
    assert option_for_field("p.toml:3: lab.Km", ident.params, []) is None


def test_a_sweep_above_the_work_limit_is_refused_with_its_estimate(tmp_path: Path) -> None:
    vms = ",".join(str(10 + k % 80) for k in range(600))
    res = runner.invoke(app, ["identify", "--sweep", "--sweep-vm", vms, "--out",
                              str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.stderr.strip() == (
        "error: --sweep-vm (600) x --sweep-freq (5): asks for 3,000 runs, above the limit of "
        f"{WORK_LIMITS['runs']:,} (it would run for a long time); give fewer values, or pass "
        "--allow-implausible to run them all")
    assert not (tmp_path / "o").exists()


def test_a_list_option_holds_a_bounded_number_of_entries(tmp_path: Path) -> None:
    vms = ",".join(["30"] * (MAX_LIST_ENTRIES + 1))
    res = runner.invoke(app, ["identify", "--sweep", "--sweep-vm", vms])
    assert res.exit_code == 2
    assert res.stderr.strip() == (f"error: --sweep-vm = '{MAX_LIST_ENTRIES + 1} entries': "
                                  f"holds at most {MAX_LIST_ENTRIES:,} entries")


# --- notes where a file is probably not what the user meant -----------------------------------

@pytest.mark.parametrize(("name", "text", "extra", "note"), [
    ("other.m", "Ts = 0.005;\nfoo = 3;\nbar = 4;\nbaz = [1 2];\nx = sin(3);\n", [],
     "other.m: only lab.ts_s recognised, 4 statements ignored: is it this lab's script? "
     "Everything else is the default"),
    ("empty.toml", "# nothing yet\n", [],
     "empty.toml: sets nothing this run uses (no setting ev3drive recognises); the run uses "
     "the defaults"),
    ("push.toml", "[robot.disturbance]\npushes = [{start_s = 1.0, duration_s = 0.5, "
     "left_n_m = 0.1}]\n", [],
     "push.toml: sets 1 push(es) (robot.disturbance) but SW5 is off: none is applied (give "
     "--sw5 up, or disturbance = true in [sim])"),
    ("c.toml", "[controllers.left]\nnum = [1.0]\nden = [1.0]\ninput = \"reference\"\n"
     "[controllers.right]\nnum = [1.0]\nden = [1.0]\ninput = \"reference\"\n",
     ["--mode", "identify"],
     "c.toml: controllers.left reads the reference, but the reference is zero in identify "
     "mode: its output stays zero (is --mode what you meant?)"),
])
def test_a_file_that_is_probably_not_meant_is_noted(tmp_path: Path, name: str, text: str,
                                                    extra: list[str], note: str) -> None:
    f = tmp_path / name
    f.write_text(text)
    res = runner.invoke(app, ["simulate", "--params", str(f), *extra, "--duration", "0.05",
                              "--no-figures", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert note in res.stderr.splitlines()


def test_a_file_that_sets_what_the_run_uses_has_no_note(tmp_path: Path) -> None:
    f = tmp_path / "p.toml"
    f.write_text("[lab]\nKc = 3.5\nTs = 0.005\n[sim]\ndisturbance = true\n"
                 "[robot.disturbance]\npushes = [{start_s = 0.01, duration_s = 0.02}]\n")
    res = runner.invoke(app, ["simulate", "--params", str(f), "--duration", "0.05",
                              "--no-figures", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "p.toml:" not in res.stderr


# --- a store of chunks ------------------------------------------------------------------------

def test_a_corrupt_chunk_of_a_store_is_refused_naming_the_chunk(tmp_path: Path) -> None:
    store = tmp_path / "st"
    args = ["verify", "--kc", "3.6", "--epsilon", "0.2", "--delta", "0.01", "--chunk-size", "8",
            "--store", str(store)]
    assert runner.invoke(app, args).exit_code == 0
    chunk = store / "chunk-000000.parquet"
    chunk.write_bytes(chunk.read_bytes()[: 40])  # cut short, as by a full disk
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: --store = {str(chunk)!r}: is not a chunk this store can "
                           "read (")
    assert line.endswith("); delete it and rerun to compute it again")


def test_a_map_above_the_work_limit_is_refused_with_its_estimate() -> None:
    res = runner.invoke(app, ["map", "--kc", "1:5:100", "--robots", "5000"])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines()[-1] == (
        "error: --robots (5000) x cells (100: --kc x --ts x --delay): asks for 500,000 "
        f"robot-runs, above the limit of {WORK_LIMITS['robot-runs']:,} (it would run for a "
        "long time); give fewer values, or pass --allow-implausible to run them all")


def test_one_run_is_bounded_even_with_allow_implausible(tmp_path: Path) -> None:
    out = tmp_path / "o"
    res = runner.invoke(app, ["simulate", "--substeps", "1000000000", "--allow-implausible",
                              "--no-figures", "--out", str(out)])
    assert res.exit_code == 2
    assert res.stderr == (
        "error: --substeps: a run of 2,000 samples x 1,000,000,000 RK4 sub-steps is "
        "2,000,000,000,000 steps (about 200,000 s of computing), above the limit of "
        "500,000,000 for one simulation; give fewer sub-steps or a shorter duration, or raise "
        "the limit with --max-steps\n")
    # --max-steps sets the bound (here lower), for this command only
    res = runner.invoke(app, ["simulate", "--substeps", "10", "--duration", "1",
                              "--max-steps", "1999", "--no-figures", "--out", str(out)])
    assert res.exit_code == 2
    assert res.stderr.startswith("error: --substeps: a run of 200 samples x 10 RK4 sub-steps "
                                 "is 2,000 steps")
    assert res.stderr.endswith("above the limit of 1,999 for one simulation; give fewer "
                               "sub-steps or a shorter duration, or raise the limit with "
                               "--max-steps\n")
    assert not out.exists()
    res = runner.invoke(app, ["simulate", "--substeps", "10", "--duration", "0.01",
                              "--max-steps", "20", "--no-figures", "--out", str(out)])
    assert res.exit_code == 0, res.output
    # the next command in the same process is back to the default bound
    res = runner.invoke(app, ["simulate", "--substeps", "10", "--duration", "1",
                              "--no-figures", "--out", str(tmp_path / "p")])
    assert res.exit_code == 0, res.output
