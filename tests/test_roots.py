"""``ev3drive.model._roots.brentq``: scipy's compiled Brent without the package scipy.optimize.

The roots must be ``scipy.optimize.brentq``'s to the bit, with its errors, and a command that
solves for roots (``ev3drive design``) must not import ``scipy.optimize`` at all.
"""

from __future__ import annotations

import math
import subprocess
import sys
import unittest.mock

import pytest
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from ev3drive.model import _roots


@pytest.fixture
def standalone(monkeypatch: pytest.MonkeyPatch) -> None:
    """The standalone path even though this test process has scipy.optimize imported (then
    ``_compiled`` would hand over to the package): the same C function, this module's checks."""
    solve = _roots._load()
    assert solve is sys.modules["scipy.optimize._zeros"]._brentq
    monkeypatch.setattr(_roots, "_compiled", lambda: solve)


@settings(max_examples=200, deadline=None)
@given(c=st.floats(-50.0, 50.0), p=st.integers(1, 7), s=st.floats(0.1, 10.0),
       xtol=st.sampled_from([2e-12, 1e-6, 1e-14]), rtol=st.sampled_from([_roots.RTOL, 1e-9]))
def test_the_roots_are_scipys_to_the_bit(c: float, p: int, s: float, xtol: float,
                                         rtol: float) -> None:
    # odd powers around c: flat roots (p > 1) take Brent's bisection steps, p = 1 its secants
    def f(x: float) -> float:
        return math.copysign(abs(x - c) ** p, x - c) * s + 1e-3 * math.sin(x - c)

    a, b = c - 7.3, c + 11.1
    want = scipy.optimize.brentq(f, a, b, xtol=xtol, rtol=rtol)
    solve = _roots._load()
    with unittest.mock.patch.object(_roots, "_compiled", lambda: solve):
        got = _roots.brentq(f, a, b, xtol=xtol, rtol=rtol)
    assert got.hex() == float(want).hex()


def test_the_errors_are_scipys(standalone: None) -> None:
    with pytest.raises(ValueError, match="f\\(a\\) and f\\(b\\) must have different signs"):
        _roots.brentq(lambda x: x * x + 1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match=r"xtol too small \(0 <= 0\)"):
        _roots.brentq(lambda x: x, -1.0, 1.0, xtol=0.0)
    with pytest.raises(ValueError, match="rtol too small"):
        _roots.brentq(lambda x: x, -1.0, 1.0, rtol=1e-20)
    with pytest.raises(ValueError, match="The function value at x=.* is NaN"):
        _roots.brentq(lambda x: math.nan if x > 0.2 else x - 0.5, -1.0, 1.0)
    with pytest.raises(RuntimeError, match="converge"):
        _roots.brentq(lambda x: x ** 3 - 0.1, -1.0, 1.0, maxiter=2)
def test_a_design_never_imports_scipy_optimize() -> None:
    code = """
import sys
from ev3drive.model import _roots
from ev3drive.design.proportional import FeedbackSpecs, design_feedback
from ev3drive.model.params import ModelRanges
design_feedback(ModelRanges(km0=7.0, tm0_s=0.1, km_min=6.5, km_max=7.5, tm_min_s=0.09,
                            tm_max_s=0.11), FeedbackSpecs())
assert _roots._compiled() is not None
print("OPT", "scipy.optimize" in sys.modules)
import scipy.optimize  # loaded afterwards, the package uses the module already loaded
assert scipy.optimize._zeros_py._zeros is sys.modules["scipy.optimize._zeros"]
print("ROOT", scipy.optimize.brentq(lambda x: x * x - 2.0, 0.0, 2.0).hex(),
      _roots.brentq(lambda x: x * x - 2.0, 0.0, 2.0).hex())
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert "OPT False" in lines
    root = next(line for line in lines if line.startswith("ROOT")).split()
    assert root[1] == root[2]


def test_only_scipys_extension_modules_are_loaded_alone() -> None:
    from ev3drive._scipy_ext import load_extension_alone

    assert load_extension_alone("scipy.optimize._zeros") is sys.modules["scipy.optimize._zeros"]
    assert load_extension_alone("scipy.optimize._no_such_module") is None
    with pytest.raises(ValueError, match="not 'numpy.linalg._umath_linalg'"):
        load_extension_alone("numpy.linalg._umath_linalg")
