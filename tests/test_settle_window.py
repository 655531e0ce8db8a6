"""The settling window of the run summary: error extremes and encoder reversals after t0."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ev3drive.errors import ParameterError
from ev3drive.model.controllers import discrete_tf, open_loop_inverse
from ev3drive.model.layout import PARAM_NAMES
from ev3drive.model.params import LabParams
from ev3drive.model.signals import triangle_wave
from ev3drive.sim.config import SimConfig
from ev3drive.sim.engine import SUMMARY
from ev3drive.sim.packing import pack_params
from ev3drive.sim.results import SimResult
from ev3drive.sim.run import simulate, simulate_batch

HOLD = triangle_wave(210, 1 / 6, hold_s=12.0)  # two periods of the triangle, then 0 deg


def _cfg(**kw) -> SimConfig:
    return SimConfig(mode="closed-loop", duration_s=15.0, reference=HOLD,
                     settle_window_start_s=13.0, **kw)


def _reversals(a: np.ndarray) -> int:
    d = np.diff(a)
    s = np.sign(d[d != 0])
    return int(np.sum(s[1:] != s[:-1]))


def _check_against_traces(r: SimResult, t0: float) -> None:
    w = r.time_s >= t0
    err = r.ref_deg[w] - r.angle_deg[w]
    for i, side in enumerate(("left", "right")):
        assert r.summary[f"settle_error_min_{side}_deg"] == err[:, i].min()
        assert r.summary[f"settle_error_max_{side}_deg"] == err[:, i].max()
        assert r.summary[f"settle_reversals_{side}"] == _reversals(r.angle_deg[w, i])


def test_summary_names_are_appended():
    assert SUMMARY[14:20] == (
        "settle_error_min_left_deg", "settle_error_min_right_deg",
        "settle_error_max_left_deg", "settle_error_max_right_deg",
        "settle_reversals_left", "settle_reversals_right")
    assert SUMMARY[:2] == ("max_abs_controller_left_pct", "max_abs_controller_right_pct")


@pytest.mark.parametrize(("kw", "p2p", "reversals"), [
    # Kc = 3.5 and 4 settle inside the encoder's 1 deg: no error, no motion after 13 s
    ({"lab": LabParams(kc=3.5)}, (0.0, 0.0), (0, 0)),
    ({"lab": LabParams(kc=4.0)}, (0.0, 0.0), (0, 0)),
    # Kc = 60 limit-cycles over +/-1 deg (command +/-60 %), Kc = 200 over +/-2 deg (+/-100 %)
    ({"lab": LabParams(kc=60.0)}, (2.0, 2.0), (44, 44)),
    ({"lab": LabParams(kc=200.0)}, (4.0, 4.0), (52, 54)),
])
def test_settling_window_on_the_built_in_robot(kw, p2p, reversals):
    r = simulate(_cfg(**kw))
    _check_against_traces(r, 13.0)
    s = r.summary
    assert (s["settle_error_max_left_deg"] - s["settle_error_min_left_deg"],
            s["settle_error_max_right_deg"] - s["settle_error_min_right_deg"]) == p2p
    assert (s["settle_reversals_left"], s["settle_reversals_right"]) == reversals


def test_open_loop_inverse_as_error_feedback_chatters_by_one_degree():
    c = open_loop_inverse(6.95, 0.095, 0.02, 0.005)
    ce = discrete_tf(c.num, c.den, on="error")
    r = simulate(_cfg(controller_left=ce, controller_right=ce))
    _check_against_traces(r, 13.0)
    s = r.summary
    assert (s["settle_error_min_left_deg"], s["settle_error_max_left_deg"]) == (-1.0, 0.0)
    assert (s["settle_reversals_left"], s["settle_reversals_right"]) == (132, 132)


def test_disabled_or_empty_window_gives_nan_and_no_reversals():
    for cfg in (SimConfig(mode="closed-loop", duration_s=2.0),  # default: disabled (inf)
                SimConfig(mode="closed-loop", duration_s=2.0, settle_window_start_s=2.5)):
        s = simulate(cfg).summary
        for side in ("left", "right"):
            assert math.isnan(s[f"settle_error_min_{side}_deg"])
            assert math.isnan(s[f"settle_error_max_{side}_deg"])
            assert s[f"settle_reversals_{side}"] == 0.0
    # a window of one sample (the last): min == max, no increment to reverse
    r = simulate(SimConfig(mode="closed-loop", duration_s=2.0, settle_window_start_s=2.0))
    e = r.ref_deg[-1] - r.angle_deg[-1]
    assert r.summary["settle_error_min_left_deg"] == r.summary["settle_error_max_left_deg"] == e[0]
    assert r.summary["settle_reversals_left"] == 0.0


def test_window_over_the_triangle_counts_its_turns():
    # from 0 s the triangle turns at 3, 6, 9 and 12 s: at least four reversals per wheel
    r = simulate(_cfg(lab=LabParams(kc=4.0)).replace(settle_window_start_s=0.0))
    _check_against_traces(r, 0.0)
    assert r.summary["settle_reversals_left"] >= 4


def test_batch_without_traces_reports_the_window():
    b = simulate_batch(_cfg(), {"Kc": [4.0, 60.0]}, traces=False)
    np.testing.assert_array_equal(b.summary_of("settle_error_max_left_deg")
                                  - b.summary_of("settle_error_min_left_deg"), [0.0, 2.0])
    np.testing.assert_array_equal(b.summary_of("settle_reversals_right"), [0.0, 44.0])
    b2 = simulate_batch(_cfg(lab=LabParams(kc=60.0)), {"settle_window_start_s": [13.0, 99.0]},
                        traces=False)
    assert b2.summary_of("settle_reversals_left")[0] == 44.0
    assert math.isnan(b2.summary_of("settle_error_min_left_deg")[1])


def test_window_is_packed_validated_and_round_tripped(tmp_path):
    assert pack_params(_cfg())[PARAM_NAMES.index("settle_window_start_s")] == 13.0
    assert math.isinf(pack_params(SimConfig())[PARAM_NAMES.index("settle_window_start_s")])
    for bad in (-1.0, math.nan, "13"):
        with pytest.raises(ParameterError, match=r"^settle_window_start_s = .*: must be a number "
                           r">= 0 \(inf: no settling window\)$"):
            SimConfig(settle_window_start_s=bad)
    d = SimConfig().to_dict()
    assert d["sim"]["settle_window_start_s"] is None
    json.dumps(d, allow_nan=False)
    assert math.isinf(SimConfig.from_dict(d).settle_window_start_s)
    r = simulate(_cfg(lab=LabParams(kc=60.0)))
    csv_path, side = r.write_csv(tmp_path / "run.csv")
    meta = json.loads(side.read_text())
    assert meta["sim"]["settle_window_start_s"] == 13.0
    assert meta["provenance"]["summary"]["settle_reversals_left"] == 44.0
    back = SimResult.read_csv(csv_path)
    assert back.config.settle_window_start_s == 13.0
    assert back.config.to_dict() == r.config.to_dict()
    again = simulate(back.config).summary
    assert again.keys() == r.summary.keys()
    np.testing.assert_array_equal(list(again.values()), list(r.summary.values()))
