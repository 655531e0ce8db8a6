"""The pass rate of proportional feedback over a Kc x Ts x delay grid, on the certificate's
engine (``ev3drive map``): every cell runs the same robots of a population."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.errors import ParameterError
from ev3drive.model.params import LabParams, RobotParams
from ev3drive.validate.population import RobotPopulation, default_population
from ev3drive.validate.runner import (
    DEFAULT_CHUNK,
    MAX_CERT_ROBOTS,
    SPECS,
    Design,
    chunk_spans,
    run_chunk,
    worst_robots,
)
from ev3drive.validate.store import concat_rows

__all__ = ["MAX_MAP_CELLS", "PassRateMap", "pass_rate_map"]

#: The largest map grid accepted (cells), and the largest total of robot runs.
MAX_MAP_CELLS = 10_000


@dataclass(frozen=True)
class PassRateMap:
    """Pass rate and worst spec values of the feedback gain over a Kc x Ts x delay grid.

    Every cell runs the same robots (the same seed), so cells differ by the design only.

    Attributes
    ----------
    kc, ts_s : ndarray
        The grid's gains (%/deg) and sample periods (s).
    delays : tuple of int
        Computation delays, samples.
    robots, seed : int
    failed : ndarray of int, shape (delays, ts, kc)
        Failed robots per cell.
    worst : dict of str to ndarray
        Per spec, the worst robot's measured value per cell (same shape).
    limits : dict of str to float
        Per spec, the limit (the same in every cell).
    population : RobotPopulation
    """

    kc: np.ndarray
    ts_s: np.ndarray
    delays: tuple[int, ...]
    robots: int
    seed: int
    failed: np.ndarray
    worst: dict[str, np.ndarray]
    limits: dict[str, float]
    population: RobotPopulation

    @property
    def pass_rate(self) -> np.ndarray:
        """Fraction of the robots that pass every spec, per cell."""
        return 1.0 - self.failed / self.robots

    @property
    def feasible(self) -> np.ndarray:
        """Cells where every robot passed."""
        return self.failed == 0

    def rows(self) -> list[dict[str, Any]]:
        """One row per cell (the CSV's), delay-major, then Ts, then Kc."""
        out = []
        for d, delay in enumerate(self.delays):
            for t, ts in enumerate(self.ts_s):
                for k, kc in enumerate(self.kc):
                    row = {"kc": float(kc), "ts_s": float(ts), "delay": delay,
                           "robots": self.robots, "failed": int(self.failed[d, t, k]),
                           "pass_rate": float(self.pass_rate[d, t, k])}
                    row.update({f"worst_{s}": float(self.worst[s][d, t, k]) for s in SPECS})
                    out.append(row)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready map (grid, counts, worst values, limits, population)."""
        return {"kind": "ev3drive.map", "kc": self.kc.tolist(), "ts_s": self.ts_s.tolist(),
                "delays": list(self.delays), "robots": self.robots, "seed": self.seed,
                "failed": self.failed.tolist(), "pass_rate": self.pass_rate.tolist(),
                "feasible": self.feasible.tolist(),
                "worst": {s: v.tolist() for s, v in self.worst.items()},
                "limits": self.limits, "population": self.population.to_dict(),
                "axes": "[delay][ts][kc]"}

    def require_increasing_axes(self, name: str = "map") -> None:
        """Refuse a map whose gains or periods do not increase: its cells are drawn between
        neighbours (:func:`ev3drive.plots.certmap.cell_edges`), so such a map has no picture.

        Raises
        ------
        ParameterError
            Naming ``name`` and the axis.
        """
        for axis, v in (("kc", self.kc), ("ts_s", self.ts_s)):
            if v.size > 1 and not np.all(np.diff(v) > 0):
                raise ParameterError(f"{name} {axis}", str(v.tolist())[:60],
                                     "must increase (as `ev3drive map --kc lo:hi:n` writes it)")

    def design_ts_row(self, ts_s: float | None) -> int | None:
        """The index of ``ts_s`` among the grid's periods, or ``None`` if it is not one.

        The periods are compared to a relative 1e-9, so a period written by ``lo:hi:n``
        (``numpy.linspace``, which may land a last bit off) still matches the lab's value.
        """
        if ts_s is None:
            return None
        hits = np.flatnonzero(np.isclose(self.ts_s, float(ts_s), rtol=1e-9, atol=0.0))
        return int(hits[0]) if hits.size else None

    def design_on_grid(self, kc: float | None, ts_s: float | None) -> bool:
        """Whether the design ``(kc, ts_s)`` lies on the grid: ``ts_s`` one of its periods and
        ``kc`` within the span of its gains (the figure marks it there)."""
        if kc is None or self.design_ts_row(ts_s) is None:
            return False
        return bool(self.kc.min() * (1 - 1e-9) <= kc <= self.kc.max() * (1 + 1e-9))

    def summary(self, kc: float | None = None, ts_s: float | None = None) -> dict[str, Any]:
        """The map in a few numbers, and where a design lies on it (what the report states).

        Parameters
        ----------
        kc : float, optional
            The design's gain, %/deg (``None``: no gain to place, e.g. none was feasible).
        ts_s : float, optional
            The design's sample period, s.

        Returns
        -------
        dict
            JSON-ready: ``n_kc``, ``n_ts``, ``cells`` (over every delay), ``kc_min``,
            ``kc_max``, ``ts_min_s``, ``ts_max_s``, ``delays``, ``robots``, ``seed``,
            ``population`` (its description) and ``population_parameters`` (how many
            parameters vary); ``all_pass_cells`` (cells where every robot passes) and
            ``all_pass_fraction`` (of ``cells``); ``design_kc``, ``design_ts_s``,
            ``design_ts_row`` (:meth:`design_ts_row`), ``design_on_grid``
            (:meth:`design_on_grid`) and ``design_all_pass``: at the design's period without
            delay, ``{"cells", "kc_min", "kc_max"}`` of the cells where every robot passes
            (``kc_min``/``kc_max`` ``None`` when there is none), or ``None`` when the map has
            no such row (another period, or no delay 0).
        """
        n_ok = int(self.feasible.sum())
        row = self.design_ts_row(ts_s)
        at_design: dict[str, Any] | None = None
        if row is not None and 0 in self.delays:
            ok = self.kc[self.feasible[self.delays.index(0), row]]
            at_design = {"cells": int(ok.size),
                         "kc_min": float(ok.min()) if ok.size else None,
                         "kc_max": float(ok.max()) if ok.size else None}
        return {"n_kc": int(self.kc.size), "n_ts": int(self.ts_s.size),
                "cells": int(self.failed.size), "kc_min": float(self.kc.min()),
                "kc_max": float(self.kc.max()), "ts_min_s": float(self.ts_s.min()),
                "ts_max_s": float(self.ts_s.max()), "delays": list(self.delays),
                "robots": self.robots, "seed": self.seed,
                "population": self.population.description,
                "population_parameters": len(self.population.parameters),
                "all_pass_cells": n_ok, "all_pass_fraction": n_ok / self.failed.size,
                "design_kc": None if kc is None else float(kc),
                "design_ts_s": None if ts_s is None else float(ts_s),
                "design_ts_row": row, "design_on_grid": self.design_on_grid(kc, ts_s),
                "design_all_pass": at_design}

    @classmethod
    def from_dict(cls, data: Any, name: str = "map") -> PassRateMap:
        """Read a map back from :meth:`to_dict` (the ``map.json`` of ``ev3drive map --out``).

        The grid, counts and worst values are checked against each other; the derived
        ``pass_rate`` and ``feasible`` are recomputed from ``failed``, not trusted.

        Parameters
        ----------
        data : dict
            The parsed JSON.
        name : str
            What to call the map in messages (its file name).

        Raises
        ------
        ParameterError
            Naming ``name`` and the field: not an ``ev3drive.map`` document, a missing field,
            an axis that is not a list of positive numbers, an array of the wrong shape, a
            count outside ``[0, robots]``, or a bad population.
        """
        if not isinstance(data, dict):
            raise ParameterError(name, type(data).__name__, "must be a JSON object (map.json)")
        kind = data.get("kind")
        if kind != "ev3drive.map":
            raise ParameterError(f"{name} kind", kind, "is not 'ev3drive.map': not a map "
                                 "written by `ev3drive map --out DIR`")
        for key in ("kc", "ts_s", "delays", "robots", "seed", "failed", "worst", "limits",
                    "population"):
            if key not in data:
                raise ParameterError(f"{name} {key}", None, "is missing")

        def axis(key: str) -> np.ndarray:
            v = data[key]
            if (not isinstance(v, list) or not v or len(v) > MAX_MAP_CELLS
                    or not all(isinstance(x, int | float) and not isinstance(x, bool)
                               and math.isfinite(x) and x > 0 for x in v)):
                raise ParameterError(f"{name} {key}", str(v)[:60],
                                     "must be a non-empty list of positive numbers")
            return np.asarray(v, dtype=float)

        kcs, tss = axis("kc"), axis("ts_s")
        delays = data["delays"]
        if (not isinstance(delays, list) or not delays or len(set(map(repr, delays))) != len(delays)
                or not all(d in (0, 1) and not isinstance(d, bool) for d in delays)):
            raise ParameterError(f"{name} delays", str(delays)[:60], "must list 0 and/or 1 once")
        robots, seed = data["robots"], data["seed"]
        for key, v in (("robots", robots), ("seed", seed)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "robots" else 0):
                raise ParameterError(f"{name} {key}", v, "must be a whole number"
                                     + (" >= 1" if key == "robots" else " >= 0"))
        shape = (len(delays), tss.size, kcs.size)
        if math.prod(shape) > MAX_MAP_CELLS:
            raise ParameterError(name, math.prod(shape), f"has over {MAX_MAP_CELLS} cells")

        def grid(key: str, v: Any) -> np.ndarray:
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                a = None
            if a is None or a.shape != shape:
                raise ParameterError(f"{name} {key}", str(v)[:60],
                                     f"must be an array [delay][ts][kc] of shape {shape}")
            return a

        failed = grid("failed", data["failed"])
        if not (np.all(failed == np.round(failed)) and np.all((failed >= 0) & (failed <= robots))):
            raise ParameterError(f"{name} failed", str(data["failed"])[:60],
                                 f"must hold whole counts in [0, {robots}]")
        worst_in, limits_in = data["worst"], data["limits"]
        if not isinstance(worst_in, dict) or set(worst_in) != set(SPECS):
            raise ParameterError(f"{name} worst", str(worst_in)[:60], f"must hold {list(SPECS)}")
        if (not isinstance(limits_in, dict) or set(limits_in) != set(SPECS)
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           for v in limits_in.values())):
            raise ParameterError(f"{name} limits", str(limits_in)[:60],
                                 f"must give a number for each of {list(SPECS)}")
        worst = {s: grid(f"worst.{s}", worst_in[s]) for s in SPECS}
        pop = data["population"]
        if not isinstance(pop, dict) or not isinstance(pop.get("parameters"), list):
            raise ParameterError(f"{name} population", str(pop)[:60],
                                 "must be the population's description (its 'parameters')")
        population = RobotPopulation.from_dict(
            {"description": str(pop.get("description", "")), "parameter": pop["parameters"]},
            f"{name} population")
        return cls(kcs, tss, tuple(int(d) for d in delays), robots, seed,
                   failed.astype(np.int64), worst, {s: float(limits_in[s]) for s in SPECS},
                   population)


def pass_rate_map(kc: Sequence[float], ts_s: Sequence[float], delays: Sequence[int], *,
                  robots: int, seed: int = 0, lab: LabParams | None = None,
                  robot: RobotParams | None = None, population: RobotPopulation | None = None,
                  disturbance: bool = False, chunk_size: int = DEFAULT_CHUNK,
                  client: Any = None, threads: int | None = None,
                  on_chunk: Callable[[int, int], None] | None = None) -> PassRateMap:
    """The pass rate of ``Kc`` feedback over a grid, on the certificate's engine.

    Parameters
    ----------
    kc, ts_s : sequence of float
        Gains (%/deg) and sample periods (s) of the grid.
    delays : sequence of int
        Computation delays (0 or 1).
    robots : int
        Robots per cell (drawn once: every cell runs the same robots).
    seed, lab, robot, population, disturbance, chunk_size, client, threads, on_chunk
        As in :func:`~ev3drive.validate.certificate.certify_population`.

    Returns
    -------
    PassRateMap
    """
    from ev3drive.model.controllers import proportional

    lab = lab or LabParams()
    robot = robot or RobotParams()
    population = population or default_population()
    kcs, tss = np.asarray(kc, dtype=float), np.asarray(ts_s, dtype=float)
    delays = tuple(int(d) for d in delays)
    cells = kcs.size * tss.size * len(delays)
    if not 1 <= cells <= MAX_MAP_CELLS:
        raise ParameterError("grid", cells, f"needs 1 to {MAX_MAP_CELLS} cells")
    if isinstance(robots, bool) or not isinstance(robots, int) or robots < 1 \
            or cells * robots > MAX_CERT_ROBOTS:
        raise ParameterError("--robots", robots, f"must be >= 1, and cells x robots at most "
                             f"{MAX_CERT_ROBOTS} ({cells} cells)")
    import dataclasses

    tasks = []
    for d, delay in enumerate(delays):
        for t, ts in enumerate(tss):
            for k, g in enumerate(kcs):
                design = Design("closed-loop", proportional(float(g)),
                                dataclasses.replace(lab, ts_s=float(ts), kc=float(g)), robot,
                                delay, disturbance)
                tasks += [((d, t, k), design, i, s, n) for i, s, n in chunk_spans(robots,
                                                                             chunk_size)]
    parts: dict[tuple[int, int, int], list[tuple[int, dict[str, np.ndarray]]]] = {}
    count = 0

    def finished(cell: tuple[int, int, int], index: int, table: dict[str, np.ndarray]) -> None:
        nonlocal count
        parts.setdefault(cell, []).append((index, table))
        count += 1
        if on_chunk is not None:
            on_chunk(count, len(tasks))

    if client is None:
        for cell, design, i, s, n in tasks:
            finished(cell, i, run_chunk(design, population, seed, i, s, n, threads))
    else:
        from distributed import as_completed

        futures = {client.submit(run_chunk, design, population, seed, i, s, n, threads,
                                 pure=False): (cell, i) for cell, design, i, s, n in tasks}
        for fut in as_completed(futures):
            finished(*futures[fut], fut.result())
    shape = (len(delays), tss.size, kcs.size)
    failed = np.zeros(shape, dtype=np.int64)
    worst = {s: np.empty(shape) for s in SPECS}
    limits: dict[str, float] = {}
    for cell, chunks in parts.items():
        table = concat_rows([tb for _, tb in sorted(chunks, key=lambda c: c[0])])
        failed[cell] = table["robot"].size - np.count_nonzero(table["passed"])
        for s, w in worst_robots(table).items():
            worst[s][cell] = w["measured"]
            limits[s] = w["limit"]
    return PassRateMap(kcs, tss, delays, robots, seed, failed, worst, limits, population)
