"""Km and Tm across operating conditions, and the ranges the robust design uses.

:func:`run_sweep` runs the identification test on the detailed robot over a grid of test voltage Vm,
square-wave frequency and optionally battery level and robot mass (the batch simulator, one batch
per run length), fits every run (:func:`ev3drive.ident.identify`) and reduces the fits to
:class:`~ev3drive.params.ModelRanges`:

* ``km_min``/``km_max``, ``tm_min_s``/``tm_max_s``: the extremes of the per-wheel estimates over
  all points (both wheels: the design must hold for either);
* ``km0``/``tm0_s``: the median over points of the shared (minimax) pair.

Every run lasts at least ``min_duration_s`` and ``min_periods`` periods of its square wave. The
fits hold the delay at 0 by default, so the ranges are those of the delay-free G(s) the design
step uses. :meth:`SweepResult.ranges_document` is the ``ranges.json`` file: the ranges plus the
provenance (grid, rule, robot, versions) that produced them.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ev3drive.display import Item, PlotMixin, Summary, freq, num, span
from ev3drive.encoding import finite_or_none
from ev3drive.errors import ParameterError, check_positive, check_range
from ev3drive.ident.data import IdentData
from ev3drive.ident.fit import IdentResult, identify
from ev3drive.io.output import versions, write_json
from ev3drive.model.params import LabParams, ModelRanges, RobotParams, default_robot, to_dict

__all__ = [
    "DEFAULT_VM_PCT",
    "DEFAULT_FREQ_HZ",
    "NOMINAL_RULE",
    "RANGE_RULE",
    "SweepPoint",
    "SweepResult",
    "run_sweep",
    "ProgressCallback",
]

#: Default test voltages, % (the issue's 10-80 %).
DEFAULT_VM_PCT: tuple[float, ...] = (10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0)
#: Default square-wave frequencies, Hz (1/12 to 2 Hz).
DEFAULT_FREQ_HZ: tuple[float, ...] = (1 / 12, 1 / 6, 1 / 3, 1.0, 2.0)
NOMINAL_RULE = "km0, tm0_s: median over sweep points of the shared (minimax) pair"
RANGE_RULE = "min/max over sweep points and wheels of the per-wheel least-squares estimates"

#: ``progress(done, total, message)``, called after each batch simulation and each fit.
ProgressCallback = Callable[[int, int, str], None]


@dataclass(frozen=True, eq=False, repr=False)
class SweepPoint(Summary):
    """One operating condition and its identification.

    Attributes
    ----------
    vm_pct, freq_hz, battery_v, mass_kg : float
        The condition: test voltage (%), square-wave frequency (Hz), battery open-circuit
        voltage (V), robot mass (kg).
    duration_s : float
        Length of the run.
    result : IdentResult
        Per-wheel fits and the shared pair.
    """

    vm_pct: float
    freq_hz: float
    battery_v: float
    mass_kg: float
    duration_s: float
    result: IdentResult = field(repr=False)

    def _summary_items(self) -> list[Item]:
        ws = self.result.wheels
        return [Item("condition", f"Vm {self.vm_pct:g} % at {freq(self.freq_hz)}", False),
                Item("battery", f"{self.battery_v:g} V"), Item("mass", f"{self.mass_kg:g} kg"),
                Item("Km", "/".join(f"{w.km:.3g}" for w in ws)),
                Item("Tm", "/".join(f"{w.tm_s:.3g}" for w in ws) + " s"),
                Item("fit", "/".join(f"{w.fit_pct:.1f}" for w in ws) + " %")]

    def row(self) -> dict[str, Any]:
        """Return the table row: the condition, per-wheel Km/Tm/fit and the shared pair."""
        r: dict[str, Any] = {"vm_pct": self.vm_pct, "freq_hz": self.freq_hz,
                             "battery_v": self.battery_v, "mass_kg": self.mass_kg,
                             "duration_s": self.duration_s}
        for w in self.result.wheels:
            r[f"km_{w.wheel}"] = w.km
            r[f"km_se_{w.wheel}"] = finite_or_none(w.km_se)
            r[f"tm_{w.wheel}_s"] = w.tm_s
            r[f"tm_se_{w.wheel}_s"] = finite_or_none(w.tm_se_s)
            r[f"fit_{w.wheel}_pct"] = w.fit_pct
        sh = self.result.shared
        if sh is not None:
            r.update(km_shared=sh.km, tm_shared_s=sh.tm_s, fit_shared_worst_pct=sh.worst_fit_pct)
        return r


@dataclass(frozen=True, eq=False, repr=False)
class SweepResult(Summary, PlotMixin):
    """A sweep: its points, the reduced ranges, and how they were obtained.

    ``repr`` gives the grid and the ranges; ``.plot()`` Km and Tm against Vm and frequency.
    """

    points: tuple[SweepPoint, ...]
    ranges: ModelRanges
    axes: dict[str, tuple[float, ...]]
    robot: RobotParams = field(repr=False)
    lab: LabParams = field(repr=False)
    fit_delay: bool = False
    min_fit_pct: float | None = None
    excluded: tuple[int, ...] = ()

    @property
    def wheels(self) -> tuple[str, ...]:
        """Wheel names."""
        return self.points[0].result.data.wheels

    def _grid(self) -> str:
        a = self.axes
        parts = [span(a["vm_pct"], "%"), span(a["freq_hz"], "Hz", lambda f: freq(f, ""))]
        for key, unit in (("battery_v", "V"), ("mass_kg", "kg")):
            if len(set(a.get(key, ()))) > 1:
                parts.append(span(a[key], unit))
        return " x ".join(parts)

    def _summary_items(self) -> list[Item]:
        r = self.ranges
        return [Item("points", f"{len(self.points)} points over Vm {self._grid()}", False),
                Item("Km", f"{r.km_min:.3g}..{r.km_max:.3g} (nominal {r.km0:.3g})"),
                Item("Tm", f"{r.tm_min_s:.3g}..{r.tm_max_s:.3g} s (nominal {r.tm0_s:.3g} s)"),
                Item("excluded", str(len(self.excluded)))]

    def _detail_items(self) -> list[Item]:
        return [Item("range rule", RANGE_RULE), Item("nominal rule", NOMINAL_RULE),
                Item("delay fitted", str(self.fit_delay)),
                Item("minimum fit", "none" if self.min_fit_pct is None
                     else f"{num(self.min_fit_pct)} %")]

    def table(self) -> list[dict[str, Any]]:
        """Return one row per point (see :meth:`SweepPoint.row`)."""
        return [p.row() for p in self.points]

    def column(self, name: str) -> np.ndarray:
        """Return one table column over the points, e.g. ``"km_left"`` or ``"vm_pct"``."""
        rows = self.table()
        if name not in rows[0]:
            raise ParameterError("column", name, f"unknown; known: {sorted(rows[0])}")
        return np.array([np.nan if r[name] is None else r[name] for r in rows], dtype=float)

    def ranges_document(self) -> dict[str, Any]:
        """Return the ``ranges.json`` document: the ranges and their provenance."""
        return {
            "kind": "ev3drive.model_ranges",
            "schema_version": 1,
            "ranges": dataclasses.asdict(self.ranges),
            "provenance": {
                "method": "sweep of the detailed simulator, least-squares fit of "
                          "G(s) = Km/(s(Tm s+1)) per run (exact ZOH at Ts)",
                "range_rule": RANGE_RULE,
                "nominal_rule": NOMINAL_RULE,
                "shared_criterion": self.points[0].result.shared.criterion
                if self.points[0].result.shared else None,
                "fit_delay": self.fit_delay,
                "min_fit_pct": self.min_fit_pct,
                "excluded_points": list(self.excluded),
                "axes": {k: list(v) for k, v in self.axes.items()},
                "n_points": len(self.points),
                "ts_s": self.lab.ts_s,
                "robot": to_dict(self.robot),
                "versions": versions(),
            },
        }

    def to_dict(self) -> dict[str, Any]:
        """Return the full JSON-ready result: ranges document plus the table."""
        return {**self.ranges_document(), "table": self.table()}

    def write_ranges(self, path: str | Path) -> Path:
        """Write :meth:`ranges_document` to ``path`` (``ranges.json``); the design step reads it
        with :meth:`ModelRanges.from_json`."""
        return write_json(path, self.ranges_document())


def _duration(freq_hz: float, ts_s: float, min_periods: float, min_duration_s: float) -> float:
    d = max(min_duration_s, min_periods / freq_hz)
    n = math.ceil(d / ts_s - 1e-9)
    return round(n * ts_s, 12)


def _axis(name: str, values: Sequence[float] | None, default: float) -> tuple[float, ...]:
    if values is None:
        return (float(default),)
    vals = tuple(check_positive(name, v) for v in values)
    if not vals:
        raise ParameterError(name, [], "needs at least one value")
    return vals


def run_sweep(*, vm_pct: Sequence[float] = DEFAULT_VM_PCT,
          freq_hz: Sequence[float] = DEFAULT_FREQ_HZ,
          battery_v: Sequence[float] | None = None, mass_kg: Sequence[float] | None = None,
          robot: RobotParams | None = None, lab: LabParams | None = None,
          min_periods: float = 2.0, min_duration_s: float = 10.0, fit_delay: bool = False,
          min_fit_pct: float | None = None,
          progress: ProgressCallback | None = None) -> SweepResult:
    """Identify Km, Tm over the grid of conditions and reduce them to ranges.

    Parameters
    ----------
    vm_pct : sequence of float
        Test voltages, % of supply (0 < Vm <= 100).
    freq_hz : sequence of float
        Square-wave frequencies, Hz.
    battery_v : sequence of float, optional
        Battery open-circuit voltages, V (default: the robot's).
    mass_kg : sequence of float, optional
        Robot masses, kg (default: the robot's).
    robot : RobotParams, optional
        The detailed robot (default :func:`default_robot`).
    lab : LabParams, optional
        Lab parameters (``ts_s`` is used; Vm and frequency come from the grid).
    min_periods : float
        Every run lasts at least this many square-wave periods (>= 1.5).
    min_duration_s : float
        And at least this long, s.
    fit_delay : bool
        Fit an input delay per run (default False: ranges of the delay-free G(s)).
    min_fit_pct : float, optional
        Leave points whose worse wheel fits below this (%) out of the ranges (still tabled).
    progress : callable, optional
        ``progress(done, total, message)`` after each simulation batch and each fit.

    Returns
    -------
    SweepResult
    """
    robot = robot or default_robot()
    lab = lab or LabParams()
    vms = tuple(check_range("vm_pct", v, 1e-9, 100.0) for v in vm_pct)
    if not vms:
        raise ParameterError("vm_pct", [], "needs at least one value")
    freqs = _axis("freq_hz", freq_hz, lab.sq_wave_freq_hz)
    for f in freqs:
        if lab.ts_s >= 0.5 / f:
            raise ParameterError("freq_hz", f, f"half its period must exceed Ts = {lab.ts_s} s")
    bats = _axis("battery_v", battery_v, robot.battery.open_circuit_v)
    masses = _axis("mass_kg", mass_kg, robot.body.mass_kg)
    if min_periods < 1.5:
        raise ParameterError("min_periods", min_periods, "must be >= 1.5 (3 level changes)")
    check_positive("min_duration_s", min_duration_s)
    grid = list(itertools.product(vms, freqs, bats, masses))
    total = len(grid)
    done = 0

    from ev3drive.sim.config import SimConfig  # the simulator is only needed here
    from ev3drive.sim.run import simulate_batch

    groups: dict[float, list[int]] = {}
    for i, (_, f, _, _) in enumerate(grid):
        groups.setdefault(_duration(f, lab.ts_s, min_periods, min_duration_s), []).append(i)
    results: dict[int, SweepPoint] = {}
    for dur, idx in sorted(groups.items()):
        cfg = SimConfig(mode="identify", robot=robot, lab=lab, duration_s=dur,
                        disturbance=False)
        pts = np.array([grid[i] for i in idx], dtype=float)
        var: dict[str, np.ndarray] = {"lab.vm_pct": pts[:, 0], "lab.sq_wave_freq_hz": pts[:, 1]}
        if battery_v is not None:
            var["robot.battery.open_circuit_v"] = pts[:, 2]
        if mass_kg is not None:
            var["mass_kg"] = pts[:, 3]
        batch = simulate_batch(cfg, var)
        if progress:
            progress(done, total, f"simulated {len(idx)} runs of {dur:g} s")
        ang, cmd = batch.angle_deg, batch.command_pct
        for j, i in enumerate(idx):
            vm, f, bv, m = grid[i]
            src = f"simulator: Vm={vm:g} %, SqWaveFreq={f:.4g} Hz, battery={bv:g} V, mass={m:g} kg"
            data = IdentData(batch.time_s, cmd[j], ang[j], ("left", "right"), src)
            res = identify(data, fit_delay=fit_delay)
            results[i] = SweepPoint(vm, f, bv, m, dur, res)
            done += 1
            if progress:
                progress(done, total, f"fitted Vm={vm:g} %, f={f:.3g} Hz")
    points = tuple(results[i] for i in range(total))
    ranges, excluded = _reduce(points, min_fit_pct)
    axes = {"vm_pct": vms, "freq_hz": freqs, "battery_v": bats, "mass_kg": masses}
    return SweepResult(points, ranges, axes, robot, lab, fit_delay, min_fit_pct, excluded)


def _reduce(points: Sequence[SweepPoint], min_fit_pct: float | None
            ) -> tuple[ModelRanges, tuple[int, ...]]:
    keep, excluded = [], []
    for i, p in enumerate(points):
        worst = min(w.fit_pct for w in p.result.wheels)
        if min_fit_pct is not None and worst < min_fit_pct:
            excluded.append(i)
        else:
            keep.append(p)
    if not keep:
        raise ParameterError("min_fit_pct", min_fit_pct, "excludes every sweep point")
    km = [w.km for p in keep for w in p.result.wheels]
    tm = [w.tm_s for p in keep for w in p.result.wheels]
    shared = [p.result.shared or p.result.wheels[0] for p in keep]
    km0 = float(np.median([s.km for s in shared]))
    tm0 = float(np.median([s.tm_s for s in shared]))
    ranges = ModelRanges(km0=km0, tm0_s=tm0, km_min=float(min(km)), km_max=float(max(km)),
                         tm_min_s=float(min(tm)), tm_max_s=float(max(tm)))
    return ranges, tuple(excluded)
