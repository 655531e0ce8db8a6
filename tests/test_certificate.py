"""Probabilistic certificates: the sample-size formulas, the Clopper-Pearson interval, the robot
population, robots independent of the chunk size, resuming from the Parquet store, and 1 vs 2
Dask workers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.params import LabParams
from ev3drive.validate.bounds import CertificatePlan, clopper_pearson, estimate_n, worst_case_n
from ev3drive.validate.certificate import certificate_from_table, certify_population, manifest
from ev3drive.validate.population import (
    STREAM,
    PopulationParameter,
    RobotPopulation,
    default_population,
    load_population,
)
from ev3drive.validate.runner import Design, run_chunks
from ev3drive.validate.store import ChunkStore
from ev3drive.validate.verify import ROBOT_BATTERY_V, make_controller

LAB = LabParams(kc=3.6)
DESIGN = Design("closed-loop", make_controller("closed-loop", LAB), LAB)
# E 0.2, D 0.01: N = ceil(ln(100) / ln(1/0.8)) = ceil(20.64) = 21 robots, 3 chunks of 8
EPS, DELTA, CHUNK = 0.2, 0.01, 8


def test_worst_case_n_is_the_quoted_13809_and_the_smallest_that_works():
    n = worst_case_n(0.001, 1e-6)
    assert n == 13_809
    # the definition: (1 - E)^N <= D, and N - 1 robots are not enough
    assert 0.999 ** n <= 1e-6 < 0.999 ** (n - 1)
    assert worst_case_n(EPS, DELTA) == 21


def test_estimate_n_is_the_quoted_72544_and_the_smallest_that_works():
    n = estimate_n(0.01, 1e-6)
    assert n == 72_544
    # Hoeffding: 2 exp(-2 N E^2) <= D
    assert 2 * math.exp(-2 * n * 0.01 ** 2) <= 1e-6 < 2 * math.exp(-2 * (n - 1) * 0.01 ** 2)


@pytest.mark.parametrize(("eps", "delta"), [(0, 0.1), (1, 0.1), (0.1, 0), (0.1, 1.5),
                                            (-0.1, 0.1), (True, 0.1)])
def test_epsilon_and_delta_outside_0_1_are_refused(eps, delta):
    with pytest.raises(ParameterError):
        worst_case_n(eps, delta)
    with pytest.raises(ParameterError):
        estimate_n(eps, delta)


def test_clopper_pearson_against_known_values():
    # no failure in 100: the upper end has the closed form 1 - (alpha/2)^(1/n)
    lo, hi = clopper_pearson(0, 100, 0.95)
    assert lo == 0.0
    assert hi == pytest.approx(1 - 0.025 ** (1 / 100), rel=1e-12)
    assert hi == pytest.approx(0.0362167, abs=1e-7)
    # 3 failures in 100 at 95 %: the textbook interval [0.0062, 0.0852]
    lo, hi = clopper_pearson(3, 100, 0.95)
    assert (round(lo, 4), round(hi, 4)) == (0.0062, 0.0852)
    # all failed: the mirror image of none failed
    assert clopper_pearson(100, 100, 0.95) == pytest.approx((1 - 0.0362167, 1.0), abs=1e-7)
    with pytest.raises(ParameterError):
        clopper_pearson(5, 4, 0.95)


def test_plan_statements_in_words():
    wc = CertificatePlan.make("worst-case", 0.001, 1e-6)
    assert wc.n_robots == 13_809
    assert wc.statement() == ("If all 13809 random robots pass, a robot of the population fails "
                              "with probability at most 0.001 (0.1 %), with confidence 1 - "
                              "1e-06.")
    est = CertificatePlan.make("estimate", 0.01, 1e-6)
    assert est.to_dict()["n_robots"] == 72_544
    assert est.formula().endswith("so N = 72544")
    with pytest.raises(ParameterError, match="--bound"):
        CertificatePlan.make("best-case", 0.1, 0.1)


def test_default_population_matches_sample_robots_ranges_and_is_reproducible():
    pop = default_population()
    names = [p.name for p in pop.parameters]
    assert names[:2] == ["battery_v", "mass_kg"] and len(names) == 10
    a = pop.draw(1, 0, 500)
    b = pop.draw(1, 0, 500)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert ROBOT_BATTERY_V[0] <= a["battery_v"].min() and a["battery_v"].max() <= \
        ROBOT_BATTERY_V[1]
    nominal = pop.parameters[names.index("robot.left.coulomb_n_m")].nominal(DESIGN.robot)
    ratio = a["robot.left.coulomb_n_m"] / nominal
    assert 0.8 <= ratio.min() < 0.81 and 1.19 < ratio.max() <= 1.2  # +/- 4 x 5 %


def test_population_file_round_trip_and_refusals(tmp_path: Path):
    f = tmp_path / "pop.toml"
    f.write_text('description = "fresh batteries"\n[[parameter]]\nname = "battery_v"\n'
                 'law = "uniform"\nlow = 7.8\nhigh = 8.2\nsource = "measured"\n')
    pop = load_population(f)
    assert pop.describe() == "battery_v uniform in [7.8, 8.2]"
    again = RobotPopulation.from_dict({"description": pop.description,
                                       "parameter": [p.to_dict() for p in pop.parameters]})
    assert again == pop and pop.parameters[0].source == "measured"
    bad = tmp_path / "bad.json"
    where = f"population file {str(bad)!r}"
    for text, message in [
            ('{"parameter": [{"name": "battery_v", "law": "gauss", "low": 7, "high": 8}]}',
             f"{where} battery_v.law = 'gauss': one of ['uniform', 'scale', 'normal', "
             "'scale_normal']"),
            ('{"parameter": [{"name": "battery_v", "law": "uniform", "low": 9, "high": 8}]}',
             f"{where} battery_v = (9, 8): low must not exceed high"),
            ('{"parameter": [{"name": "battery_v", "law": "uniform", "low": 7, "high": 8, '
             '"spread": 1}]}', f"{where} parameter #0 = {{'name': 'battery_v', 'law': "
             "'uniform', 'low': 7, 'high': 8, 'spread': 1}: unknown keys ['spread']"),
            ('{"parameter": []}', f"{where} = []: needs a non-empty list 'parameter'")]:
        bad.write_text(text)
        with pytest.raises(Ev3DriveError) as err:
            load_population(bad)
        assert str(err.value) == message
    for text, match in [('{"parameter": [{"name": "wheels", "law": "uniform", "low": 7, '
                         '"high": 8}]}', f"{where} parameter = 'wheels': unknown"),
                        ("{nope", f"{where}: malformed")]:
        bad.write_text(text)
        with pytest.raises(Ev3DriveError, match=match):
            load_population(bad)


def _plain() -> dict:
    return certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=CHUNK).to_dict()


def test_certificate_of_the_recommended_gain_holds_with_its_statement():
    cert = certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=CHUNK)
    assert (cert.n_robots, cert.n_failed, cert.holds) == (21, 0, True)
    assert cert.statement() == ("All 21 random robots passed: a robot of the population fails "
                                "with probability at most 0.2 (20 %), with confidence 1 - 0.01.")
    assert cert.interval == pytest.approx((0.0, 1 - 0.005 ** (1 / 21)), rel=1e-12)
    assert set(cert.worst) == {"stable", "ramp_error", "no_saturation"}
    assert 0 <= cert.worst["ramp_error"]["robot"] < 21


def test_a_failing_gain_gives_no_certificate_and_names_the_interval():
    lab = LabParams(kc=8.0)  # saturates on the nominal robot (test_verify)
    d = Design("closed-loop", make_controller("closed-loop", lab), lab)
    cert = certify_population(d, epsilon=EPS, delta=DELTA, chunk_size=CHUNK)
    assert (cert.n_failed, cert.holds, cert.passed) == (21, False, False)
    assert cert.statement().startswith("No certificate: 21 of 21 random robots failed")
    assert not cert.worst["no_saturation"]["passed"]


def test_resume_after_an_interruption_gives_the_same_certificate(tmp_path: Path):
    plan = CertificatePlan.make("worst-case", EPS, DELTA)
    pop = default_population()
    store = ChunkStore(tmp_path / "st", manifest(DESIGN, pop, plan, 3, CHUNK))
    # the first run stops after one of three chunks (as a killed run would)
    assert run_chunks(DESIGN, pop, plan.n_robots, 3, chunk_size=CHUNK, store=store,
                      stop_after=1) == {}
    assert store.done() == {0}
    assert not list((tmp_path / "st").glob("*.tmp"))
    calls = []
    resumed = certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=CHUNK,
                                 store=tmp_path / "st", on_chunk=lambda d, t: calls.append((d, t)))
    assert calls == [(2, 3), (3, 3)]  # only the two missing chunks ran
    assert resumed.to_dict() == _plain()
    # a third run reads everything from the store and runs nothing
    calls.clear()
    again = certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=CHUNK,
                               store=tmp_path / "st", on_chunk=lambda d, t: calls.append((d, t)))
    assert calls == [] and again.to_dict() == resumed.to_dict()


def test_a_store_of_another_run_is_refused(tmp_path: Path):
    certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=CHUNK, store=tmp_path)
    with pytest.raises(ParameterError, match=r"--store.*another run.*'seed'"):
        certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=4, chunk_size=CHUNK,
                           store=tmp_path)
    # another chunk size: the same robots, but the stored chunks are by index
    with pytest.raises(ParameterError) as err:
        certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=7, store=tmp_path)
    assert str(err.value) == (f"--store = {str(tmp_path)!r}: holds chunks of another run "
                              "(differs in ['chunk_size']); use an empty folder; its chunks "
                              "are stored by index: resume with --chunk-size 8 (the "
                              "certificate is the same for any chunk size)")
    # a store of the per-chunk seeds (no 'draws' in its manifest) holds other robots
    mf = tmp_path / "manifest.json"
    doc = json.loads(mf.read_text())
    assert doc.pop("draws") == STREAM
    mf.write_text(json.dumps(doc))
    with pytest.raises(ParameterError) as err:
        certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=CHUNK,
                           store=tmp_path)
    assert str(err.value) == (f"--store = {str(tmp_path)!r}: holds chunks of another run "
                              "(differs in ['draws']); use an empty folder")


def test_the_rows_do_not_depend_on_the_chunk_size():
    pop = default_population()
    tables = {c: run_chunks(DESIGN, pop, 40, 3, chunk_size=c) for c in (1, 7, 100, 40)}
    one = tables[40]
    assert one["robot"].tolist() == list(range(40))
    drawn = pop.draw(3, 0, 40, DESIGN.robot)
    assert all(np.array_equal(one[f"param:{k}"], v) for k, v in drawn.items())
    for c, table in tables.items():
        assert table.keys() == one.keys(), c
        for k, v in one.items():
            np.testing.assert_array_equal(table[k], v, err_msg=f"chunk size {c}, {k}")


def test_the_certificate_does_not_depend_on_the_chunk_size():
    certs = [certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=c).to_dict()
             for c in (1, 7, 100, 2000)]
    assert certs[0]["robots"] == 21
    assert all(c == certs[0] for c in certs[1:])


def test_a_certificate_over_a_normal_population_states_it():
    pop = RobotPopulation((PopulationParameter("battery_v", "normal", 7.0, 8.2,
                                               "measured", mean=7.7, sd=0.3),))
    cert = certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=CHUNK,
                              population=pop)
    assert (cert.n_robots, cert.n_failed) == (21, 0)
    assert cert.to_dict()["population"]["parameters"] == [
        {"name": "battery_v", "law": "normal", "low": 7.0, "high": 8.2, "source": "measured",
         "mean": 7.7, "sd": 0.3}]
    assert 7.0 <= cert.worst["ramp_error"]["values"]["battery_v"] <= 8.2


def test_certificate_from_table_counts_failures():
    plan = CertificatePlan.make("estimate", 0.3, 0.1)
    table = {"robot": np.arange(4), "passed": np.array([True, False, True, True])}
    for s in ("stable", "ramp_error", "no_saturation"):
        table |= {f"{s}_measured": np.array([1.0, 2.0, 3.0, 0.5]),
                  f"{s}_limit": np.full(4, 4.0), f"{s}_passed": np.array([1, 1, 1, 1], bool),
                  f"{s}_relative_margin": np.array([0.75, 0.5, 0.25, 0.875])}
    cert = certificate_from_table(plan, default_population(), 0, table)
    assert (cert.n_robots, cert.n_failed, cert.failure_rate) == (4, 1, 0.25)
    assert cert.worst["ramp_error"]["robot"] == 2  # the smallest relative margin


@pytest.fixture(scope="module")
def clusters():
    """A 1-worker and a 2-worker LocalCluster (threads of this process, so they start in well
    under a second), closed after the module's tests."""
    from distributed import Client, LocalCluster

    made = []
    for n in (1, 2):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=False,
                               dashboard_address=":0")
        made.append((cluster, Client(cluster)))
    yield [c for _, c in made]
    for cluster, client in made:
        client.close()
        cluster.close()


def test_one_and_two_workers_give_the_in_process_certificate(clusters):
    one, two = clusters
    assert len(two.scheduler_info()["workers"]) == 2
    plain = _plain()
    for client in (one, two):
        for chunk in (CHUNK, 7):  # and with another chunk size: the same robots
            cert = certify_population(DESIGN, epsilon=EPS, delta=DELTA, seed=3, chunk_size=chunk,
                                      client=client)
            assert cert.to_dict() == plain
