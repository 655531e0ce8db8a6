"""Results of simulation runs, and their CSV files with a parameter sidecar.

A run's CSV has one row per sample and the columns of :data:`CSV_COLUMNS` (wheel and unit in
every name). Beside ``NAME.csv`` the sidecar ``NAME.params.json`` holds the full configuration
and the library versions, so ``SimResult.read_csv`` (or ``ev3drive simulate --params
NAME.params.json``) reproduces the run from the output folder alone.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ev3drive.display import Item, PlotMixin, Summary, freq, ms, num, pair
from ev3drive.encoding import finite_or_none
from ev3drive.errors import Ev3DriveError
from ev3drive.io.output import versions
from ev3drive.sim.channels import CHANNELS, SUMMARY
from ev3drive.sim.config import SimConfig

__all__ = ["SimResult", "BatchResult", "CSV_COLUMNS"]

#: Columns of a run's CSV file, in order.
CSV_COLUMNS: tuple[str, ...] = ("time_s", *CHANNELS)
_CH = {name: i for i, name in enumerate(CHANNELS)}


def _pair(traces: np.ndarray, stem: str, unit: str) -> np.ndarray:
    return traces[..., [_CH[f"{stem}_left_{unit}"], _CH[f"{stem}_right_{unit}"]]]


def _controller_text(config: SimConfig) -> str:
    """What drives the motors, in the lab's words (the mode's default or the given controller)."""
    lab = config.lab
    left, right = config.controller_left, config.controller_right
    if left is None and right is None:
        if config.mode == "identify":
            return f"Vm {lab.vm_pct:g} % at {freq(lab.sq_wave_freq_hz)}"
        if config.mode == "open-loop":
            return f"C_OL from Km0 {lab.km0:g}, Tm0 {lab.tm0_s:g} s, To {lab.to_s:g} s"
        return f"Kc {lab.kc:g}"
    if left != right:
        return "a controller per wheel"
    c = left if left is not None else right
    assert c is not None
    if len(c.num) == 1 and len(c.den) == 1 and c.input == "error":
        return f"Kc {c.num[0] / c.den[0]:g}"
    return f"C(z) of order {max(len(c.num), len(c.den)) - 1} on the {c.input}"


@dataclass(frozen=True, eq=False, repr=False)
class SimResult(Summary, PlotMixin):
    """One run of the detailed robot.

    ``repr`` and the notebook table give the scenario and the run's summary figures;
    ``.plot()`` draws the lab's scopes (``"angles"``, ``"commands"``, ``"xy"``).

    Attributes
    ----------
    config : SimConfig
        What produced it.
    time_s : ndarray, shape (K,)
        Sample times ``0, Ts, ..., duration``.
    traces : ndarray, shape (K, len(CHANNELS))
        All channels; the properties below are views of it, columns ``[left, right]``.
    summary : dict of str to float
        Per-run figures computed in the loop (:data:`ev3drive.engine.SUMMARY`).
    """

    config: SimConfig
    time_s: np.ndarray
    traces: np.ndarray
    summary: dict[str, float]

    @classmethod
    def from_traces(cls, config: SimConfig, traces: np.ndarray, summary: np.ndarray
                    ) -> SimResult:
        """Wrap engine output."""
        t = config.sample_times()  # k Ts, or the schedule of a timing model
        return cls(config, t, traces, dict(zip(SUMMARY, map(float, summary), strict=True)))

    def _summary(self, name: str) -> float:
        return self.summary.get(name, math.nan)

    def _wheels(self, stem: str) -> str:
        return pair([self._summary(stem.format(w)) for w in ("left", "right")])

    def _summary_items(self) -> list[Item]:
        c = self.config
        items = [Item("mode", c.mode + (" + disturbance" if c.disturbance else ""), False),
                 Item("controller", _controller_text(c), False),
                 Item("run", f"{c.duration_s:g} s at Ts {ms(c.lab.ts_s)}", False),
                 Item("peak controller output", self._wheels("max_abs_controller_{}_pct") + " %")]
        if c.mode != "identify":
            items.append(Item("max error", self._wheels("max_abs_error_{}_deg") + " deg"))
        items.append(Item("final x", f"{self._summary('final_x_m'):.3f} m, heading "
                                     f"{self._summary('final_heading_deg'):.1f} deg"))
        if self._summary("diverged") == 1.0:
            items.append(Item("DIVERGED at", f"{num(self._summary('diverged_at_s'))} s"))
        return items

    def _detail_items(self) -> list[Item]:
        c = self.config
        return [
            Item("wheels", "per-wheel values are left/right"),
            Item("samples", f"{self.time_s.size}"),
            Item("model block G(s)", f"Km {c.lab.km:g}, Tm {c.lab.tm_s:g} s"),
            Item("computation delay", f"{c.delay_samples} samples"),
            Item("RMS error", self._wheels("rms_error_{}_deg") + " deg"),
            Item("first saturation", self._wheels("first_saturation_{}_s") + " s (nan: never)"),
            Item("final y", f"{self._summary('final_y_m'):.3f} m"),
        ]

    @property
    def stem(self) -> str:
        """File stem of the run: its mode, plus ``-disturbance`` when SW5 is up."""
        return self.config.mode + ("-disturbance" if self.config.disturbance else "")

    def summary_json(self) -> dict[str, float | None]:
        """:attr:`summary` with NaN (e.g. "never saturated") and inf as None, for strict JSON."""
        return {k: finite_or_none(v) for k, v in self.summary.items()}

    def channel(self, name: str) -> np.ndarray:
        """Return one channel by its CSV name (e.g. ``"angle_left_deg"``)."""
        if name not in _CH:
            raise Ev3DriveError(f"unknown channel {name!r}; known: {list(CHANNELS)}")
        return self.traces[:, _CH[name]]

    @property
    def ref_deg(self) -> np.ndarray:
        """Angle reference (deg), shape (K, 2)."""
        return _pair(self.traces, "ref", "deg")

    @property
    def controller_pct(self) -> np.ndarray:
        """Controller output before rounding and saturation (%), shape (K, 2)."""
        return _pair(self.traces, "controller", "pct")

    @property
    def command_pct(self) -> np.ndarray:
        """Integer, saturated command applied over ``[t_k, t_k + Ts)`` (%), shape (K, 2)."""
        return _pair(self.traces, "command", "pct")

    @property
    def angle_deg(self) -> np.ndarray:
        """Encoder angle (deg; integer when quantising), shape (K, 2)."""
        return _pair(self.traces, "angle", "deg")

    @property
    def model_angle_deg(self) -> np.ndarray:
        """G(s) = Km/(s(Tm s+1)) with the lab's Km, Tm driven by the same command, (K, 2)."""
        return _pair(self.traces, "model_angle", "deg")

    @property
    def voltage_v(self) -> np.ndarray:
        """Average voltage applied to each motor (V), shape (K, 2)."""
        return _pair(self.traces, "voltage", "v")

    @property
    def x_m(self) -> np.ndarray:
        """Robot x position (m)."""
        return self.traces[:, _CH["x_m"]]

    @property
    def y_m(self) -> np.ndarray:
        """Robot y position (m)."""
        return self.traces[:, _CH["y_m"]]

    @property
    def heading_deg(self) -> np.ndarray:
        """Robot heading (deg, counter-clockwise positive)."""
        return self.traces[:, _CH["heading_deg"]]

    @property
    def battery_v(self) -> np.ndarray:
        """Battery terminal voltage (V)."""
        return self.traces[:, _CH["battery_v"]]

    def write_csv(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``path`` (CSV) and its sidecar ``*.params.json``; return both paths."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = np.column_stack([self.time_s, self.traces])
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_COLUMNS)
            for row in data:
                w.writerow([f"{v:.10g}" for v in row])
        side = sidecar_path(path)
        meta = {**self.config.to_dict(), "versions": versions(),
                "provenance": {"summary": self.summary_json(),
                               "csv": path.name}}
        side.write_text(json.dumps(meta, indent=2, sort_keys=True, allow_nan=False) + "\n")
        return path, side

    @classmethod
    def read_csv(cls, path: str | Path) -> SimResult:
        """Read a CSV written by :meth:`write_csv` (with its sidecar)."""
        path = Path(path)
        side = sidecar_path(path)
        if not side.exists():
            raise Ev3DriveError(f"{path}: sidecar {side.name} with the parameters is missing")
        with path.open(newline="") as fh:
            header = next(csv.reader(fh))
        if tuple(header) != CSV_COLUMNS:
            raise Ev3DriveError(f"{path}: columns {header} are not ev3drive's {CSV_COLUMNS}")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        meta = json.loads(side.read_text())
        summary = {k: (np.nan if v is None else v)
                   for k, v in meta.get("provenance", {}).get("summary", {}).items()}
        # ev3drive's own sidecar: the run was validated when it ran, perhaps with
        # allow_implausible, so reading it back must not refuse what it holds
        config = SimConfig.from_dict(meta, allow_implausible=True)
        return cls(config, data[:, 0], data[:, 1:], summary)


def sidecar_path(csv_path: str | Path) -> Path:
    """The parameter sidecar of a run's CSV file: ``NAME.params.json``."""
    p = Path(csv_path)
    return p.with_name(p.stem + ".params.json")


@dataclass(frozen=True, eq=False, repr=False)
class BatchResult(Summary):
    """N runs of one configuration with some parameters varied.

    Attributes
    ----------
    config : SimConfig
        The base configuration.
    variations : dict of str to ndarray
        What was varied, each of length N.
    params : ndarray, shape (N, P_SIZE)
        The flat parameter vector of every run.
    time_s : ndarray, shape (K,)
        Shared sample times.
    traces : ndarray, shape (N, K, len(CHANNELS)), or None
        All channels of every run, if kept.
    summary : ndarray, shape (N, len(SUMMARY))
        Per-run figures (:data:`ev3drive.engine.SUMMARY`).
    """

    config: SimConfig
    variations: dict[str, np.ndarray]
    params: np.ndarray
    time_s: np.ndarray
    traces: np.ndarray | None
    summary: np.ndarray

    @property
    def n_runs(self) -> int:
        """Number of runs."""
        return self.params.shape[0]

    def _summary_items(self) -> list[Item]:
        items = [Item("runs", f"{self.n_runs} runs of {self.config.mode}"
                      + (" + disturbance" if self.config.disturbance else ""), False)]
        names = list(self.variations)
        for k in names[:3]:
            v = np.asarray(self.variations[k], dtype=float)
            items.append(Item(f"varied {k}", f"{k} {num(v.min())}..{num(v.max())}", False))
        if len(names) > 3:
            items.append(Item("varied", f"and {len(names) - 3} more varied", False))
        items.append(Item("traces", "traces kept" if self.traces is not None
                          else "summaries only", False))
        items.append(Item("diverged", str(int(np.count_nonzero(self.diverged)))))
        return items

    def _detail_items(self) -> list[Item]:
        rows = []
        for w in ("left", "right"):
            v = self.summary_of(f"max_abs_controller_{w}_pct")
            v = v[np.isfinite(v)]
            span = f"{num(v.min())}..{num(v.max())} %" if v.size else "n/a"
            rows.append(Item(f"peak controller output, {w}", f"{span} over the runs"))
        return rows

    def _need_traces(self) -> np.ndarray:
        if self.traces is None:
            raise Ev3DriveError("this batch kept no traces; run simulate_batch(traces=True)")
        return self.traces

    @property
    def angle_deg(self) -> np.ndarray:
        """Encoder angles, shape (N, K, 2)."""
        return _pair(self._need_traces(), "angle", "deg")

    @property
    def command_pct(self) -> np.ndarray:
        """Applied commands, shape (N, K, 2)."""
        return _pair(self._need_traces(), "command", "pct")

    @property
    def controller_pct(self) -> np.ndarray:
        """Controller outputs before rounding and saturation, shape (N, K, 2)."""
        return _pair(self._need_traces(), "controller", "pct")

    @property
    def ref_deg(self) -> np.ndarray:
        """References, shape (N, K, 2)."""
        return _pair(self._need_traces(), "ref", "deg")

    @property
    def model_angle_deg(self) -> np.ndarray:
        """Green-block model angles, shape (N, K, 2)."""
        return _pair(self._need_traces(), "model_angle", "deg")

    @property
    def diverged(self) -> np.ndarray:
        """Which runs diverged (left the plausible range), boolean, shape (N,)."""
        return self.summary[:, SUMMARY.index("diverged")] != 0.0

    def summary_of(self, name: str) -> np.ndarray:
        """One summary column (e.g. ``"max_abs_controller_left_pct"``), shape (N,)."""
        if name not in SUMMARY:
            raise Ev3DriveError(f"unknown summary {name!r}; known: {list(SUMMARY)}")
        return self.summary[:, SUMMARY.index(name)]

    def run(self, i: int) -> SimResult:
        """Run ``i`` as a :class:`SimResult` (its config is the base config; see ``params``)."""
        tr = self._need_traces()
        return SimResult(self.config, self.time_s, tr[i],
                         dict(zip(SUMMARY, map(float, self.summary[i]), strict=True)))
