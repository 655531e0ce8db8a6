"""The studio's view of a precomputed pass-rate map (``map.json`` of ``ev3drive map --out``).

A map is read and validated by :meth:`ev3drive.validate.passmap.PassRateMap.from_dict` and
drawn on the cells of :func:`ev3drive.plots.certmap.cell_edges` (the design's cell found by
:func:`~ev3drive.plots.certmap.cell_index`), with the outline of
:func:`~ev3drive.plots.certmap.feasible_outline` and the colours of ``map.png`` and colour scale
(:func:`~ev3drive.plots.certmap.pass_rate_colors`, viridis over pass rates 0 to 1), so the page
and the PNG show the same picture. A loaded map
is kept in a small cache under its content's hash, so moving Kc or Ts asks only for the
current design's cell (:func:`map_cell`), not for the file again.
"""

from __future__ import annotations

import hashlib
import json
import threading
from collections import OrderedDict
from typing import Any

from ev3drive.errors import ParameterError
from ev3drive.validate.passmap import PassRateMap

__all__ = ["load_map", "map_cell", "MAX_MAPS"]

#: Maps kept for the page's marker requests (a few pages, a few maps each).
MAX_MAPS = 16
_MAPS: OrderedDict[str, PassRateMap] = OrderedDict()
_LOCK = threading.Lock()


def _view(m: PassRateMap, key: str, name: str) -> dict[str, Any]:
    from ev3drive.plots.certmap import (
        cell_edges,
        feasible_outline,
        pass_rate_colors,
        pass_rate_scale,
    )

    xe, ye = cell_edges(m.kc), cell_edges(m.ts_s * 1e3)
    panels = []
    for d, delay in enumerate(m.delays):
        outline = [[float(xe[x0]), float(ye[y0]), float(xe[x1]), float(ye[y1])]
                   for (x0, y0), (x1, y1) in feasible_outline(m.feasible[d])]
        panels.append({
            "delay": delay, "pass_rate": m.pass_rate[d].tolist(),
            "feasible": m.feasible[d].tolist(), "color": pass_rate_colors(m.pass_rate[d]),
            "outline": outline, "n_feasible": int(m.feasible[d].sum()),
            "cells": int(m.feasible[d].size)})
    return {"key": key, "name": name, "kc": m.kc.tolist(), "ts_ms": (m.ts_s * 1e3).tolist(),
            "kc_edges": xe.tolist(), "ts_edges_ms": ye.tolist(), "robots": m.robots,
            "seed": m.seed, "delays": list(m.delays), "panels": panels,
            "population": m.population.describe(), "colormap": "viridis, pass rate 0 to 1",
            # the colour bar both panels share (rate, colour), as map.png's
            "scale": [[r, c] for r, c in pass_rate_scale()]}


def load_map(text: str, name: str = "map.json") -> dict[str, Any]:
    """Validate a ``map.json``'s text and return the map's view (grid, colours, outline).

    Raises
    ------
    ParameterError
        Naming the file: text that is not JSON, or a document
        :meth:`~ev3drive.validate.passmap.PassRateMap.from_dict` refuses (another kind of
        file, a missing field, arrays of the wrong shape...).
    """
    if not isinstance(text, str):
        raise ParameterError("map", type(text).__name__, "must be the text of map.json")
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ParameterError(f"map {name!r}", "text", f"is not JSON: {str(exc)[:120]}") from None
    m = PassRateMap.from_dict(data, f"map {name!r}")
    m.require_increasing_axes(f"map {name!r}")
    key = hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()[:16]
    with _LOCK:
        _MAPS[key] = m
        _MAPS.move_to_end(key)
        while len(_MAPS) > MAX_MAPS:
            _MAPS.popitem(last=False)
    return _view(m, key, name)


def map_cell(key: str, kc: float, ts_s: float, delay: int) -> dict[str, Any]:
    """The cell of a loaded map that holds the design ``(kc, ts_s, delay)``.

    Returns
    -------
    dict
        ``kc``, ``ts_s``, ``delay`` (the design) and ``cell``: the cell's centre ``kc``,
        ``ts_s``, its ``pass_rate``, ``failed`` robots and ``feasible``; or ``None`` with
        ``reason`` when the design is outside the grid or the map has no panel for ``delay``.

    Raises
    ------
    ParameterError
        For a key no map was loaded under (or one the cache has forgotten: load it again).
    """
    from ev3drive.plots.certmap import cell_edges, cell_index

    with _LOCK:
        m = _MAPS.get(key) if isinstance(key, str) else None
    if m is None:
        raise ParameterError("map key", str(key)[:40], "no such map loaded: load map.json again")
    out: dict[str, Any] = {"key": key, "kc": kc, "ts_s": ts_s, "delay": delay, "cell": None}
    if delay not in m.delays:
        out["reason"] = f"the map has no panel for delay {delay} (it has {list(m.delays)})"
        return out
    k = cell_index(cell_edges(m.kc), kc)
    t = cell_index(cell_edges(m.ts_s * 1e3), ts_s * 1e3)
    if k is None or t is None:
        out["reason"] = (f"Kc = {kc:g}, Ts = {ts_s * 1e3:g} ms is outside the map's grid "
                         f"(Kc {m.kc[0]:g} to {m.kc[-1]:g}, Ts {m.ts_s[0] * 1e3:g} to "
                         f"{m.ts_s[-1] * 1e3:g} ms)")
        return out
    d = m.delays.index(delay)
    out["cell"] = {"kc": float(m.kc[k]), "ts_s": float(m.ts_s[t]),
                   "pass_rate": float(m.pass_rate[d, t, k]),
                   "failed": int(m.failed[d, t, k]), "robots": m.robots,
                   "feasible": bool(m.feasible[d, t, k])}
    return out
