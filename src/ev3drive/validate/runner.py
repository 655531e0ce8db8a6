"""Running a population of robots in chunks: in this process or on a Dask cluster.

The N robots are split into chunks of ``chunk_size``; robot ``i`` is drawn by
:meth:`~ev3drive.validate.population.RobotPopulation.draw` from a counter-based stream (numpy's
``Philox`` keyed by ``SeedSequence(seed)``, robot ``i`` at its own counter), so it depends on
(seed, i) only, and each chunk runs the two compiled batches of
:func:`~ev3drive.validate.verify.verify_robustness` (triangle and ramp, no traces). Chunks run
in this process, or on a ``dask.distributed`` cluster the caller opens (:func:`open_client`: a
``LocalCluster`` of N worker processes, or an existing scheduler), and each chunk's per-robot
verdicts may be written to a :class:`~ev3drive.validate.store.ChunkStore` as they arrive. A
run that stops resumes by skipping the stored chunks, so the rows depend on (design,
population, seed, N) only, never on the chunk size, the worker count or interruptions.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import threading
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ev3drive.encoding import dumps, jsonable
from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.controllers import DiscreteController
from ev3drive.model.params import LabParams, RobotParams
from ev3drive.sim.engine import SUMMARY, set_batch_threads
from ev3drive.sim.run import simulate_batch
from ev3drive.specs.judge import worst_by_spec
from ev3drive.validate.population import RobotPopulation
from ev3drive.validate.store import ChunkStore, concat_rows
from ev3drive.validate.verify import ControllerKind, _configs, _judge

__all__ = ["SPECS", "DEFAULT_CHUNK", "MAX_CERT_ROBOTS", "Design", "run_chunk", "chunk_spans",
           "run_chunks", "open_client", "worst_robots"]

SPECS = ("stable", "ramp_error", "no_saturation")
#: Robots per chunk by default: large enough that the per-chunk overhead (a Dask task, a Parquet
#: file) is small against the runs (benchmarks/bench_certificate.py has the chunk-size study).
DEFAULT_CHUNK = 2000
#: The largest certificate run accepted (the estimate bound at E 0.001, D 1e-6 asks for 7.3 M).
MAX_CERT_ROBOTS = 10_000_000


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
def chunk_spans(n: int, chunk_size: int) -> list[tuple[int, int, int]]:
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
    chunks = chunk_spans(n, chunk_size)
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
    return concat_rows([results[i] for i in order])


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
def worst_robots(table: dict[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Per spec, the robot of ``table`` (rows of :func:`run_chunks`) with the smallest relative
    margin (failures first): its number, measured value, limit, verdict and parameters."""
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
