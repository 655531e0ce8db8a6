"""The one owner of JSON encoding: what every results file, summary and CLI print goes through.

:func:`jsonable` turns results into plain JSON data (non-finite floats become ``None``, which JSON
has no number for), and :func:`dumps` writes it canonically, so the same results give the same
bytes in every process; :func:`compact_bytes` is the compact wire form (the studio's answers).
Base layer: the standard library, NumPy and orjson only.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import orjson

__all__ = ["finite_or_none", "jsonable", "dumps", "compact_bytes"]


def finite_or_none(v: Any) -> Any:
    """Return ``v`` as a Python float, or ``None`` if it is ``inf``, ``-inf`` or ``NaN``.

    ``None`` stays ``None``; ints, bools and other values pass through unchanged (NumPy scalars
    become the matching Python scalar).
    """
    if v is None or isinstance(v, bool):
        return v
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return v


def jsonable(obj: Any) -> Any:
    """Return ``obj`` as plain JSON data: dicts, lists, str, int, float, bool and ``None``.

    Recursively: mapping keys become ``str``; tuples, lists, sets (sorted) and NumPy arrays
    become lists; NumPy scalars become Python scalars; non-finite floats become ``None``;
    dataclasses go through their ``to_dict()`` if they have one, else
    :func:`dataclasses.asdict`; :class:`pathlib.Path` and other ``os.PathLike`` become ``str``.

    Raises
    ------
    TypeError
        For any other type (nothing is silently turned into its ``repr``).
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, float, np.generic)):
        v = finite_or_none(obj)
        if isinstance(v, (bool, int, float, str)) or v is None:
            return v
        raise TypeError(f"not JSON serialisable: NumPy {type(obj).__name__}")
    if isinstance(obj, Mapping):
        return {_key(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return sorted((jsonable(v) for v in obj), key=_sort_key)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        to_dict = getattr(obj, "to_dict", None)
        return jsonable(to_dict() if callable(to_dict) else dataclasses.asdict(obj))
    if hasattr(obj, "__fspath__"):
        return str(obj.__fspath__())
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _key(k: Any) -> str:
    if isinstance(k, str):
        return k
    if isinstance(k, np.generic):
        k = k.item()
    if isinstance(k, (bool, int, float)) or k is None:
        return json.dumps(k)  # as JSON would write it: true, 1, 0.5, null
    return str(k)


def _sort_key(v: Any) -> str:
    return json.dumps(v, sort_keys=True)


def dumps(obj: Any) -> str:
    """Return ``obj`` as canonical JSON text: :func:`jsonable`, keys sorted, 2-space indent,
    strict (no ``NaN``/``Infinity``), with a trailing newline."""
    return json.dumps(jsonable(obj), indent=2, sort_keys=True, allow_nan=False) + "\n"


def compact_bytes(obj: Any) -> bytes:
    """Return ``obj`` as compact JSON bytes (no spaces, keys in their order).

    Plain data (dicts with str keys, lists, str, int, float, bool, ``None``) is encoded by
    orjson directly, a tenth of the standard encoder's time for the studio's 180 kB views;
    it writes non-finite floats as ``null``, as :func:`jsonable` does. Anything else (NumPy
    scalars, dataclasses, non-str keys, integers past 64 bits) goes through :func:`jsonable`.

    Raises
    ------
    TypeError
        For a value :func:`jsonable` refuses.
    """
    try:
        return orjson.dumps(obj)
    except TypeError:
        pass
    data = jsonable(obj)
    try:
        return orjson.dumps(data)
    except TypeError:  # an integer past 64 bits: the standard encoder writes it
        return json.dumps(data, allow_nan=False, separators=(",", ":")).encode()
