"""Tests of ev3drive.symbolic: closed forms against simulation, sensitivities against finite
differences of the numeric transfer functions, and the hand derivations of the handout."""

from __future__ import annotations

import control
import numpy as np
import pytest
import sympy as sp

from ev3drive.analysis import symbolic as sy
from ev3drive.errors import ParameterError

KM0, TM0, TO, KC = 6.95, 0.095, 0.02, 4.0
W = np.array([0.1, 1.0, 5.0, 15.0, 40.0, 200.0])  # rad/s


@pytest.mark.parametrize(("km", "tm"), [(6.95, 0.095), (6.5, 0.12), (7.5, 0.08), (7.0, 0.02),
                                        (5.0, 0.3)])
def test_ol_step_closed_form_matches_simulation(km: float, tm: float) -> None:
    # (7.0, 0.02) is Tm = To: the triple pole case, derived separately.
    # 30 time constants: even the t^2 e^{-t/To} term of the triple-pole case has settled.
    t = np.linspace(0, 30 * max(tm, TO), 1201)
    y = sy.ol_step_numeric(t, km, tm, KM0, TM0, TO)
    g = control.tf([km], [tm, 1, 0])
    c = control.tf([TM0, 1, 0], KM0 * np.array([TO**2, 2 * TO, 1]))
    ref = control.step_response(g * c, T=t).outputs
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-9)
    assert y[-1] == pytest.approx(km / KM0, rel=1e-4)


def test_final_value_and_initial_conditions() -> None:
    step = sy.ol_step_response()
    assert sp.simplify(step.final_value - sy.Km / sy.Km0) == 0
    # T_OL has relative degree 2, so y(0) = y'(0) = 0 (initial value theorem).
    assert sp.simplify(step.time.subs(sy.t, 0)) == 0
    assert sp.simplify(sp.diff(step.time, sy.t).subs(sy.t, 0)) == 0
    # Nominal plant: y(t) = 1 - (1 + t/To) e^{-t/To}, the step response of 1/(To s+1)^2.
    nominal = step.time.subs({sy.Km: sy.Km0, sy.Tm: sy.Tm0})
    assert sp.simplify(nominal - (1 - (1 + sy.t / sy.To) * sp.exp(-sy.t / sy.To))) == 0
    assert "K_{m0}" in step.latex["y(inf)"]


def test_step_numeric_bad_input() -> None:
    with pytest.raises(ParameterError):
        sy.ol_step_numeric(np.array([-1.0]), 7, 0.1, KM0, TM0, TO)
    with pytest.raises(ParameterError):
        sy.ol_step_numeric(np.array([1.0]), 7, 0.1, KM0, TM0, 0.0)


def test_ol_sensitivities_by_hand() -> None:
    # T_OL = Km (Tm0 s+1) / (Km0 (Tm s+1)(To s+1)^2): ln T is ln Km - ln(Tm s+1) + const, so
    # d ln T/dKm = 1/Km and d ln T/dTm = -s/(Tm s+1); at the nominal point Km = Km0, Tm = Tm0.
    ol = sy.ol_relative_sensitivities()
    s = sy.SYMBOLS["s"]
    assert sp.simplify(ol["Km"].nominal - 1 / sy.Km0) == 0
    assert sp.simplify(ol["Tm"].nominal + s / (sy.Tm0 * s + 1)) == 0


def test_cl_sensitivities_by_hand_and_ratio_is_s() -> None:
    # T_CL = Kc Km / (Tm s^2 + s + Kc Km): d ln T/dKm = 1/Km - Kc/(Tm s^2+s+Kc Km) = S/Km and
    # d ln T/dTm = -s^2/(Tm s^2+s+Kc Km) = -s S/(Tm s+1).
    cl = sy.cl_relative_sensitivities()
    s = sy.SYMBOLS["s"]
    s0 = s * (sy.Tm0 * s + 1) / (sy.Tm0 * s**2 + s + sy.Kc * sy.Km0)
    assert sp.simplify(cl["Km"].nominal - s0 / sy.Km0) == 0
    assert sp.simplify(cl["Tm"].nominal + s * s0 / (sy.Tm0 * s + 1)) == 0
    cmp = sy.compare_sensitivities()
    assert cmp.equals_sensitivity == {"Km": True, "Tm": True}
    assert sp.simplify(cmp.nominal_sensitivity - s0) == 0


def _t_ol(km: float, tm: float, s: np.ndarray) -> np.ndarray:
    return km * (TM0 * s + 1) / (KM0 * (tm * s + 1) * (TO * s + 1) ** 2)


def _t_cl(km: float, tm: float, s: np.ndarray) -> np.ndarray:
    g = control.tf([km], [tm, 1, 0])
    return control.feedback(KC * g, 1)(s)


@pytest.mark.parametrize("system", ["ol", "cl"])
def test_sensitivities_against_finite_differences(system: str) -> None:
    # Central differences of the numeric transfer function, relative step 1e-4: truncation
    # O(h^2) ~ 1e-8 relative; rounding ~ 1e-16 / (1e-4 * |sens|) <= 3e-9 even at 0.1 rad/s where
    # the closed-loop sensitivity is only 4e-4. Tolerance 1e-6.
    s = 1j * W
    f = _t_ol if system == "ol" else _t_cl
    rel = sy.ol_relative_sensitivities() if system == "ol" else sy.cl_relative_sensitivities()
    vals = {"Km0": KM0, "Tm0": TM0, "To": TO, "Kc": KC}
    t0 = f(KM0, TM0, s)
    h = 1e-4 * KM0
    fd_km = (f(KM0 + h, TM0, s) - f(KM0 - h, TM0, s)) / (2 * h) / t0
    h = 1e-4 * TM0
    fd_tm = (f(KM0, TM0 + h, s) - f(KM0, TM0 - h, s)) / (2 * h) / t0
    for p, fd in (("Km", fd_km), ("Tm", fd_tm)):
        used = {k: v for k, v in vals.items() if sy.SYMBOLS[k] in rel[p].nominal.free_symbols}
        tf = rel[p].to_tf(used)
        np.testing.assert_allclose(tf(s), fd, rtol=1e-6)


def test_expr_to_tf_errors() -> None:
    e = sy.ol_relative_sensitivities()["Tm"].nominal
    with pytest.raises(ParameterError, match="no number"):
        sy.expr_to_tf(e, {})
    with pytest.raises(ParameterError, match="unknown symbol"):
        sy.expr_to_tf(e, {"Tm0": 0.1, "Xyz": 1.0})
    with pytest.raises(ParameterError):
        sy.expr_to_tf(e, {"Tm0": -0.1})


def test_latex_has_left_hand_sides() -> None:
    for d in (sy.ol_relative_sensitivities(), sy.cl_relative_sensitivities()):
        for p, r in d.items():
            assert r.latex.startswith(r"\left.\frac{1}{T_{")
            assert f"\\partial {sp.latex(sy.SYMBOLS[p])}" in r.latex


_DERIVE = """
import sys
from ev3drive.analysis.derivations import closed_loop_derivation, open_loop_derivation
from ev3drive.encoding import dumps
from ev3drive.model.params import ModelRanges
box = ModelRanges(km0=6.95, tm0_s=0.095, km_min=6.5, km_max=7.4, tm_min_s=0.085, tm_max_s=0.11)
ol = open_loop_derivation(box, 0.02, 0.01, 4.0)
cl = closed_loop_derivation(box, 0.02, 0.01, 4.0)
sys.stdout.write(dumps({"open-loop": ol.data, "closed-loop": cl.data}))
"""


def test_formulas_do_not_depend_on_the_hash_seed() -> None:
    # sympy's term order and polynomial generator ties follow set iteration: before the formulas
    # were canonical, y(t) came out as K (T_m0 - T_m) ... under seeds 0-4 and -K (T_m - T_m0) ...
    # under 5-7. Two processes, two seeds, the same bytes (formulas and the numbers beside them).
    import os
    import subprocess
    import sys

    outs = []
    procs = [subprocess.Popen([sys.executable, "-c", _DERIVE], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONHASHSEED": seed})
             for seed in ("0", "5")]
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        outs.append(out)
    assert '"y(t), t >= 0"' in outs[0]
    assert outs[0] == outs[1]


def test_canonical_form_is_unique() -> None:
    # the two forms apart() returned before, depending on the seed, are one expression now
    a = sy.Km * sy.Tm**2 * (sy.Tm0 - sy.Tm) / (sy.Km0 * (sy.Tm * sy.s + 1))
    b = -sy.Km * sy.Tm**2 * (sy.Tm - sy.Tm0) / (sy.Km0 * (sy.Tm * sy.s + 1))
    assert a != b and sp.simplify(a - b) == 0
    assert sy.canonical(a) == sy.canonical(b)
    assert sy.text(sy.canonical(a + 1)) == sy.text(sy.canonical(1 + b))
    assert sy.latex(sy.canonical(a)) == sy.latex(sy.canonical(b))
