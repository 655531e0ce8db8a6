"""The feasible-region map of a two-parameter family (design.region, design --region)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.design.certify import certify_box
from ev3drive.design.families import LeadLagDesign, family_from_box
from ev3drive.design.region import design_at, feasible_region
from ev3drive.errors import ParameterError
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs

runner = CliRunner()
SPECS = FeedbackSpecs()
# a 4 x 4 grid around the lead rule's design (zero 9.56 rad/s, K 3.62 %/deg) that crosses the
# ramp edge (low K) and the saturation edge (high K, low zero)
LEAD_X = [6.0, 12.0, 24.0, 35.0]
LEAD_Y = [2.9, 3.3, 3.8, 4.6]


@pytest.fixture(scope="module")
def lead_region():
    base = family_from_box("lead", LAB_MODEL_BOX, SPECS)
    return base, feasible_region(base, LAB_MODEL_BOX, SPECS, x_values=LEAD_X,
                                 y_values=LEAD_Y)


def test_lead_region_grid_verdicts(lead_region) -> None:
    _, r = lead_region
    assert (r.x_name, r.y_name) == ("zero_rad_s", "k")
    assert r.feasible.tolist() == [[False, False, False, False],
                                   [False, True, True, True],
                                   [False, True, True, True],
                                   [False, False, True, True]]
    assert r.binding.tolist() == [["ramp"] * 4,
                                  ["saturation", "ramp", "ramp", "ramp"],
                                  ["saturation"] * 4,
                                  ["saturation"] * 4]
    # the low-K row fails the ramp spec by the same amount whatever the zero: spec 2 reads
    # only the DC gain K
    assert np.ptp(r.spec_headroom["ramp"][0]) < 1e-12 and r.headroom[0, 0] < 0


@pytest.mark.parametrize("i,j", [(0, 0), (0, 3), (1, 1), (2, 3), (3, 1), (3, 3), (1, 0)])
def test_region_agrees_with_certify_inside_and_outside(lead_region, i: int, j: int) -> None:
    # certify() with its defaults (5 x 5 grid and the interior search) at the same design
    base, r = lead_region
    d = design_at(base, "zero_rad_s", LEAD_X[j], "k", LEAD_Y[i])
    cert = certify_box(d, LAB_MODEL_BOX, SPECS)
    assert cert.binding == r.binding[i, j]
    assert cert.passed == bool(r.feasible[i, j])
    assert cert.min_headroom == pytest.approx(r.headroom[i, j], abs=1e-9)


def test_edges_name_the_spec_that_closes_the_region(lead_region) -> None:
    _, r = lead_region
    edges = r.edges()
    assert {s: len(e) for s, e in edges.items()} == {"stability": 0, "ramp": 3,
                                                     "saturation": 4}
    for spec, es in edges.items():
        for i, j, i2, j2 in es:
            assert r.feasible[i, j] and not r.feasible[i2, j2]
            assert abs(i - i2) + abs(j - j2) == 1
            assert r.binding[i2, j2] == spec
    doc = r.to_dict()
    assert doc["feasible_points"] == 8 and doc["points"] == 16
    assert doc["binding"] == r.binding.tolist()
    assert doc["best"]["zero_rad_s"] == 35.0 and doc["best"]["k"] == 3.8


def test_lead_keeps_its_pole_zero_ratio_across_the_map(lead_region) -> None:
    base, _ = lead_region
    d = design_at(base, "zero_rad_s", 24.0, "k", 3.3)
    assert isinstance(d, LeadLagDesign) and d.kind == "lead"
    assert d.pole_rad_s / d.zero_rad_s == pytest.approx(base.pole_rad_s / base.zero_rad_s,
                                                        rel=1e-12)
    assert d.k == 3.3 and d.zero_rad_s == 24.0


def test_region_refuses_p_and_bad_grids() -> None:
    p = family_from_box("p", LAB_MODEL_BOX, SPECS)
    with pytest.raises(ParameterError, match="one free parameter"):
        feasible_region(p, LAB_MODEL_BOX, SPECS)
    lead = family_from_box("lead", LAB_MODEL_BOX, SPECS)
    with pytest.raises(ParameterError, match="--grid"):
        feasible_region(lead, LAB_MODEL_BOX, SPECS, grid=1)
    with pytest.raises(ParameterError, match="span"):
        feasible_region(lead, LAB_MODEL_BOX, SPECS, span=0.5)


# --- CLI ---------------------------------------------------------------------------------


def test_cli_region_writes_map_and_data(tmp_path: Path) -> None:
    out = tmp_path / "d"
    r = runner.invoke(app, ["design", "--controller", "2dof", "--region", "--grid", "3",
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir() if p.name != ".ev3drive") == [
        "design.json", "region.json", "region.png"]
    reg = json.loads((out / "region.json").read_text())
    assert reg["family"] == "2dof" and reg["x"]["name"] == "to_s" and reg["y"]["name"] == "kc"
    assert len(reg["x"]["values"]) == 3 and len(reg["headroom"]) == 3
    # the axes run from 1/4 to 4 times the rule's To 0.04 s and Kc 0.5 %/deg
    assert reg["x"]["values"] == pytest.approx([0.01, 0.04, 0.16], rel=1e-12)
    assert reg["y"]["values"] == pytest.approx([0.125, 0.5, 2.0], rel=1e-12)
    # the rule's own point (the grid's centre, up to geomspace's rounding of To and Kc) is
    # the design certified in design.json
    doc = json.loads((out / "design.json").read_text())
    assert reg["headroom"][1][1] == pytest.approx(doc["certificate"]["worst"]["min_headroom"],
                                                  abs=1e-8)
    assert doc["region"]["feasible_points"] == sum(v is not None and v > 0
                                                   for row in reg["headroom"] for v in row)
    text = " ".join(r.stdout.split())
    assert f"every spec holds over the box at {doc['region']['feasible_points']} of 9 points" \
        in text
    assert "region.json, region.png" in text


@pytest.mark.parametrize("args,option,value", [
    (["--controller", "p", "--region"], "--controller", "p"),
    (["--controller", "lead", "--grid", "5"], "--grid", "needs --region"),
    (["--controller", "lead", "--region", "--grid", "1"], "--grid", "1"),
])
def test_cli_region_bad_input_exit_2_nothing_written(tmp_path: Path, args: list[str],
                                                     option: str, value: str) -> None:
    out = tmp_path / "d"
    r = runner.invoke(app, ["design", *args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    msg = " ".join(r.output.split())
    assert option in msg and value in msg, msg
    assert not out.exists() and not list(tmp_path.iterdir())
