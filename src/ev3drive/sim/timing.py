"""When the controller runs: fixed Ts, seeded jitter with gaps, or a real log's sample times.

The simulator's controller runs at sample instants ``t_0 = 0 < t_1 < ...`` and holds its command
in between (:mod:`ev3drive.sim.engine`). On the brick a loop pass does not always fit in Ts:
public ev3dev logs show Python loops on the brick at 4-8 ms a pass with stalls of 100-200 ms,
and the ev3dev sine log of ``tests/data/real_logs`` has a median interval of 5.44 ms and a
longest of 27.5 ms (``ev3drive verify --timing replay:tests/data/real_logs/ev3dev_sine_1pi.txt``). A
:class:`Timing` says how long each pass of the loop takes:

* ``fixed`` (the default): every pass fits in Ts, ``t_k = k Ts``, bit for bit today's runs;
* ``jitter``: pass durations drawn from a normal distribution (mean, standard deviation,
  truncated below at :data:`MIN_INTERVAL_S`), each replaced with probability ``gap_prob`` by a
  gap of ``gap_ms``; a seed makes the schedule reproducible (numpy PCG64);
* ``replay``: the intervals between the time stamps of a real log, repeated from its start if
  the run is longer than the log (a free-running loop's intervals are its pass durations; an
  exported program's are whole multiples of Ts, which replay its own samples).

The instants are what the exported programs (:mod:`ev3drive.export.python_targets`) do with
those durations: sample ``k`` starts at its grid instant ``k Ts`` (the program waits for it),
evaluates the reference at ``k Ts`` and applies its command; when the pass ends after the next
grid instant the program does not catch up: it skips to the first grid sample not yet begun,
``ceil(end / Ts)`` (a pass ending within :data:`DEADLINE_TOL_S` of a grid instant counts as
on time: the rounding of a log's clock). So every instant is ``k Ts`` for the ``k`` the program
runs, and a late pass costs the samples it skips (:func:`grid_samples`).

In a parameter file or a run's sidecar the schedule is the ``sim.timing`` table
(:meth:`Timing.to_params`, read back by :meth:`Timing.from_params` through the schema): a
jittered run's sidecar re-runs the same schedule, and a replay's lists its intervals.

The run keeps its duration: the schedule holds every instant ``<= duration_s``. The controller's
difference equation is not re-derived for the actual interval (the brick's program does not do
that either); the plant and the simplified model integrate over the actual intervals, and so does
the synchronisation layer's integral (:mod:`ev3drive.design.sync`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ev3drive.errors import ParameterError, check_positive

__all__ = ["Timing", "parse_timing", "grid_samples", "TIMING_KINDS", "MIN_INTERVAL_S",
           "MAX_SAMPLES", "DEADLINE_TOL_S", "ON_BRICK_TIMING"]

TIMING_KINDS = ("fixed", "jitter", "replay")
#: Shortest controller interval a jittered schedule draws, s (a loop pass cannot take 0 s).
MIN_INTERVAL_S = 0.5e-3
#: Most sample instants a schedule may hold (a run of 10 minutes at 1 ms).
MAX_SAMPLES = 600_000
#: On-brick loop timing a design is checked under (the workshop's check, export's warning):
#: Python loops on the brick run at 4-8 ms with gaps of 100-200 ms; passes of 6 +/- 1 ms, 1 % of
#: them 150 ms gaps (a pass that overruns Ts skips to the next grid sample, as the exported
#: programs do).
ON_BRICK_TIMING = {"mean_ms": 6.0, "sd_ms": 1.0, "gap_prob": 0.01, "gap_ms": 150.0}
#: A pass that ends within this long after a grid instant is on time, s (a log's time stamps
#: are rounded: whole ms on Pybricks, a float sum on ev3dev2).
DEADLINE_TOL_S = 1e-6


def grid_samples(durations_s: Any, ts_s: float, n_max: int) -> np.ndarray:
    """The grid samples an exported program runs when its passes take ``durations_s``.

    Sample ``k`` starts at ``k Ts``; its pass ends at ``k Ts + d``; the next sample is ``k + 1``
    when that is before ``(k + 1) Ts`` (within :data:`DEADLINE_TOL_S`), else the first grid
    sample not yet begun, ``ceil(end / Ts)`` (no catch-up), the rule of the programs' loop.

    Parameters
    ----------
    durations_s : array_like
        Duration of each pass in turn, s (> 0); at least as many as samples run.
    ts_s : float
        The grid period, s.
    n_max : int
        The last grid sample of the run.

    Returns
    -------
    ndarray of int
        The samples run, from 0, up to ``n_max``.
    """
    d = np.asarray(durations_s, dtype=float)
    out = np.empty(min(d.size, n_max) + 1, dtype=np.int64)
    k, i = 0, 0
    out[0] = 0
    tol = DEADLINE_TOL_S / ts_s
    while k < n_max:
        if i >= d.size:
            raise ParameterError("timing", f"{d.size} durations", "too few for the run")
        end = k + d[i] / ts_s  # in samples: where the pass ends on the grid
        nxt = k + 1 if end <= k + 1 + tol else math.ceil(end - tol)
        if nxt > n_max:
            break
        i += 1
        out[i] = k = nxt
    return out[:i + 1]


#: Longest mean interval, SD and gap a jitter schedule may have, ms: a controller that runs
#: less than once a second is not a sampled loop, and a run of the lab (10 s) still has
#: samples to judge (a mean of 1e5 ms left one instant and no run).
MAX_INTERVAL_MS = 1000.0


@dataclass(frozen=True)
class Timing:
    """The schedule of the controller's sample instants.

    Parameters
    ----------
    kind : {"fixed", "jitter", "replay"}
        See the module docstring.
    mean_ms, sd_ms : float
        ``jitter``: mean and standard deviation of a loop pass's duration, ms.
    gap_prob : float
        ``jitter``: probability that an interval is a gap, in [0, 1).
    gap_ms : float
        ``jitter``: length of a gap, ms.
    seed : int
        ``jitter``: seed of the generator.
    intervals_s : tuple of float
        ``replay``: the intervals of the log, s (all > 0): the passes' durations.
    source : str
        ``replay``: where the intervals came from (recorded in results).
    """

    kind: str = "fixed"
    mean_ms: float = 0.0
    sd_ms: float = 0.0
    gap_prob: float = 0.0
    gap_ms: float = 0.0
    seed: int = 0
    intervals_s: tuple[float, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        if self.kind not in TIMING_KINDS:
            raise ParameterError("timing", self.kind, f"must be one of {list(TIMING_KINDS)}")
        if self.kind == "jitter":
            check_positive("timing mean_ms", self.mean_ms)
            check_positive("timing sd_ms", self.sd_ms, allow_zero=True)
            check_positive("timing gap_ms", self.gap_ms, allow_zero=True)
            if not 0.0 <= self.gap_prob < 1.0:
                raise ParameterError("timing gap_prob", self.gap_prob, "must be in [0, 1)")
            for name in ("mean_ms", "sd_ms", "gap_ms"):
                if getattr(self, name) > MAX_INTERVAL_MS:
                    raise ParameterError(f"timing {name}", getattr(self, name),
                                         f"must be <= {MAX_INTERVAL_MS:g} ms")
            if self.mean_ms * 1e-3 < MIN_INTERVAL_S:
                raise ParameterError("timing mean_ms", self.mean_ms,
                                     f"must be >= {MIN_INTERVAL_S * 1e3:g} ms")
            if self.seed < 0:
                raise ParameterError("timing seed", self.seed, "must be >= 0")
        if self.kind == "replay":
            iv = np.asarray(self.intervals_s, dtype=float)
            if iv.size == 0:
                raise ParameterError("timing intervals_s", "[]", "a replay needs intervals")
            if not (np.all(np.isfinite(iv)) and np.all(iv > 0)):
                raise ParameterError("timing intervals_s", self.source or "<array>",
                                     "must be finite and > 0 (strictly increasing time stamps)")

    @classmethod
    def replay(cls, time_s: Any, source: str = "") -> Timing:
        """The intervals between the time stamps ``time_s`` (s, strictly increasing)."""
        t = np.asarray(time_s, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ParameterError("timing", source or "<times>", "a replay needs >= 2 time stamps")
        return cls("replay", intervals_s=tuple(float(v) for v in np.diff(t)), source=source)

    @property
    def is_fixed(self) -> bool:
        """Whether the instants are ``k Ts`` (today's simulator)."""
        return self.kind == "fixed"

    def sample_times(self, ts_s: float, duration_s: float) -> np.ndarray:
        """Return the instants ``t_0 = 0 < t_1 < ... <= duration_s``, s: ``k Ts`` for the grid
        samples the exported program runs (:func:`grid_samples`; all of them when fixed).

        Parameters
        ----------
        ts_s : float
            The grid's period, s.
        duration_s : float
            Length of the run, s.
        """
        n = round(duration_s / ts_s)
        if self.is_fixed:
            return np.arange(n + 1) * ts_s
        if n + 1 > MAX_SAMPLES:
            raise ParameterError("timing", self.describe(),
                                 f"needs {n + 1} samples over {duration_s:g} s (> {MAX_SAMPLES})")
        return grid_samples(self.durations(n + 1, duration_s), ts_s, n) * ts_s

    def durations(self, n: int, duration_s: float = 0.0) -> np.ndarray:
        """The first ``n`` (or more) pass durations of the schedule, s (``jitter``, ``replay``).

        ``duration_s`` keeps a jittered schedule's draws those of a run of that length.
        """
        if self.kind == "replay":
            base = np.asarray(self.intervals_s, dtype=float)
            return np.tile(base, -(-n // base.size))
        m = math.ceil(duration_s / max(self.mean_ms * 1e-3 * (1 - self.gap_prob),
                                       MIN_INTERVAL_S)) * 2 + 16
        m = max(m, n)
        rng = np.random.Generator(np.random.PCG64(self.seed))
        iv = np.maximum(rng.normal(self.mean_ms, self.sd_ms, m) * 1e-3, MIN_INTERVAL_S)
        gap = rng.random(m) < self.gap_prob
        return np.where(gap, max(self.gap_ms * 1e-3, MIN_INTERVAL_S), iv)

    def describe(self) -> str:
        """One line naming the schedule (as the ``--timing`` option is written)."""
        if self.kind == "jitter":
            return (f"jitter:{self.mean_ms:g},{self.sd_ms:g},{self.gap_prob:g},{self.gap_ms:g}"
                    f" (seed {self.seed})")
        if self.kind == "replay":
            return f"replay:{self.source or 'log'} ({len(self.intervals_s)} intervals)"
        return "fixed"

    def to_params(self) -> dict[str, Any]:
        """The ``sim.timing`` table of a parameter file or sidecar: every field that defines the
        schedule (a replay's intervals listed, so that the file re-runs the same instants)."""
        d: dict[str, Any] = {"kind": self.kind}
        if self.kind == "jitter":
            d.update(mean_ms=self.mean_ms, sd_ms=self.sd_ms, gap_prob=self.gap_prob,
                     gap_ms=self.gap_ms, seed=self.seed)
        elif self.kind == "replay":
            d.update(source=self.source, intervals_s=list(self.intervals_s))
        return d

    @classmethod
    def from_params(cls, table: dict[str, Any], where: str = "sim.timing") -> Timing:
        """Build from a :meth:`to_params` table (already type-checked by the schema).

        Raises
        ------
        ParameterError
            Named ``where.FIELD`` (e.g. ``sim.timing.gap_prob``): a field another kind does not
            use, or a value :class:`Timing` refuses.
        """
        kind = table.get("kind", "fixed")
        uses = {"fixed": set(), "jitter": {"mean_ms", "sd_ms", "gap_prob", "gap_ms", "seed"},
                "replay": {"source", "intervals_s"}}.get(kind, set())
        extra = sorted(set(table) - uses - {"kind"})
        if kind in TIMING_KINDS and extra:
            raise ParameterError(f"{where}.{extra[0]}", table[extra[0]],
                                 f"is not a setting of {kind} timing (it takes "
                                 f"{', '.join(sorted(uses)) or 'nothing else'})")
        kw = dict(table)
        if "intervals_s" in kw:
            kw["intervals_s"] = tuple(float(v) for v in kw["intervals_s"])
        try:
            return cls(**kw)
        except ParameterError as exc:
            # Timing names its fields "timing mean_ms"; the file knows them as sim.timing.*
            field = str(exc.name).removeprefix("timing").strip() or "kind"
            raise ParameterError(f"{where}.{field}", exc.value, exc.reason) from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary for results (a replay's intervals summarised, not listed; the
        parameter form is :meth:`to_params`)."""
        d: dict[str, Any] = {"kind": self.kind}
        if self.kind == "jitter":
            d.update(mean_ms=self.mean_ms, sd_ms=self.sd_ms, gap_prob=self.gap_prob,
                     gap_ms=self.gap_ms, seed=self.seed)
        elif self.kind == "replay":
            iv = np.asarray(self.intervals_s)
            d.update(source=self.source, n_intervals=int(iv.size),
                     median_interval_ms=float(np.median(iv) * 1e3),
                     max_interval_ms=float(iv.max() * 1e3))
        return d


def parse_timing(text: str, *, seed: int = 0, read_times: Any = None) -> Timing:
    """Parse ``fixed``, ``jitter:MEAN,SD,GAP_PROB,GAP_MS`` (ms, ms, probability, ms) or
    ``replay:LOG``.

    Parameters
    ----------
    text : str
        The option's value.
    seed : int
        Seed of a jittered schedule.
    read_times : callable, optional
        ``read_times(path) -> time stamps in s`` for ``replay`` (the caller's log reader; the
        simulator stage does not read logs).

    Raises
    ------
    ParameterError
        Naming ``--timing`` and what is wrong.
    """
    s = text.strip()
    if s == "fixed":
        return Timing()
    kind, sep, rest = s.partition(":")
    if kind == "jitter" and sep:
        parts = rest.split(",")
        if len(parts) != 4:
            raise ParameterError("--timing", text, "jitter needs MEAN,SD,GAP_PROB,GAP_MS "
                                 "(e.g. jitter:6,1,0.01,150)")
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise ParameterError("--timing", text, "jitter values must be numbers") from None
        if not all(math.isfinite(v) for v in vals):
            raise ParameterError("--timing", text, "jitter values must be finite")
        try:
            return Timing("jitter", *vals, seed=seed)
        except ParameterError as exc:
            raise ParameterError("--timing", text, exc.reason) from None
    if kind == "replay" and sep and rest:
        if read_times is None:
            raise ParameterError("--timing", text, "replay needs a log reader")
        return Timing.replay(read_times(rest), source=rest)
    raise ParameterError("--timing", text,
                         "must be 'fixed', 'jitter:MEAN,SD,GAP_PROB,GAP_MS' or 'replay:LOG'")
