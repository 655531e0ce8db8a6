"""ev3drive.encoding: the one JSON encoder (strict JSON, non-finite as null, canonical bytes)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ev3drive.encoding import dumps, finite_or_none, jsonable

# -- exact expectations --------------------------------------------------------------------------


def test_finite_or_none() -> None:
    assert finite_or_none(1.5) == 1.5
    assert finite_or_none(math.inf) is None and finite_or_none(-math.inf) is None
    assert finite_or_none(math.nan) is None and finite_or_none(None) is None
    assert finite_or_none(np.float64("nan")) is None
    v = finite_or_none(np.float32(0.5))
    assert v == 0.5 and type(v) is float
    assert finite_or_none(3) == 3 and type(finite_or_none(np.int64(3))) is int
    assert finite_or_none(True) is True


@dataclasses.dataclass
class _Plain:
    a: float
    b: tuple[int, ...]


@dataclasses.dataclass
class _WithToDict:
    x: float

    def to_dict(self) -> dict:
        return {"x2": 2 * self.x}


def test_jsonable_exact() -> None:
    data = {
        1: (1.0, math.inf, np.float64(-math.inf), np.nan),
        "arr": np.array([[1.0, np.nan], [np.inf, 2.0]]),
        "ints": np.arange(3, dtype=np.int32),
        "bool": np.bool_(True),
        "plain": _Plain(math.nan, (1, 2)),
        "custom": _WithToDict(1.5),
        "path": Path("a") / "b.csv",
        "set": {3, 1, 2},
        2.5: None,
    }
    assert jsonable(data) == {
        "1": [1.0, None, None, None],
        "arr": [[1.0, None], [None, 2.0]],
        "ints": [0, 1, 2],
        "bool": True,
        "plain": {"a": None, "b": [1, 2]},
        "custom": {"x2": 3.0},
        "path": str(Path("a") / "b.csv"),
        "set": [1, 2, 3],
        "2.5": None,
    }
    assert type(jsonable(np.int64(7))) is int and type(jsonable(np.float32(1))) is float


def test_jsonable_refuses_unknown_types() -> None:
    with pytest.raises(TypeError, match="object"):
        jsonable({"x": object()})
    with pytest.raises(TypeError, match="complex"):
        jsonable(1 + 2j)


def test_dumps_exact() -> None:
    text = dumps({"b": [1, math.nan], "a": {"z": np.float64(0.25), "y": math.inf}})
    assert text == ('{\n  "a": {\n    "y": null,\n    "z": 0.25\n  },\n'
                    '  "b": [\n    1,\n    null\n  ]\n}\n')
    assert dumps([]) == "[]\n"


def test_write_json_and_print_json_use_it(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from ev3drive.apps.cli.app import print_json
    from ev3drive.io.output import write_json

    data = {"k": (np.float64(1.0), math.nan), "a": np.array([1, 2])}
    p = write_json(tmp_path / "sub" / "x.json", data)
    assert p.read_text() == dumps(data)
    print_json(data)
    assert capsys.readouterr().out == dumps(data)


# -- properties ----------------------------------------------------------------------------------

_floats = st.floats(allow_nan=True, allow_infinity=True)
_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**53), 2**53), st.text(max_size=8), _floats,
    _floats.map(np.float64), st.integers(-1000, 1000).map(np.int64),
)
_keys = st.one_of(st.text(max_size=6), st.integers(-50, 50))


def _arrays(draw_floats: st.SearchStrategy) -> st.SearchStrategy:
    return st.lists(draw_floats, min_size=0, max_size=5).map(lambda v: np.array(v, dtype=float))


_values = st.recursive(
    st.one_of(_scalars, _arrays(_floats)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.lists(inner, max_size=4).map(tuple),
        st.dictionaries(_keys, inner, max_size=4),
    ),
    max_leaves=20,
)


def _reference(v):
    """What jsonable should give, computed without it: non-finite -> None, str keys."""
    if isinstance(v, dict):
        return {str(k): _reference(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [_reference(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


@given(_values)
def test_encodes_to_strict_json_and_round_trips(v) -> None:
    text = dumps(v)
    assert text.endswith("\n")
    back = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON: {c}"))
    assert back == _reference(v)  # finite values round-trip exactly, non-finite become null
    assert json.loads(json.dumps(jsonable(v), allow_nan=False)) == back


@given(st.dictionaries(st.text(max_size=6), _scalars, max_size=8),
       st.randoms(use_true_random=False))
def test_key_order_is_canonical(d, rnd) -> None:
    items = list(d.items())
    rnd.shuffle(items)
    assert dumps(dict(items)) == dumps(d)  # insertion order does not matter
    keys = list(json.loads(dumps(d)))
    assert keys == sorted(keys)


@given(_values)
def test_jsonable_is_idempotent(v) -> None:
    once = jsonable(v)
    assert jsonable(once) == once
    assert dumps(once) == dumps(v)


def test_compact_bytes_is_compact_json_with_nulls_for_non_finite_values():
    import json

    from ev3drive.encoding import compact_bytes

    data = {"a": [1.5, float("nan"), float("inf"), None, True, "x\u00e9"], "b": {"c": -0.1}}
    assert json.loads(compact_bytes(data)) == {"a": [1.5, None, None, None, True, "x\u00e9"],
                                               "b": {"c": -0.1}}
    assert b" " not in compact_bytes(data)
    # what orjson does not take goes through jsonable: NumPy scalars, int keys, huge integers
    assert json.loads(compact_bytes({1: np.float64(2.5), "n": np.int64(3)})) == {"1": 2.5, "n": 3}
    assert compact_bytes({"big": 10**30}) == b'{"big":1000000000000000000000000000000}'
