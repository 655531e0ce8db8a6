"""Probabilistic certificates of a controller over a robot population, in chunks, on Dask.

``verify --robots N`` says "the worst of N robots passed"; a randomised certificate (Tempo, Bai and
Dabbene, 1996; Tempo, Calafiore and Dabbene, *Randomized Algorithms for Analysis and Control of
Uncertain Systems*) says how much that is worth: for robots drawn independently from a stated
:class:`~ev3drive.validate.population.RobotPopulation`, the bound of a
:class:`~ev3drive.validate.bounds.CertificatePlan` (:mod:`ev3drive.validate.bounds`) holds over
the robots :func:`certify_population` runs (:mod:`ev3drive.validate.runner`, in chunks, in
process or on Dask), and each chunk's per-robot verdicts are written to Parquet in a store folder
(:class:`~ev3drive.validate.store.ChunkStore`) as they arrive. The certificate is always computed
from the stored chunks, so the answer depends on (design, population, seed, N) only, never on the
chunk size, the worker count or interruptions. (A store is resumed with the chunk size it was
written with, since its chunks are stored by index; another chunk size is refused, not mixed.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ev3drive._deprecated import aliases
from ev3drive.validate.bounds import CertificatePlan, _pct, clopper_pearson
from ev3drive.validate.population import STREAM, RobotPopulation, default_population
from ev3drive.validate.runner import DEFAULT_CHUNK, Design, run_chunks, worst_robots
from ev3drive.validate.store import ChunkStore

__all__ = ["Certificate", "certificate_from_table", "certify_population", "manifest"]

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

def certificate_from_table(plan: CertificatePlan, population: RobotPopulation, seed: int,
                           table: dict[str, np.ndarray]) -> Certificate:
    """The certificate of the per-robot rows ``table``
    (from :func:`~ev3drive.validate.runner.run_chunks`)."""
    n = int(table["robot"].size)
    failed = int(n - np.count_nonzero(table["passed"]))
    return Certificate(plan, population, seed, n, failed,
                       clopper_pearson(failed, n, 1.0 - plan.delta), worst_robots(table))


def manifest(design: Design, population: RobotPopulation, plan: CertificatePlan, seed: int,
             chunk_size: int) -> dict[str, Any]:
    """What a store's chunks belong to (a resumed run must match it exactly).

    ``draws`` names the robots' stream (:data:`~ev3drive.validate.population.STREAM`), so a store
    written with the per-chunk seeds of earlier versions is refused rather than mixed.
    """
    return {"kind": "ev3drive.certificate.store", "design": design.to_dict(),
            "population": population.to_dict(), "n_robots": plan.n_robots, "seed": seed,
            "chunk_size": chunk_size, "draws": STREAM}


def certify_population(design: Design, *, epsilon: float, delta: float,
                       bound: str = "worst-case", population: RobotPopulation | None = None,
                       seed: int = 0, chunk_size: int = DEFAULT_CHUNK,
                       store: str | Path | None = None, client: Any = None,
                       threads: int | None = None,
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
        Run the chunks on a Dask cluster (:func:`~ev3drive.validate.runner.open_client`).
    threads, on_chunk
        See :func:`~ev3drive.validate.runner.run_chunks`.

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


# The old home of the bounds', the runner's and the maps' names (those imported above still
# import from here), and the old name of certify_population.
__getattr__ = aliases(__name__, {
    **{n: f"validate.bounds:{n}" for n in ("BOUNDS", "Bound", "worst_case_n", "estimate_n",
                                            "required_robots")},
    **{n: f"validate.runner:{n}" for n in ("SPECS", "MAX_CERT_ROBOTS", "run_chunk",
                                            "open_client")},
    **{n: f"validate.passmap:{n}" for n in ("MAX_MAP_CELLS", "PassRateMap", "pass_rate_map")},
    "certify": "validate.certificate:certify_population",
})
