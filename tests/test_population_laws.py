"""Robot-population laws beyond uniform (truncated normals) and the counter-based robot stream:
moments against scipy, bounds, bad input (library and CLI), and robots that do not depend on
how many are drawn at once."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.stats import truncnorm
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.errors import ParameterError
from ev3drive.model.presets import preset
from ev3drive.validate.population import (
    MAX_TAIL_SD,
    PopulationParameter,
    RobotPopulation,
    default_population,
    load_population,
    preset_population,
)

N = 20_000


def _one(p: PopulationParameter) -> RobotPopulation:
    return RobotPopulation((p,))


@pytest.mark.parametrize(("law", "name", "mean", "sd", "low", "high"), [
    ("normal", "battery_v", 7.7, 0.25, 7.2, 8.2),     # the docstring's example, +/-2 sd
    ("normal", "battery_v", 7.0, 0.3, 7.2, 8.2),      # range above the mean: the mirrored branch
    ("normal", "mass_kg", 0.0, 1.0, 8.0, 9.0),         # 8 sd out: Phi(8) rounds to 1 - 6e-16
    ("scale_normal", "robot.left.resistance_ohm", 1.0, 0.05, 0.7, 0.9),  # range below the mean
])
def test_truncated_normal_draws_have_scipys_truncnorm_moments(law, name, mean, sd, low, high):
    robot = preset("bench")
    p = PopulationParameter(name, law, low, high, mean=mean, sd=sd)
    x = _one(p).draw(2, 0, N, robot)[name] / (p.nominal(robot) if law == "scale_normal" else 1)
    assert low <= x.min() and x.max() <= high
    a, b = (low - mean) / sd, (high - mean) / sd
    m, v, _, kurt = (float(s) for s in truncnorm(a, b, loc=mean, scale=sd).stats("mvsk"))
    s = math.sqrt(v)
    # tolerance: 4 standard errors of each estimate over N draws (a 6e-5 chance per check for
    # a correct sampler, and the seed is fixed): SE(mean) = s / sqrt(N), and for the sd
    # SE(sd) ~ s sqrt((excess kurtosis + 2) / (4 N)) (the variance's SE, halved and over s)
    assert abs(x.mean() - m) <= 4 * s / math.sqrt(N)
    assert abs(x.std(ddof=1) - s) <= 4 * s * math.sqrt((kurt + 2) / (4 * N))


@given(mean=st.floats(-10, 10), sd=st.floats(1e-3, 10),
       a=st.floats(1 - MAX_TAIL_SD, MAX_TAIL_SD - 1), width=st.floats(1e-6, 40),
       scale=st.booleans())
def test_every_truncated_normal_draw_lies_in_its_range_and_grows_with_u(mean, sd, a, width,
                                                                         scale):
    # the range in standard deviations from the mean: its start a within MAX_TAIL_SD, so the
    # law is valid wherever the window lies (inside, or wholly above or below the mean)
    low, high = mean + a * sd, mean + (a + width) * sd
    assume(high > low and (low > 0 or not scale))  # a scale law's factor needs low > 0
    p = PopulationParameter("mass_kg" if not scale else "robot.right.ke_v_s_rad",
                            "scale_normal" if scale else "normal", low, high, mean=mean, sd=sd)
    u = np.concatenate([[0.0, 1e-300, 0.5, np.nextafter(1.0, 0.0)],
                        RobotPopulation((p,)).uniforms(7, 0, 200)[:, 0]])
    x = p.ppf(u)
    assert np.all(np.isfinite(x)) and np.all((low <= x) & (x <= high))
    order = np.argsort(u)
    assert np.all(np.diff(x[order]) >= 0)  # one uniform, by the inverse CDF: monotone in u


def test_scale_normal_multiplies_the_robots_own_value():
    robot = preset("bench")
    p = PopulationParameter("robot.left.resistance_ohm", "scale_normal", 0.9, 1.1, mean=1.0,
                            sd=0.03)
    pop = _one(p)
    got = pop.draw(4, 0, 50, robot)["robot.left.resistance_ohm"]
    factor = p.ppf(pop.uniforms(4, 0, 50)[:, 0])
    assert np.array_equal(got, factor * robot.left.resistance_ohm)
    assert 0.9 <= factor.min() and factor.max() <= 1.1 and np.ptp(factor) > 0.05
    # sample() (verify --robots) applies the same law to its PCG64 uniforms
    seed = np.random.SeedSequence(4)
    u = np.random.Generator(np.random.PCG64(seed)).random(50)
    assert np.array_equal(pop.sample(50, seed, robot)["robot.left.resistance_ohm"],
                          p.ppf(u) * robot.left.resistance_ohm)


def test_normal_laws_describe_themselves_and_round_trip_through_a_file(tmp_path: Path):
    f = tmp_path / "pop.toml"
    f.write_text('[[parameter]]\nname = "battery_v"\nlaw = "normal"\nmean = 7.7\nsd = 0.25\n'
                 'low = 7.2\nhigh = 8.2\nsource = "measured"\n[[parameter]]\n'
                 'name = "robot.left.coulomb_n_m"\nlaw = "scale_normal"\nmean = 1\nsd = 0.1\n'
                 'low = 0.7\nhigh = 1.3\n[[parameter]]\nname = "mass_kg"\nlaw = "uniform"\n'
                 'low = 0.7\nhigh = 1.3\n')
    pop = load_population(f)
    assert pop.describe() == ("battery_v normal (mean 7.7, sd 0.25) truncated to [7.2, 8.2]; "
                              "robot.left.coulomb_n_m x normal (mean 1, sd 0.1) truncated to "
                              "[0.7, 1.3]; mass_kg uniform in [0.7, 1.3]")
    rows = [p.to_dict() for p in pop.parameters]
    assert rows[0] == {"name": "battery_v", "law": "normal", "low": 7.2, "high": 8.2,
                       "source": "measured", "mean": 7.7, "sd": 0.25}
    assert "mean" not in rows[2] and "sd" not in rows[2]  # the uniform laws' dicts as before
    assert RobotPopulation.from_dict({"parameter": rows}) == pop


def test_a_robots_draws_are_the_same_in_a_block_or_alone():
    names = [p.name for p in preset_population("bench").parameters]  # all 12 names
    for n_params in (1, 4, 5, 10, 12):  # blocks of 1, 1, 2, 3 and 3 counter steps
        pop = RobotPopulation(tuple(PopulationParameter(n, "scale", 0.9, 1.1)
                                    for n in names[:n_params]))
        block = pop.draw(9, 3, 11)
        for j in range(11):
            alone = pop.draw(9, 3 + j, 1)
            assert {k: v[j] for k, v in block.items()} == {k: v[0] for k, v in alone.items()}
    # the stream's definition: robot i's uniforms are the first P doubles of Philox keyed by
    # SeedSequence(seed), counter i * ceil(P / 4)
    pop = default_population()
    key = np.random.SeedSequence(3).generate_state(2, np.uint64)
    ref = np.random.Generator(np.random.Philox(key=key, counter=5 * 3)).random(12)[:10]
    assert np.array_equal(pop.uniforms(3, 5, 1)[0], ref)
    # pinned: a change of stream would silently change every certificate
    assert pop.draw(0, 0, 2)["battery_v"].tolist() == [7.016880442798778, 8.16753277830993]


def test_a_law_change_leaves_the_other_parameters_draws_alone():
    uniform = default_population()
    normal = RobotPopulation((PopulationParameter("battery_v", "normal", 7.0, 8.2, mean=7.7,
                                                  sd=0.3),) + uniform.parameters[1:])
    assert np.array_equal(uniform.uniforms(1, 0, 30), normal.uniforms(1, 0, 30))
    for a, b in ((uniform.draw(1, 0, 30), normal.draw(1, 0, 30)),
                 (uniform.sample(30, np.random.SeedSequence(1)),
                  normal.sample(30, np.random.SeedSequence(1)))):
        assert not np.array_equal(a["battery_v"], b["battery_v"])
        assert all(np.array_equal(a[k], b[k]) for k in a if k != "battery_v")


BAD_PARAMS = [
    (dict(law="normal", mean=7.6, sd=0), "population battery_v.sd = 0: must be > 0"),
    (dict(law="normal", mean=7.6, sd=-0.1), "population battery_v.sd = -0.1: must be > 0"),
    (dict(law="normal", mean=7.6), "population battery_v.sd = None: required by law 'normal'"),
    (dict(law="normal", sd=0.2), "population battery_v.mean = None: required by law 'normal'"),
    (dict(law="uniform", mean=7.6), "population battery_v.mean = 7.6: only laws ['normal', "
                                    "'scale_normal'] take it, not 'uniform'"),
    (dict(law="uniform", sd=0.2), "population battery_v.sd = 0.2: only laws ['normal', "
                                  "'scale_normal'] take it, not 'uniform'"),
    (dict(law="normal", mean=7.6, sd=0.2, low=8.0, high=8.0),
     "population battery_v = (8.0, 8.0): low must be below high for law 'normal'"),
    (dict(law="normal", mean=7.6, sd=0.2, low=8.2, high=7.0),
     "population battery_v = (8.2, 7.0): low must not exceed high"),
    (dict(law="normal", mean=7.6, sd="wide"),
     "population battery_v.sd = 'wide': must be a finite number"),
    (dict(law="normal", mean=float("nan"), sd=0.2),
     "population battery_v.mean = nan: must be a finite number"),
    (dict(law="normal", mean=7.6, sd=True), "population battery_v.sd = True: must be a finite "
                                            "number"),
    (dict(law="normal", mean=0.0, sd=0.1),
     "population battery_v.mean = 0.0: [7, 8.2] lies more than 30 sd (0.1) from it: too far "
     "in the tail to draw from"),
    (dict(law="gauss"), "population battery_v.law = 'gauss': one of ['uniform', 'scale', "
                        "'normal', 'scale_normal']"),
]


@pytest.mark.parametrize(("kw", "message"), BAD_PARAMS, ids=[m for _, m in BAD_PARAMS])
def test_a_bad_law_is_refused_naming_the_field(kw, message):
    kw = {"low": 7.0, "high": 8.2} | kw
    with pytest.raises(ParameterError) as err:
        PopulationParameter("battery_v", kw.pop("law"), kw.pop("low"), kw.pop("high"), **kw)
    assert str(err.value) == message


def test_a_scale_normal_factor_must_be_positive():
    with pytest.raises(ParameterError) as err:
        PopulationParameter("robot.left.ke_v_s_rad", "scale_normal", 0, 1.2, mean=1, sd=0.1)
    assert str(err.value) == "population robot.left.ke_v_s_rad.low = 0: a scale factor must be > 0"


runner = CliRunner()
_ROW = '[[parameter]]\nname = "battery_v"\nlow = 7.0\nhigh = 8.2\n'
BAD_FILES = [
    ("pop.toml", _ROW + 'law = "normal"\nmean = 7.6\nsd = 0\n', "battery_v.sd = 0: must be > 0"),
    ("pop.toml", _ROW + 'law = "normal"\nmean = 7.6\n',
     "battery_v.sd = None: required by law 'normal'"),
    ("pop.toml", _ROW + 'law = "uniform"\nmean = 7.6\n',
     "battery_v.mean = 7.6: only laws ['normal', 'scale_normal'] take it, not 'uniform'"),
    ("pop.toml", _ROW.replace("8.2", "7.0") + 'law = "normal"\nmean = 7.6\nsd = 0.2\n',
     "battery_v = (7.0, 7.0): low must be below high for law 'normal'"),
    ("pop.json", '{"parameter": [{"name": "battery_v", "law": "normal", "low": 7, "high": 8.2,'
                 ' "mean": 7.6, "sd": "wide"}]}', "battery_v.sd = 'wide': must be a finite "
                                                  "number"),
]


@pytest.mark.parametrize(("fname", "text", "message"), BAD_FILES,
                         ids=[m for _, _, m in BAD_FILES])
def test_a_bad_population_file_exits_2_naming_the_file_and_field_and_writes_nothing(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fname: str, text: str,
        message: str) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / fname).write_text(text)
    res = runner.invoke(app, ["verify", "--population", fname, "--epsilon", "0.01", "--delta",
                              "0.01", "--dry-run", "--store", "st", "--out", "out"])
    assert res.exit_code == 2, res.output
    assert res.stderr.splitlines() == [f"error: population file {fname!r} {message}"]
    assert res.stdout == ""
    assert [p.name for p in tmp_path.iterdir()] == [fname]


def test_dry_run_states_a_normal_population(tmp_path: Path) -> None:
    f = tmp_path / "pop.toml"
    f.write_text(_ROW + 'law = "normal"\nmean = 7.6\nsd = 0.3\n')
    res = runner.invoke(app, ["verify", "--population", str(f), "--epsilon", "0.01",
                              "--delta", "0.01", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "population: battery_v normal (mean 7.6, sd 0.3) truncated to [7, 8.2]" in \
        res.stdout.splitlines()
