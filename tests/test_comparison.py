"""The comparison of controller families: its verdict (the headline rule) and the one call a
notebook makes for it; the renamed search keeps its old name for one release."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from ev3drive.design.comparison import (
    SLOW_TS_S,
    Comparison,
    compare_families,
    comparison_timings,
    headline,
)
from ev3drive.design.optimise import optimise_family
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs


def _cert(passed: bool, head: float | None, rms: float) -> dict[str, Any]:
    return {"passed": passed, "min_headroom": head, "tracking_rms_deg": rms}


def _row(family: str, certs: list[dict[str, Any]], detailed: Any = None) -> dict[str, Any]:
    row: dict[str, Any] = {"family": family, "optimum": {"certificates": certs}}
    if detailed is not None:
        row["detailed"] = detailed
    return row


P = _row("p", [_cert(True, 0.085, 10.67), _cert(True, 0.005, 11.0)])


def test_a_design_beats_the_best_kc_only_on_margin_and_tracking_at_both_timings() -> None:
    win = _row("2dof", [_cert(True, 0.307, 8.77), _cert(True, 0.292, 9.0)],
               [{"nominal_passed": False, "robots": 9, "robots_failed": 8},
                {"nominal_passed": True}])
    assert headline([P, win]) == (
        "beats the best Kc on the box (linear certificate): 2dof (headroom 30.7 % vs 8.5 %, "
        "tracking RMS 8.77 vs 10.67 deg; at 10 ms with a delay headroom 29.2 % vs 0.5 %; "
        "detailed robot: nominal FAIL 8/9 failed, nominal pass)")
    # each condition alone denies the win: tracking no better, headroom no larger, the
    # second timing without headroom, a failed certificate
    for certs in ([_cert(True, 0.307, 10.67), _cert(True, 0.292, 9.0)],
                  [_cert(True, 0.085, 8.77), _cert(True, 0.292, 9.0)],
                  [_cert(True, 0.307, 8.77), _cert(True, 0.0, 9.0)],
                  [_cert(True, 0.307, 8.77), _cert(False, 0.292, 9.0)]):
        assert headline([P, _row("lead", certs)]) == (
            "no design beats the best Kc (headroom 8.5 %, tracking RMS 10.67 deg) on margin "
            "and tracking while feasible at both timings")
    assert headline([_row("lead", [_cert(True, 0.3, 8.0)] * 2)]) == (
        "no P design in the comparison: nothing to measure the others against")
    # without a P design at the second timing the comparison says so
    p_none = copy.deepcopy(P)
    p_none["optimum"]["certificates"][1]["min_headroom"] = None
    assert "vs no feasible Kc)" in headline([p_none, _row("lead", win["optimum"]
                                                          ["certificates"])])


def test_the_comparison_is_one_call_and_its_verdict_is_the_rule() -> None:
    timings = comparison_timings(FeedbackSpecs())
    assert [(t.ts_s, t.delay_samples) for t in timings] == [(0.005, 0), (SLOW_TS_S, 1)]
    cmp = compare_families(LAB_MODEL_BOX, timings, ["p", "lead"], metric="margin",
                           max_evals=4)
    assert isinstance(cmp, Comparison)
    assert [r.family for r in cmp.rows] == ["p", "lead"]
    assert cmp.best_kc is cmp.rows[0]
    # the P row is the recommendation at each timing on its own
    kcs = [d.kc for d in cmp.best_kc.designs]
    assert kcs[0] != kcs[1]
    data = cmp.to_dict()
    assert data["headline"] == headline(data["designs"]) == cmp.headline
    assert set(cmp.winners) <= {"lead"}
    assert ("lead" in cmp.winners) == cmp.headline.startswith("beats the best Kc")
    assert "detailed" not in data["designs"][0]  # the box alone: no robot was run
    assert len(repr(cmp)) < 200


def test_the_old_name_of_the_search_warns_and_is_the_new_function() -> None:
    import ev3drive
    import ev3drive.design.optimise as mod

    with pytest.warns(DeprecationWarning, match=r"ev3drive\.design\.optimise\.optimise is "
                      r"deprecated .* use ev3drive\.design\.optimise\.optimise_family"):
        assert mod.optimise is optimise_family
    with pytest.warns(DeprecationWarning, match=r"ev3drive\.optimise is deprecated"):
        assert ev3drive.optimise is optimise_family
    assert ev3drive.optimise_family is optimise_family
