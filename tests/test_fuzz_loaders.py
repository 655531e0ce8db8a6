"""A bounded fuzz of every parameter loader: whatever the bytes, only Ev3DriveError escapes.

2000 random byte files per format let ``UnicodeDecodeError`` escape in 1756 of them,
and deep, huge or overflowing files raised RecursionError, OverflowError or MemoryError. Each
format is fuzzed with random bytes and with a soup of its own tokens (which reaches the
parsers, the schema and the .m evaluator rather than stopping at the encoding check), the
whole way to a SimConfig. ``derandomize`` makes the examples the same on every run; warnings
are errors, so no NumPy overflow slips through as a RuntimeWarning.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ev3drive.errors import Ev3DriveError
from ev3drive.io.matlab import evaluate
from ev3drive.io.paramfile import load_param_file
from ev3drive.sim.config import SimConfig

FUZZ = settings(max_examples=300, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])

TOML_TOKENS = ["[lab]\n", "[sim]\n", "[robot.battery]\n", "[robot.left]\n",
               "[[robot.disturbance.pushes]]\n", "[controllers.left]\n", "[signals.test_left]\n",
               "Kc", "Km", "Ts", "Tm", "km", "mode", "disturbance", "duration_s", "substeps",
               "open_circuit_v", "start_s", "num", "den", "kind", "hold_s", " = ", "=", "1",
               "0.005", "-3", "1e12", "1e400", "inf", "nan", "true", '"x"', '"closed-loop"',
               '"3.5"', "[", "]", "{", "}", ",", ".", "\n", " ", "#", "'", '"""', "\x00",
               "\xe9"]
M_TOKENS = ["Km", "Tm", "Ts", "Kc", "Km0", "Tm0", "To", "Ke", "x", "i", "s", " = ", "=", "1",
            "0.5", "7", "1e400", "10", "^", ".^", "*", ".*", "/", "\\", "+", "-", "'", "(",
            ")", "[", "]", "{", "}", ";", ",", ":", "\n", " ", "...", "%", "%{\n", "%}\n",
            "for i = 1:3", "end", "if x", "function y = f(x)", "tf('s')", "tf(", "c2d(",
            "'tustin'", "tfdata(", "'v'", "sind(45)", "cosd(", "sqrt(-1)", "exp(", "pi",
            "Inf", "2i", "true", "plot(", "hold on", "clear all", "[a, b] = ", "zeros(",
            "==", "&", "@", "\x00", "\t"]
JSON_TOKENS = ["{", "}", "[", "]", ",", ":", '"lab"', '"sim"', '"robot"', '"controllers"',
               '"signals"', '"Kc"', '"Km"', '"left"', '"num"', '"den"', '"pushes"',
               '"duration_s"', '"mode"', "1", "-0.5", "1e400", "true", "null", '"x"',
               "NaN", "Infinity", " ", "\n", "9" * 30]

_TOML_VALUES = ["1", "0.005", "-3", "7400", "1e12", "1e400", "inf", "nan", "true", '"x"',
                '"closed-loop"', '"3.5"', "[1.0, -0.5]", "[]", "[[1]]", "{ start_s = 1.0 }",
                '[{ start_s = 2.0, duration_s = 0.5, left_n_m = -0.06 }]', "{}"]
_TOML_KEYS = ["Kc", "Km", "Ts", "Tm", "Vm", "km", "tm_s", "mode", "disturbance", "duration_s",
              "substeps", "delay_samples", "open_circuit_v", "mass_kg", "start_s",
              "duration_s", "left_n_m", "num", "den", "input", "kind", "freq_hz", "hold_s",
              "pushes", "lab", "sim", "x"]
_TOML_HEADERS = ["[lab]", "[sim]", "[robot]", "[robot.battery]", "[robot.body]",
                 "[robot.left]", "[robot.disturbance]", "[[robot.disturbance.pushes]]",
                 "[controllers.left]", "[controllers]", "[signals.test_left]", "[signals]",
                 "[versions]", "[x]"]
#: TOML that parses, so the schema and SimConfig get the examples
TOML_DOCUMENTS = st.lists(
    st.sampled_from(_TOML_HEADERS)
    | st.builds(lambda k, v: f"{k} = {v}", st.sampled_from(_TOML_KEYS),
                st.sampled_from(_TOML_VALUES)),
    max_size=12).map(lambda lines: ("\n".join(lines) + "\n").encode())

_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(
        st.sampled_from(["sim", "lab", "robot", "signals", "controllers", "Km", "Kc", "Ts",
                         "left", "right", "num", "den", "input", "battery", "body",
                         "mass_kg", "disturbance", "pushes", "start_s", "duration_s", "mode",
                         "kind", "hold_s", "x"]), inner, max_size=4),
    max_leaves=20)
JSON_DOCUMENTS = st.dictionaries(
    st.sampled_from(["sim", "lab", "robot", "signals", "controllers", "versions", "x"]),
    _JSON_VALUES, max_size=4)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _load(folder: Path, suffix: str, content: bytes) -> None:
    path = folder / f"fuzz{suffix}"
    path.write_bytes(content)
    try:
        SimConfig.from_dict(load_param_file(path).data)
    except Ev3DriveError:
        pass  # refused with a message: what every bad file must get


def _soup(tokens: list[str]) -> st.SearchStrategy[bytes]:
    return st.lists(st.sampled_from(tokens), max_size=60).map(
        lambda parts: "".join(parts).encode("utf-8"))


pytestmark = pytest.mark.filterwarnings("error")


@pytest.mark.parametrize("suffix", [".toml", ".json", ".m"])
@FUZZ
@given(content=st.binary(max_size=400))
def test_random_bytes_only_ever_raise_ev3drive_errors(folder: Path, suffix: str,
                                                      content: bytes) -> None:
    _load(folder, suffix, content)


@FUZZ
@given(content=_soup(TOML_TOKENS))
def test_toml_token_soup_only_ever_raises_ev3drive_errors(folder: Path, content: bytes) -> None:
    _load(folder, ".toml", content)


@FUZZ
@given(content=TOML_DOCUMENTS)
def test_any_toml_document_only_ever_raises_ev3drive_errors(folder: Path,
                                                           content: bytes) -> None:
    _load(folder, ".toml", content)


@FUZZ
@given(content=_soup(M_TOKENS))
def test_matlab_token_soup_only_ever_raises_ev3drive_errors(folder: Path,
                                                            content: bytes) -> None:
    _load(folder, ".m", content)


@FUZZ
@given(content=_soup(JSON_TOKENS))
def test_json_token_soup_only_ever_raises_ev3drive_errors(folder: Path, content: bytes) -> None:
    _load(folder, ".json", content)


@FUZZ
@given(data=JSON_DOCUMENTS | _JSON_VALUES)
def test_any_json_document_only_ever_raises_ev3drive_errors(folder: Path, data: object) -> None:
    _load(folder, ".json", json.dumps(data).encode())


@FUZZ
@given(text=st.text(max_size=80))
def test_the_expression_evaluator_only_ever_raises_ev3drive_errors(text: str) -> None:
    try:
        evaluate(text, {"Km": 7.0, "v": evaluate("[1 2 3]")})
    except Ev3DriveError:
        pass
