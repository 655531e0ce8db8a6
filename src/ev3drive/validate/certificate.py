"""Probabilistic certificates of a controller over a robot population, in chunks, on Dask.

``verify --robots N`` says "the worst of N robots passed"; a randomised certificate (Tempo, Bai and
Dabbene, 1996; Tempo, Calafiore and Dabbene, *Randomized Algorithms for Analysis and Control of
Uncertain Systems*) says how much that is worth. For robots drawn independently from a stated
:class:`~ev3drive.validate.population.RobotPopulation`:

* **worst-case** bound: if all N robots pass, then P(a robot fails) <= E with confidence
  1 - D, provided N >= ln(1/D) / ln(1/(1 - E)) (:func:`worst_case_n`; E 0.001 and D 1e-6 need
  13,809 robots). One failure voids it.
* **estimate** bound: the observed pass rate is within +/- E of the true one with confidence
  1 - D, provided N >= ln(2/D) / (2 E^2) (Hoeffding, :func:`estimate_n`; E 0.01 and D 1e-6 need
  72,544 robots); the Clopper-Pearson interval (:func:`clopper_pearson`) of the observed rate is
  stated with it.

Execution. The N robots are split into chunks of ``chunk_size``; robot ``i`` is drawn by
:meth:`~ev3drive.validate.population.RobotPopulation.draw` from a counter-based stream (numpy's
``Philox`` keyed by ``SeedSequence(seed)``, robot ``i`` at its own counter), so it depends on
(seed, i) only, and each chunk runs the two compiled batches of
:func:`~ev3drive.validate.verify.verify_robustness` (triangle and ramp, no traces). Chunks run
in this process, on a ``dask.distributed`` cluster the caller opens (:func:`open_client`: a
``LocalCluster`` of N worker processes, or an existing scheduler), and each chunk's per-robot
verdicts are written to Parquet in a store folder (:class:`ChunkStore`) as they arrive. A run that
stops resumes by skipping the stored chunks, and the certificate is always computed from the
stored chunks, so the answer depends on (design, population, seed, N) only, never on the chunk
size, the worker count or interruptions. (A store is resumed with the chunk size it was written
with, since its chunks are stored by index; another chunk size is refused, not mixed.)
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ev3drive.encoding import dumps, jsonable
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.controllers import DiscreteController
from ev3drive.model.params import LabParams, RobotParams
from ev3drive.sim.engine import SUMMARY, set_batch_threads
from ev3drive.sim.run import simulate_batch
from ev3drive.specs.judge import worst_by_spec
from ev3drive.validate.population import STREAM, RobotPopulation, default_population
from ev3drive.validate.verify import ControllerKind, _configs, _judge

__all__ = ["BOUNDS", "Bound", "SPECS", "worst_case_n", "estimate_n", "required_robots",
           "clopper_pearson", "CertificatePlan", "Design", "run_chunk",
           "ChunkStore", "run_chunks", "open_client", "Certificate", "certificate_from_table",
           "certify", "DEFAULT_CHUNK", "MAX_CERT_ROBOTS", "MAX_MAP_CELLS", "PassRateMap",
           "pass_rate_map", "manifest"]

Bound = Literal["worst-case", "estimate"]
BOUNDS: tuple[str, ...] = ("worst-case", "estimate")
SPECS = ("stable", "ramp_error", "no_saturation")
#: Robots per chunk by default: large enough that the per-chunk overhead (a Dask task, a Parquet
#: file) is small against the runs (benchmarks/bench_certificate.py has the chunk-size study).
DEFAULT_CHUNK = 2000
#: The largest certificate run accepted (the estimate bound at E 0.001, D 1e-6 asks for 7.3 M).
MAX_CERT_ROBOTS = 10_000_000


def _check_eps_delta(epsilon: float, delta: float) -> None:
    for name, v in (("--epsilon", epsilon), ("--delta", delta)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v < 1:
            raise ParameterError(name, v, "must be strictly between 0 and 1")


def worst_case_n(epsilon: float, delta: float) -> int:
    """Robots needed for the worst-case bound: ``ceil(ln(1/delta) / ln(1/(1 - epsilon)))``.

    Parameters
    ----------
    epsilon : float
        The violation probability bounded, in (0, 1).
    delta : float
        One minus the confidence, in (0, 1).

    Returns
    -------
    int
        13,809 for epsilon 0.001, delta 1e-6.
    """
    _check_eps_delta(epsilon, delta)
    # log1p keeps ln(1 - E) exact for small E (1 - 1e-9 would lose half its digits)
    return math.ceil(math.log(1.0 / delta) / -math.log1p(-epsilon))


def estimate_n(epsilon: float, delta: float) -> int:
    """Robots needed for the estimate bound (Hoeffding): ``ceil(ln(2/delta) / (2 epsilon^2))``.

    Returns
    -------
    int
        72,544 for epsilon 0.01, delta 1e-6.
    """
    _check_eps_delta(epsilon, delta)
    return math.ceil(math.log(2.0 / delta) / (2.0 * epsilon * epsilon))


def required_robots(bound: str, epsilon: float, delta: float) -> int:
    """:func:`worst_case_n` or :func:`estimate_n` by ``bound``."""
    if bound == "worst-case":
        return worst_case_n(epsilon, delta)
    if bound == "estimate":
        return estimate_n(epsilon, delta)
    raise ParameterError("--bound", bound, f"must be one of {list(BOUNDS)}")


def clopper_pearson(failures: int, n: int, confidence: float) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval of a binomial proportion.

    Parameters
    ----------
    failures : int
        Observed count (0 <= failures <= n).
    n : int
        Trials (>= 1).
    confidence : float
        In (0, 1), e.g. ``1 - delta``.

    Returns
    -------
    (low, high) : tuple of float
        ``beta.ppf(a/2, k, n-k+1)`` and ``beta.ppf(1-a/2, k+1, n-k)``, 0 and 1 at the ends.
    """
    from scipy.stats import beta

    if n < 1 or not 0 <= failures <= n:
        raise ParameterError("failures", (failures, n), "need 0 <= failures <= n, n >= 1")
    if not 0 < confidence < 1:
        raise ParameterError("confidence", confidence, "must be strictly between 0 and 1")
    a = 1.0 - confidence
    lo = 0.0 if failures == 0 else float(beta.ppf(a / 2, failures, n - failures + 1))
    hi = 1.0 if failures == n else float(beta.ppf(1 - a / 2, failures + 1, n - failures))
    return lo, hi


def _pct(x: float) -> str:
    return f"{100 * x:.4g} %"


@dataclass(frozen=True)
class CertificatePlan:
    """What a certificate will state, before any robot runs (``verify --dry-run``).

    Attributes
    ----------
    bound : {"worst-case", "estimate"}
    epsilon, delta : float
    n_robots : int
        Robots the bound needs.
    """

    bound: str
    epsilon: float
    delta: float
    n_robots: int

    @classmethod
    def make(cls, bound: str, epsilon: float, delta: float) -> CertificatePlan:
        """The plan of ``bound`` at (``epsilon``, ``delta``), with its N."""
        return cls(bound, float(epsilon), float(delta), required_robots(bound, epsilon, delta))

    def formula(self) -> str:
        """The sample-size rule and its value."""
        if self.bound == "worst-case":
            return (f"N >= ln(1/D) / ln(1/(1 - E)) = ln(1/{self.delta:g}) / "
                    f"ln(1/(1 - {self.epsilon:g})), so N = {self.n_robots}")
        return (f"N >= ln(2/D) / (2 E^2) = ln(2/{self.delta:g}) / (2 x {self.epsilon:g}^2), "
                f"so N = {self.n_robots}")

    def statement(self) -> str:
        """The claim the run will support if it succeeds, in words."""
        conf = f"with confidence 1 - {self.delta:g}"
        if self.bound == "worst-case":
            return (f"If all {self.n_robots} random robots pass, a robot of the population fails "
                    f"with probability at most {self.epsilon:g} ({_pct(self.epsilon)}), {conf}.")
        return (f"The observed pass rate over {self.n_robots} random robots is within "
                f"+/- {self.epsilon:g} of the population's pass rate, {conf}.")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready plan."""
        return {"bound": self.bound, "epsilon": self.epsilon, "delta": self.delta,
                "confidence": 1.0 - self.delta, "n_robots": self.n_robots,
                "formula": self.formula(), "statement": self.statement()}


@dataclass(frozen=True)
class Design:
    """The controller being certified and the fixed conditions of its runs (picklable, so a
    Dask worker receives it whole).

    Attributes
    ----------
    kind : {"open-loop", "closed-loop"}
    controller : DiscreteController
    lab : LabParams
    robot : RobotParams
        The nominal robot the population varies.
    delay_samples : int
    disturbance : bool
    """

    kind: ControllerKind
    controller: DiscreteController
    lab: LabParams = field(default_factory=LabParams)
    robot: RobotParams = field(default_factory=RobotParams)
    delay_samples: int = 0
    disturbance: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (the lab and the controller; the robot by its fingerprint)."""
        return {"kind": self.kind, "controller": asdict(self.controller),
                "lab": asdict(self.lab), "delay_samples": self.delay_samples,
                "disturbance": self.disturbance,
                "robot_sha256": hashlib.sha256(dumps(jsonable(asdict(self.robot))).encode()
                                               ).hexdigest()}


# One chunk's batches at a time per process: a batch already runs on every thread its process
# has (a Dask worker with several threads, or LocalCluster(processes=False), would otherwise
# run several batches on the same cores at once).
_BATCH_LOCK = threading.Lock()


def run_chunk(design: Design, population: RobotPopulation, seed: int, index: int, start: int,
              size: int, threads: int | None = None) -> dict[str, np.ndarray]:
    """Run and judge one chunk of robots.

    Parameters
    ----------
    design : Design
    population : RobotPopulation
    seed : int
        The run's seed: the chunk's robots are robots ``start`` to ``start + size - 1`` of
        :meth:`~ev3drive.validate.population.RobotPopulation.draw` ``(seed, ...)``.
    index : int
        The chunk's index (its place in the store; it does not change the robots).
    start, size : int
        The chunk's first robot number and its number of robots.
    threads : int, optional
        Cap the batches' threads (:func:`ev3drive.sim.engine.set_batch_threads`: a
        LocalCluster worker's share of the cores).

    Returns
    -------
    dict of str to ndarray
        One row per robot: ``robot``, ``passed``, per spec ``{spec}_measured``,
        ``{spec}_limit``, ``{spec}_passed``, ``{spec}_relative_margin`` (the wheel with the smallest
        margin) and the drawn parameters.
    """
    if threads is not None:
        set_batch_threads(threads)
    variations = population.draw(seed, start, size, design.robot)
    tri_cfg, ramp_cfg = _configs(design.kind, design.controller, design.robot, design.lab,
                                 design.delay_samples, design.disturbance)
    with _BATCH_LOCK:
        # in parallel whatever the chunk size: a certificate is many chunks, so the four-lane
        # loop's one compile is paid back (engine.LANES_MIN_RUNS)
        tri = simulate_batch(tri_cfg, variations, traces=False, parallel=True)
        rmp = simulate_batch(ramp_cfg, variations, traces=False, parallel=True)
    cols: dict[str, list[Any]] = {k: [] for k in ("passed", *(
        f"{s}_{c}" for s in SPECS for c in ("measured", "limit", "passed", "relative_margin")))}
    for i in range(size):
        ts = dict(zip(SUMMARY, map(float, tri.summary[i]), strict=True))
        rs = dict(zip(SUMMARY, map(float, rmp.summary[i]), strict=True))
        checks = _judge(ts, rs, design.lab, design.robot)
        cols["passed"].append(all(c.passed for c in checks))
        for s, c in worst_by_spec(checks).items():
            cols[f"{s}_measured"].append(c.measured)
            cols[f"{s}_limit"].append(c.limit)
            cols[f"{s}_passed"].append(c.passed)
            cols[f"{s}_relative_margin"].append(c.relative_margin)
    out: dict[str, np.ndarray] = {"robot": np.arange(start, start + size, dtype=np.int64)}
    for k, v in cols.items():
        out[k] = np.asarray(v, dtype=bool if k.endswith("passed") else float)
    out.update({f"param:{k}": np.asarray(v, dtype=float) for k, v in variations.items()})
    return out


def _concat(tables: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    if not tables:
        return {}
    return {k: np.concatenate([t[k] for t in tables]) for k in tables[0]}


class ChunkStore:
    """A folder of per-chunk Parquet files and the manifest of the run they belong to.

    ``manifest.json`` holds what was certified (design, population, seed, N, chunk size); a
    store written for another run is refused rather than mixed. Each chunk is written to a
    temporary name and renamed, so a killed run leaves only whole chunks.

    Parameters
    ----------
    path : str or Path
        The folder (created on first write).
    manifest : dict
        The run's description; must match the stored one when the folder already has one.
    """

    def __init__(self, path: str | Path, manifest: dict[str, Any]) -> None:
        self.path = Path(path)
        self.manifest = jsonable(manifest)
        mf = self.path / "manifest.json"
        if mf.exists():
            import json

            try:
                old = json.loads(mf.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise ParameterError("--store", str(self.path), f"unreadable manifest ({exc})"
                                     ) from None
            if old != json.loads(dumps(self.manifest)):
                diff = sorted(k for k in set(old) | set(self.manifest)
                              if old.get(k) != json.loads(dumps(self.manifest)).get(k))
                # the robots do not depend on the chunk size, but the stored chunks are by index
                hint = (f"; its chunks are stored by index: resume with --chunk-size "
                        f"{old['chunk_size']} (the certificate is the same for any chunk size)"
                        if diff == ["chunk_size"] else "")
                raise ParameterError("--store", str(self.path), "holds chunks of another run "
                                     f"(differs in {diff}); use an empty folder{hint}")

    def _chunk_path(self, index: int) -> Path:
        return self.path / f"chunk-{index:06d}.parquet"

    def done(self) -> set[int]:
        """Indices of the chunks already stored."""
        if not self.path.is_dir():
            return set()
        return {int(p.stem.split("-")[1]) for p in self.path.glob("chunk-*.parquet")}

    def write(self, index: int, table: dict[str, np.ndarray]) -> None:
        """Store chunk ``index`` (atomically: temporary file, then rename)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        self.path.mkdir(parents=True, exist_ok=True)
        mf = self.path / "manifest.json"
        if not mf.exists():
            mf.write_text(dumps(self.manifest), encoding="utf-8")
        final = self._chunk_path(index)
        tmp = final.with_suffix(".tmp")
        pq.write_table(pa.table(table), tmp)
        os.replace(tmp, final)

    def read(self, indices: Sequence[int]) -> dict[str, np.ndarray]:
        """Chunks ``indices``, concatenated in that order."""
        import pyarrow.parquet as pq

        tables = []
        for i in indices:
            t = pq.read_table(self._chunk_path(i))
            tables.append({k: t.column(k).to_numpy() for k in t.column_names})
        return _concat(tables)


def _chunks(n: int, chunk_size: int) -> list[tuple[int, int, int]]:
    """(index, start, size) of each chunk of ``n`` robots."""
    return [(i, s, min(chunk_size, n - s)) for i, s in enumerate(range(0, n, chunk_size))]


def run_chunks(design: Design, population: RobotPopulation, n: int, seed: int, *,
               chunk_size: int = DEFAULT_CHUNK, store: ChunkStore | None = None,
               client: Any = None, threads: int | None = None,
               on_chunk: Callable[[int, int], None] | None = None,
               stop_after: int | None = None) -> dict[str, np.ndarray]:
    """Run ``n`` robots in chunks, in process or on a Dask ``client``, and return their rows.

    Parameters
    ----------
    design, population, n, seed
        What to run (see :func:`run_chunk`).
    chunk_size : int
        Robots per chunk.
    store : ChunkStore, optional
        Chunks already in it are skipped; new ones are written as they finish, and the rows
        returned are read back from it.
    client : distributed.Client, optional
        Run the chunks on its cluster (default: one after another in this process).
    threads : int, optional
        Batch threads per chunk (LocalCluster workers get their share of the cores).
    on_chunk : callable, optional
        ``on_chunk(done, total)`` after each chunk (progress).
    stop_after : int, optional
        Stop after this many new chunks (a deliberate interruption, for tests of resuming).

    Returns
    -------
    dict of str to ndarray
        The rows of every robot, in robot order (empty when ``stop_after`` stopped the run).
    """
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CERT_ROBOTS:
        raise ParameterError("robots", n, f"must be a whole number in [1, {MAX_CERT_ROBOTS}]")
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ParameterError("--chunk-size", chunk_size, "must be a whole number >= 1")
    chunks = _chunks(n, chunk_size)
    done = store.done() if store is not None else set()
    todo = [c for c in chunks if c[0] not in done]
    count = len(chunks) - len(todo)
    interrupted = stop_after is not None and stop_after < len(todo)
    if interrupted:
        todo = todo[:stop_after]
    results: dict[int, dict[str, np.ndarray]] = {}

    def finished(index: int, table: dict[str, np.ndarray]) -> None:
        nonlocal count
        if store is not None:
            store.write(index, table)
        else:
            results[index] = table
        count += 1
        if on_chunk is not None:
            on_chunk(count, len(chunks))

    if client is None:
        for index, start, size in todo:
            finished(index, run_chunk(design, population, seed, index, start, size, threads))
    else:
        from distributed import as_completed

        futures = {client.submit(run_chunk, design, population, seed, index, start, size,
                                 threads, pure=False): index for index, start, size in todo}
        for fut in as_completed(futures):
            finished(futures[fut], fut.result())
    if interrupted:
        return {}
    order = [c[0] for c in chunks]
    if store is not None:
        return store.read(order)
    return _concat([results[i] for i in order])


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None
                ) -> Iterator[tuple[Any, int | None]]:
    """A Dask client for :func:`run_chunks`, closed (with its LocalCluster) on exit.

    Parameters
    ----------
    workers : int, optional
        Start a ``LocalCluster`` of this many single-threaded worker processes.
    scheduler : str, optional
        Connect to an existing scheduler (``tcp://host:8786``) instead.

    Yields
    ------
    (client, threads)
        ``(None, None)`` when neither is given (run in process); ``threads`` is each local
        worker's share of the batch threads (None on a remote cluster: its workers decide).
    """
    if workers is not None and scheduler is not None:
        raise ParameterError("--workers", workers, "give --workers or --scheduler, not both")
    if workers is None and scheduler is None:
        yield None, None
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise Ev3DriveError("--workers/--scheduler need Dask: pip install 'ev3drive[cluster]'"
                            ) from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ParameterError("--scheduler", scheduler, f"cannot connect ({exc})") from None
        with client:
            yield client, None
        return
    assert workers is not None
    if workers < 1:
        raise ParameterError("--workers", workers, "must be >= 1")
    cores = os.cpu_count() or 1
    # one thread per worker process; its batches' threads get the worker's share of the cores
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        yield client, max(1, cores // workers)


@dataclass(frozen=True)
class Certificate:
    """The outcome of a certificate run: counts, the interval, the worst robot per spec, and
    the statement in words.

    Attributes
    ----------
    plan : CertificatePlan
    population : RobotPopulation
    seed : int
    n_robots, n_failed : int
    interval : (float, float)
        Clopper-Pearson interval of the failure rate at confidence ``1 - delta``.
    worst : dict
        Per spec: the robot with the smallest relative margin, its measured value, limit and
        verdict.
    """

    plan: CertificatePlan
    population: RobotPopulation
    seed: int
    n_robots: int
    n_failed: int
    interval: tuple[float, float]
    worst: dict[str, dict[str, Any]]

    @property
    def failure_rate(self) -> float:
        """Observed fraction of failed robots."""
        return self.n_failed / self.n_robots

    @property
    def holds(self) -> bool:
        """The worst-case claim holds (no failure); the estimate form always states a rate."""
        return self.n_failed == 0 if self.plan.bound == "worst-case" else True

    @property
    def passed(self) -> bool:
        """Every robot passed (the exit status of ``verify``)."""
        return self.n_failed == 0

    def statement(self) -> str:
        """What the run certifies, in words."""
        p, conf = self.plan, f"with confidence 1 - {self.plan.delta:g}"
        lo, hi = self.interval
        if p.bound == "worst-case":
            if self.n_failed == 0:
                return (f"All {self.n_robots} random robots passed: a robot of the population "
                        f"fails with probability at most {p.epsilon:g} ({_pct(p.epsilon)}), "
                        f"{conf}.")
            return (f"No certificate: {self.n_failed} of {self.n_robots} random robots failed "
                    f"(failure rate {_pct(self.failure_rate)}, Clopper-Pearson interval "
                    f"[{_pct(lo)}, {_pct(hi)}] {conf}).")
        rate = 1.0 - self.failure_rate
        return (f"Pass rate {_pct(rate)} over {self.n_robots} random robots: the population's "
                f"pass rate is within +/- {p.epsilon:g} of it, {conf} (Clopper-Pearson interval "
                f"[{_pct(1 - hi)}, {_pct(1 - lo)}]).")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready certificate."""
        lo, hi = self.interval
        return {"plan": self.plan.to_dict(), "population": self.population.to_dict(),
                "seed": self.seed, "robots": self.n_robots, "failed": self.n_failed,
                "failure_rate": self.failure_rate, "pass_rate": 1.0 - self.failure_rate,
                "failure_rate_interval": [lo, hi], "holds": self.holds,
                "passed": self.passed, "statement": self.statement(), "worst": self.worst}


def _worst(table: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    out = {}
    for s in SPECS:
        passed = table[f"{s}_passed"]
        rel = table[f"{s}_relative_margin"]
        # failures first, then the smallest relative margin: the same order as worst_by_spec
        i = int(np.lexsort((rel, passed))[0])
        out[s] = {"robot": int(table["robot"][i]), "measured": float(table[f"{s}_measured"][i]),
                  "limit": float(table[f"{s}_limit"][i]), "passed": bool(passed[i]),
                  "relative_margin": float(rel[i]),
                  "values": {k.split(":", 1)[1]: float(v[i]) for k, v in table.items()
                             if k.startswith("param:")}}
    return out


def certificate_from_table(plan: CertificatePlan, population: RobotPopulation, seed: int,
                           table: dict[str, np.ndarray]) -> Certificate:
    """The certificate of the per-robot rows ``table`` (from :func:`run_chunks`)."""
    n = int(table["robot"].size)
    failed = int(n - np.count_nonzero(table["passed"]))
    return Certificate(plan, population, seed, n, failed,
                       clopper_pearson(failed, n, 1.0 - plan.delta), _worst(table))


def manifest(design: Design, population: RobotPopulation, plan: CertificatePlan, seed: int,
             chunk_size: int) -> dict[str, Any]:
    """What a store's chunks belong to (a resumed run must match it exactly).

    ``draws`` names the robots' stream (:data:`~ev3drive.validate.population.STREAM`), so a store
    written with the per-chunk seeds of earlier versions is refused rather than mixed.
    """
    return {"kind": "ev3drive.certificate.store", "design": design.to_dict(),
            "population": population.to_dict(), "n_robots": plan.n_robots, "seed": seed,
            "chunk_size": chunk_size, "draws": STREAM}


def certify(design: Design, *, epsilon: float, delta: float, bound: str = "worst-case",
            population: RobotPopulation | None = None, seed: int = 0,
            chunk_size: int = DEFAULT_CHUNK, store: str | Path | None = None,
            client: Any = None, threads: int | None = None,
            on_chunk: Callable[[int, int], None] | None = None) -> Certificate:
    """Draw the robots ``bound`` needs at (``epsilon``, ``delta``), run them and certify.

    Parameters
    ----------
    design : Design
        The controller and the conditions of its runs.
    epsilon, delta : float
        The bound's accuracy and one minus its confidence, in (0, 1).
    bound : {"worst-case", "estimate"}
    population : RobotPopulation, optional
        Default :func:`~ev3drive.validate.population.default_population`.
    seed : int
        Seed of the robots (robot ``i`` is
        :meth:`~ev3drive.validate.population.RobotPopulation.draw` ``(seed, i, 1)``).
    chunk_size : int
        Robots per chunk (the certificate does not depend on it).
    store : str or Path, optional
        Parquet folder: resume from it, write to it.
    client : distributed.Client, optional
        Run the chunks on a Dask cluster (:func:`open_client`).
    threads, on_chunk
        See :func:`run_chunks`.

    Returns
    -------
    Certificate
    """
    plan = CertificatePlan.make(bound, epsilon, delta)
    population = population or default_population()
    cs = ChunkStore(store, manifest(design, population, plan, seed, chunk_size)) if store \
        else None
    table = run_chunks(design, population, plan.n_robots, seed, chunk_size=chunk_size,
                       store=cs, client=client, threads=threads, on_chunk=on_chunk)
    return certificate_from_table(plan, population, seed, table)


# --- maps ------------------------------------------------------------------------------------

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
        As in :func:`certify`.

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
                tasks += [((d, t, k), design, i, s, n) for i, s, n in _chunks(robots,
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
        table = _concat([tb for _, tb in sorted(chunks, key=lambda c: c[0])])
        failed[cell] = table["robot"].size - np.count_nonzero(table["passed"])
        for s, w in _worst(table).items():
            worst[s][cell] = w["measured"]
            limits[s] = w["limit"]
    return PassRateMap(kcs, tss, delays, robots, seed, failed, worst, limits, population)
