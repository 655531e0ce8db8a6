"""the physics real EV3 motors show, and the presets that switch it on.

The stick-slip motor is checked against an event-driven reference: scipy's ``solve_ivp``
(DOP853, rtol 1e-10) integrates ``plant.robot_rhs_st`` between samples and stops at every stick
and release event (a slipping motor's speed reaching zero; a stuck motor's drive torque
reaching its static torque), applies the same switching rule and restarts. The fixed-step
engine must agree within 0.01 deg (the issue's figure).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ev3drive.errors import ParameterError
from ev3drive.model import plant
from ev3drive.model.params import LabParams, MotorParams, RobotParams, SensorParams
from ev3drive.model.signals import triangle_wave
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params
from ev3drive.sim.run import simulate


def _stiction_robot(static_n_m: float = 0.03) -> RobotParams:
    # unquantised and not rounded: the loop is then a function of the state alone, so the two
    # integrations may be compared to their tolerance
    base = RobotParams()
    return dataclasses.replace(
        base,
        left=dataclasses.replace(base.left, static_friction_n_m=static_n_m),
        right=dataclasses.replace(base.right, static_friction_n_m=static_n_m + 0.004),
        sensors=SensorParams(quantise=False),
        firmware=dataclasses.replace(base.firmware, integer_command=False))


def _duty(u: float) -> float:  # lms2012 d_pwm.c map, no integer rounding
    cmd = max(-100.0, min(100.0, u))
    return 0.0 if cmd == 0 else math.copysign(5.0 + 0.95 * abs(cmd), cmd) / 100.0


def _event_reference(config: SimConfig) -> tuple[np.ndarray, int]:
    """Motor angles (deg) at every sample by event-driven solve_ivp, and the events seen.

    The switching rule (:func:`plant.switch_mode`) and the event functions
    (:func:`plant.event_value`) are the engine's; what is checked is the integration through
    the events, which here is DOP853 with scipy's own root finding on its dense output.
    """
    q = plant.derive_coeffs(pack_params(config))
    ts = config.lab.ts_s
    y = np.array(plant.INITIAL_STATE)
    modes = [0.0, 0.0]
    angles = np.empty((config.n_steps + 1, 2))
    ref_sig, test_sig = config.references()[0], config.test_signals()[0]
    n_events = 0
    for k in range(config.n_steps + 1):
        t = k * ts
        th = np.degrees([y[1], y[4]])
        angles[k] = th
        if config.mode == "identify":
            u = (float(test_sig(t)),) * 2
        else:
            r = float(ref_sig(t))
            u = tuple(config.lab.kc * (r - th[w]) for w in range(2))
        if k == config.n_steps:
            break
        dl, dr = _duty(u[0]), _duty(u[1])
        t0, t1 = t, t + ts
        while t0 < t1 - 1e-15:
            events = []
            for w in range(2):
                def ev(_t, yy, w=w, m=modes[w]):
                    return plant.event_value(q, tuple(yy), w, m)
                ev.terminal = True
                ev.direction = 1.0  # from below: a slip starting at zero speed is no event
                events.append(ev)

            def f(_t, yy, dl=dl, dr=dr, m=tuple(modes)):
                return np.array(plant.robot_rhs_st(tuple(yy), dl, dr, 0.0, 0.0, q, m[0], m[1]))

            sol = solve_ivp(f, (t0, t1), y, method="DOP853", rtol=1e-10, atol=1e-12,
                            events=events)
            y = sol.y[:, -1].copy()
            t0 = sol.t[-1]
            if sol.status == 1:  # an event: switch as the engine does
                w = next(i for i in range(2) if sol.t_events[i].size)
                n_events += 1
                yt, modes[w] = plant.switch_mode(q, tuple(y), w, modes[w])
                y = np.array(yt)
    return angles, n_events


def test_stick_slip_breakaway_matches_an_event_driven_reference_within_0p01_deg():
    # a triangle command 0 -> 40 % -> 0 twice: each motor breaks away on the way up and sticks
    # again at the bottom, where the command is below its static torque (1 s ramps: the
    # reference's cost is its samples)
    config = SimConfig(robot=_stiction_robot(), mode="identify", duration_s=4.0,
                       test_signal=triangle_wave(40.0, 0.5))
    ours = simulate(config).angle_deg
    ref, n_events = _event_reference(config)
    assert n_events >= 4  # the case does exercise breakaway and sticking on both motors
    err = np.max(np.abs(ours - ref))
    assert err < 0.01, err
    assert np.max(np.abs(ref)) > 500.0  # and the motors did turn


def test_stick_slip_in_closed_loop_matches_the_reference_within_0p01_deg():
    # P control on the triangle reference: the error reverses the command at every turn of
    # the reference, so the motors stick and break away under feedback (the reference at
    # 1/3 Hz: one period in 3 s)
    config = SimConfig(robot=_stiction_robot(), mode="closed-loop", duration_s=3.0,
                       lab=LabParams(sq_wave_freq_hz=1 / 3))
    ours = simulate(config).angle_deg
    ref, n_events = _event_reference(config)
    assert n_events >= 4
    err = np.max(np.abs(ours - ref))
    assert err < 0.01, err


def test_a_command_below_breakaway_leaves_the_motor_still_and_one_above_moves_it():
    from ev3drive.model.signals import step
    robot = _stiction_robot(0.04)
    held = simulate(SimConfig(robot=robot, mode="identify", duration_s=1.0,
                              test_signal=step(4.0)))
    assert np.max(np.abs(held.angle_deg)) == 0.0  # stuck: not a creep of degrees per second
    moved = simulate(SimConfig(robot=robot, mode="identify", duration_s=1.0,
                               test_signal=step(12.0)))
    assert np.min(moved.angle_deg[-1]) > 40.0


def test_static_friction_below_coulomb_is_refused():
    with pytest.raises(ParameterError, match="static_friction_n_m"):
        MotorParams(coulomb_n_m=0.02, static_friction_n_m=0.01)


def test_the_lab_robot_runs_as_before_issue_17():
    # traces of the pre-issue-17 engine (tests/data/lab_traces_before_issue17.npz: command,
    # angle, x, y and battery of the disturbed closed-loop run; command and angle of the
    # identification run). Measured bit-identical on the development machine; 1e-9 here
    # so that another CPU's fused multiply-adds do not fail the test, while any change of
    # the physics (a new effect left on) would.
    before = np.load(Path(__file__).parent / "data" / "lab_traces_before_issue17.npz")
    cl = simulate(SimConfig(mode="closed-loop", disturbance=True, duration_s=10.0)).traces
    assert np.allclose(cl[:, [4, 5, 6, 7, 10, 11, 15]], before["closed_loop_disturbed"],
                       rtol=0.0, atol=1e-9)
    ident = simulate(SimConfig(mode="identify", duration_s=6.0)).traces
    assert np.allclose(ident[:, [4, 5, 6, 7]], before["identify"], rtol=0.0, atol=1e-9)


# --- presets ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def bench_table() -> list:
    from ev3drive.ident.bench import bench_figures
    from ev3drive.model.presets import preset
    robot = preset("bench")
    return [bench_figures(robot, wheel=w) for w in (0, 1)]


def test_bench_preset_holds_the_public_bench_table(bench_table):
    # the table of free Large Motors' bench logs: time constant 0.05-0.08 s, breakaway 6-7 %,
    # gain at 10 % over 100 % 0.69-0.73, forward/reverse asymmetry 2-6.5 %
    for fig in bench_table:
        assert 0.05 <= fig.time_constant_s <= 0.08, fig
        assert 6.0 <= fig.breakaway_pct <= 7.0, fig
        assert 0.69 <= fig.gain_ratio_10_100 <= 0.73, fig
        assert 0.02 <= fig.asymmetry <= 0.065, fig


def test_lab_preset_is_the_built_in_robot_with_every_new_effect_off():
    from ev3drive.ident.bench import bench_figures
    from ev3drive.model.presets import preset
    lab = preset("lab")
    assert lab == RobotParams()
    for m in (lab.left, lab.right):
        assert (m.static_friction_n_m, m.reverse_gain) == (0.0, 1.0)
    assert lab.battery.discharge_v_per_a_s == 0.0
    fig = bench_figures(lab)
    assert fig.asymmetry == 0.0  # symmetric to the last bit
    assert fig.breakaway_pct == 1.0  # no stiction: the firmware's 5 % duty offset starts it
    assert 0.10 <= fig.time_constant_s <= 0.11  # the bench logs: 0.10-0.11 s at every command


def test_unknown_preset_is_refused_naming_the_known_ones():
    from ev3drive.model.presets import PRESETS, preset
    with pytest.raises(ParameterError, match=r"robot.preset.*known: lab, bench"):
        preset("field")
    from ev3drive.apps.cli.options import PresetName
    assert [p.value for p in PresetName] == list(PRESETS)


def test_robot_preset_key_selects_the_robot_and_the_other_entries_modify_it():
    from ev3drive.model.presets import preset
    cfg = SimConfig.from_dict({"robot": {"preset": "bench", "battery": {"open_circuit_v": 8.0}}})
    assert cfg.robot.left == preset("bench").left
    assert cfg.robot.battery.open_circuit_v == 8.0
    # the sidecar spells the robot out, so it reproduces the run without the preset
    again = SimConfig.from_dict(cfg.to_dict())
    assert again.robot == cfg.robot


def test_cli_bad_preset_exits_2_names_the_option_and_writes_nothing(tmp_path):
    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["simulate", "--preset", "field", "--out", str(out)])
    assert res.exit_code == 2
    assert "--preset" in res.output and "'field' is not one of 'lab', 'bench'" in res.output
    assert not out.exists()


def test_cli_preset_bench_runs_the_bench_robot(tmp_path):
    import json

    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app
    res = CliRunner().invoke(app, ["simulate", "--preset", "bench", "--no-figures", "--json",
                                   "--duration", "1", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    robot = json.loads(res.stdout)["config"]["robot"]
    assert robot["left"]["static_friction_n_m"] == 0.04
    assert robot["right"]["reverse_gain"] == 0.975


def test_reverse_gain_slows_the_reverse_drive_only():
    base = RobotParams()
    robot = dataclasses.replace(base, left=dataclasses.replace(base.left, reverse_gain=0.9))
    from ev3drive.model.signals import step

    def run(r: RobotParams, u: float) -> np.ndarray:
        return simulate(SimConfig(robot=r, mode="identify", duration_s=1.0,
                                  test_signal=step(u))).traces

    # forward: the very same run as the symmetric robot's
    assert np.array_equal(run(robot, 50.0), run(base, 50.0), equal_nan=True)
    rev, rev_base = run(robot, -50.0), run(base, -50.0)
    assert rev[-1, 4] == rev_base[-1, 4] == -50.0  # the same command ...
    assert rev[-1, 13] == pytest.approx(0.9 * rev_base[-1, 13], rel=0.02)  # ... 0.9 the volts
    assert -rev[-1, 6] < 0.92 * -rev_base[-1, 6]  # and the left wheel turns less


def test_battery_discharge_lowers_the_voltage_by_the_charge_drawn():
    base = RobotParams()
    k = 0.01  # V per A s: exaggerated so that a 3 s run shows it
    robot = dataclasses.replace(base, battery=dataclasses.replace(base.battery,
                                                                  discharge_v_per_a_s=k))
    from ev3drive.model.signals import step
    res = simulate(SimConfig(robot=robot, mode="identify", duration_s=3.0,
                             test_signal=step(80.0)))
    still = simulate(SimConfig(mode="identify", duration_s=3.0, test_signal=step(80.0)))
    col = list(res.traces.shape)  # battery_v is the last channel
    assert col[1] == 16
    drop = still.traces[-1, 15] - res.traces[-1, 15]
    # the charge: battery current (d_L i_L + d_R i_R, about 0.2 A here) times 3 s
    assert 0.003 < drop < 0.02, drop
    assert res.angle_deg[-1, 0] < still.angle_deg[-1, 0]


# --- the motor-to-motor speed spread (bench population) -------------------------------------

def test_a_speed_factor_scales_the_free_speed_and_keeps_the_rest_of_the_bench_table():
    from ev3drive.ident.bench import bench_figures
    from ev3drive.model.presets import preset, scale_motor_speed
    bench = preset("bench")
    nominal = bench_figures(bench)
    for f in (0.7, 1.3):  # the ends of SPEED_SPREAD_100
        fig = bench_figures(dataclasses.replace(bench, left=scale_motor_speed(bench.left, f)))
        assert fig.speed_100_deg_s == pytest.approx(f * nominal.speed_100_deg_s, rel=1e-6)
        assert fig.breakaway_pct == nominal.breakaway_pct
        assert fig.gain_ratio_10_100 == pytest.approx(nominal.gain_ratio_10_100, rel=1e-6)
        # the wheel's own inertia is not scaled: the time constant moves by under 1 %
        assert fig.time_constant_s == pytest.approx(nominal.time_constant_s, rel=0.01)
    with pytest.raises(ParameterError, match="speed factor"):
        scale_motor_speed(bench.left, 0.0)


def test_the_bench_population_draws_speed_factors_and_the_lab_one_is_unchanged():
    from ev3drive.ident.bench import free_motor_robot
    from ev3drive.model.presets import preset
    from ev3drive.model.signals import step
    from ev3drive.sim.run import simulate_batch
    from ev3drive.validate.population import (
        PopulationParameter,
        RobotPopulation,
        default_population,
        preset_population,
    )
    assert preset_population("lab").to_dict() == default_population().to_dict()
    bench_pop = preset_population("bench")
    extra = [p for p in bench_pop.parameters if p.name.endswith("speed_factor")]
    assert [(p.name, p.law, p.low, p.high) for p in extra] == [
        ("robot.left.speed_factor", "uniform", 0.7, 1.3),
        ("robot.right.speed_factor", "uniform", 0.7, 1.3)]
    # speed factors alone, on the free bench motors: each drawn robot's steady speed at 100 %
    # is its factor times the preset's
    only = RobotPopulation(tuple(extra))
    free = free_motor_robot(preset("bench"))
    n, seed = 6, np.random.SeedSequence(11)
    draws = only.sample(n, seed, free)
    factors = np.random.Generator(np.random.PCG64(seed)).uniform(0.7, 1.3, size=(2, n))
    assert np.allclose(draws["robot.left.ke_v_s_rad"], free.left.ke_v_s_rad / factors[0],
                       rtol=1e-15)
    cfg = SimConfig(robot=free, mode="identify", duration_s=1.5, test_signal=step(100.0),
                    substeps=8)
    nominal = simulate_batch(cfg, {}).angle_deg[0]
    batch = simulate_batch(cfg, draws).angle_deg
    t = np.arange(batch.shape[1]) * cfg.lab.ts_s
    tail = t >= 1.0

    def speed(th: np.ndarray) -> np.ndarray:
        return np.array([np.polyfit(t[tail], th[tail, w], 1)[0] for w in (0, 1)])

    for i in range(n):
        assert np.allclose(speed(batch[i]) / speed(nominal), factors[:, i], rtol=1e-6)
    assert np.ptp(factors) > 0.2  # the draws do spread
    with pytest.raises(ParameterError, match="robot.preset"):
        preset_population("field")
    assert PopulationParameter("robot.left.speed_factor", "uniform", 0.7, 1.3).nominal(free) == 1.0


def test_verify_robustness_draws_the_bench_robots_from_the_bench_population():
    from ev3drive.model.presets import preset
    from ev3drive.validate.population import preset_population
    from ev3drive.validate.verify import sample_robots, verify_robustness
    bench = preset("bench")
    pop = preset_population("bench")
    variants = sample_robots(3, 5, bench, population=pop)
    assert len(variants) == 7 + 3
    drawn = pop.sample(3, np.random.SeedSequence(5), bench)
    assert variants[-1].values == {k: float(v[2]) for k, v in drawn.items()}
    # the lab's random robots are drawn as before: battery, mass and four fields per motor
    lab_keys = {"battery_v", "mass_kg", *(f"robot.{w}.{f}" for w in ("left", "right") for f in
                                          ("resistance_ohm", "ke_v_s_rad", "inertia_kg_m2",
                                           "coulomb_n_m"))}
    assert set(sample_robots(2, 5)[-1].values) == lab_keys
    assert "robot.left.stribeck_speed_rad_s" in variants[-1].values
    res = verify_robustness("closed-loop", n_robots=3, seed=5, robot=bench, population=pop)
    assert len(res.variants) == 10


# --- the mismatch accounts switch each issue-17 effect off in turn ----------------------------

_NEW_EFFECTS = ["stick-slip", "direction asymmetry", "battery discharge",
                "centre-of-mass offset", "caster friction", "tyre slip"]


def _every_effect_robot() -> RobotParams:
    from ev3drive.model.presets import preset
    b = preset("bench")  # stick-slip and asymmetry on
    return dataclasses.replace(
        b, battery=dataclasses.replace(b.battery, discharge_v_per_a_s=0.005),
        body=dataclasses.replace(b.body, com_offset_m=0.1, com_angle_rad=0.1,
                                 caster_friction_n=0.4, tyre_friction_coeff=0.8))


def test_the_lab_robot_has_no_issue_17_effect_to_ablate():
    from ev3drive.model.presets import effects_on
    assert effects_on(RobotParams()) == []


def test_the_identification_ablation_removes_each_new_effect_in_turn():
    from ev3drive.ident.fit import identify
    from ev3drive.ident.logs import IdentData
    from ev3drive.ident.mismatch import ABLATIONS, _ablation_batch, explain_mismatch
    cfg = SimConfig(robot=_every_effect_robot(), mode="identify", lab=LabParams(vm_pct=30),
                    duration_s=10.0)
    variants = dict(_ablation_batch(cfg))
    assert list(variants) == ["as built", *ABLATIONS, *_NEW_EFFECTS, "all removed"]
    assert variants["tyre slip"] == {"robot.body.tyre_friction_coeff": 0.0}
    assert variants["stick-slip"] == {"robot.left.static_friction_n_m": 0.0,
                                      "robot.right.static_friction_n_m": 0.0}
    for name in _NEW_EFFECTS:  # all removed removes them too
        assert variants[name].items() <= variants["all removed"].items()
    # 'no friction' takes the static friction with the Coulomb friction
    assert variants["no friction"]["robot.left.static_friction_n_m"] == 0.0
    rep = explain_mismatch(identify(IdentData.from_sim(simulate(cfg)), fit_delay=False),
                           config=cfg)
    ab = {a.name: a for a in rep.ablations}

    def rms(a):
        return float(np.sqrt(np.mean(a.residual_deg ** 2)))

    # the bench motors' reverse weakness makes the +/-30 % square wave drift: most of the
    # residual (13.1 deg RMS as built, 0.52 without it)
    assert rms(ab["as built"]) > 10.0
    assert rms(ab["direction asymmetry"]) < 1.0
    assert rms(ab["all removed"]) == pytest.approx(1 / np.sqrt(12), abs=0.05)


def test_the_model_comparison_lists_each_new_effect_with_its_share():
    from ev3drive.validate.detailed_vs_linear import compare_with_model
    cmp = compare_with_model(SimConfig.lab_run("closed-loop", Kc=4.0).replace(
        robot=_every_effect_robot()), 6.95, 0.095)
    shares = {e.name: e.share_pct for e in cmp.effects}
    assert set(_NEW_EFFECTS) <= set(shares)
    assert all(0.0 <= s <= 100.0 for s in shares.values())
    assert shares["caster friction"] > 5.0  # 14 % measured: it drags the triangle's ramps
    lab = compare_with_model(SimConfig.lab_run("closed-loop", Kc=4.0), 6.95, 0.095)
    assert not set(_NEW_EFFECTS) & {e.name for e in lab.effects}


# --- --preset on every command that builds a robot ----------------------------------------

_ROBOT_COMMANDS = {  # command -> arguments that make it valid apart from --preset
    "simulate": [], "verify": [], "identify": [], "map": [], "workshop": [],
    "compare-designs": [], "grade": ["designs"],
}


def _preset_option(cmd: str):
    import typer

    from ev3drive.apps.cli.app import app
    group = typer.main.get_command(app)
    command = group.load(cmd)  # the lazy group builds the real command
    return next(p for p in command.params if "--preset" in p.opts)


def test_every_robot_building_command_takes_the_one_preset_option():
    from ev3drive.model.presets import PRESETS
    opts = {cmd: _preset_option(cmd) for cmd in _ROBOT_COMMANDS}
    helps = {o.help for o in opts.values()}
    assert len(helps) == 1  # one declaration (options.PresetOpt), the same text everywhere
    from ev3drive.apps.cli.options import PresetName
    for o in opts.values():
        assert o.type_descriptor.annotation is PresetName  # lab, bench: PRESETS' names
        assert o.default is None
    assert [p.value for p in PresetName] == list(PRESETS)


@pytest.mark.parametrize("cmd", list(_ROBOT_COMMANDS))
def test_a_bad_preset_exits_2_naming_the_option_on_every_command(cmd, tmp_path):
    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app
    out = tmp_path / "out"
    extra = [str(tmp_path)] if _ROBOT_COMMANDS[cmd] else []
    res = CliRunner().invoke(app, [cmd, *extra, "--preset", "field", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert "--preset" in res.output and "'field' is not one of 'lab', 'bench'" in res.output
    assert not out.exists()


def test_verify_preset_bench_checks_the_bench_robot_on_its_population(tmp_path):
    import json

    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app
    runner = CliRunner()
    lab = json.loads(runner.invoke(app, ["verify", "--json"]).stdout)
    res = runner.invoke(app, ["verify", "--preset", "bench", "--robots", "3", "--json"])
    doc = json.loads(res.stdout)

    def ramp(d):
        return [c["measured"] for c in d["checks"] if c["spec"] == "ramp_error"]

    # Kc = 4 lags the ramp by 210 / (Kc Km): the bench motors' Km is lower (their Coulomb
    # friction is higher), so the lag is longer (8.44 / 8.32 deg against the lab's 7.59 / 7.27)
    assert ramp(doc) == pytest.approx([8.444, 8.324], abs=0.01)
    assert ramp(lab) == pytest.approx([7.591, 7.273], abs=0.01)
    rob = doc["robustness"]
    assert rob["robots"] == 10
    worst = rob["worst"]["ramp_error"]
    # a random robot of the bench population: its motors carry the speed factor's fields
    assert worst["robot"].startswith("random")
    assert "robot.left.stribeck_speed_rad_s" in worst["values"]
    # one of the bench population's slow motors misses the ramp spec: exit 1, not 0
    assert not worst["check"]["passed"] and res.exit_code == 1


def test_workshop_preset_bench_draws_its_robustness_robots_from_the_bench_population(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """``workshop --preset bench`` hands the bench population (with the motor speed spread) to
    the robustness study; the lab keeps sample_robots' own robots (None)."""
    from typer.testing import CliRunner

    import ev3drive.apps.workshop as ws
    from ev3drive.apps.cli.app import app
    from ev3drive.validate.population import preset_population, robustness_population

    assert robustness_population(None) is None and robustness_population("lab") is None
    assert robustness_population("bench") == preset_population("bench")
    assert any(p.name.endswith("speed_factor") for p in preset_population("bench").parameters)
    seen: dict[str, object] = {}

    class Stop(Exception):
        pass

    def fake(stage: Path, **kw: object) -> None:
        seen.update(kw)
        raise Stop

    monkeypatch.setattr(ws, "run_workshop", fake)
    for name, expected in (("bench", preset_population("bench")), ("lab", None)):
        seen.clear()
        res = CliRunner().invoke(app, ["workshop", "--preset", name,
                                       "--out", str(tmp_path / name)])
        assert res.exit_code == 3 and "unexpected Stop" in res.output  # the fake's stop
        assert seen["population"] == expected
        assert not (tmp_path / name).exists()
