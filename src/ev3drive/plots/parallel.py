"""Render independent figures in parallel processes (the workshop draws about 40).

Matplotlib draws in one thread; a figure's cost is almost all rendering and PNG compression, so
the figures of a run are spread over forked worker processes. Each job is a zero-argument
callable that builds and saves its figures and returns the written paths; with ``fork`` the
workers inherit the computed objects (nothing is pickled but the paths).

:class:`FigurePipeline` starts a batch of jobs as soon as the data they draw exist, in a
process forked at that moment, so the figures of one stage draw on the second core while the
caller computes the next stage; :meth:`FigurePipeline.finish` draws the last jobs on every
worker and collects all paths in submission order. Where ``fork`` is not available (Windows,
macOS' default) or one worker is asked for, every job runs in this process when submitted. The
files are the same either way: each figure is drawn from the same data with the same settings.
A worker ends with the process that forked it (:func:`ev3drive._children.guard`): the workers
of one pipeline inherit each other's pipes, so a killed parent would not otherwise end them.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from types import TracebackType

from ev3drive._children import guard

__all__ = ["FigurePipeline", "render_jobs", "default_workers"]

Job = Callable[[], Sequence[Path]]
# The jobs of the live pipelines by id, inherited by the forked workers. Entries stay until
# the pipeline is closed, so a worker forked later than its batch was registered sees it too.
_JOBS: dict[int, Job] = {}
_NEXT_ID = [0]


def default_workers() -> int:
    """Worker processes for figures: the usable CPUs, at most 4 (``EV3DRIVE_JOBS`` overrides)."""
    env = os.environ.get("EV3DRIVE_JOBS")
    if env is not None and env.strip().isdigit() and int(env) >= 1:
        return int(env)
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, 4))


def _run(i: int) -> list[str]:
    return [str(p) for p in _JOBS[i]()]


def _run_batch(ids: Sequence[int]) -> list[list[str]]:
    return [_run(i) for i in ids]


class FigurePipeline:
    """Figure jobs started stage by stage, collected at the end (a context manager).

    Parameters
    ----------
    workers : int, optional
        Processes for :meth:`finish` (default :func:`default_workers`); 1 draws every job in
        this process as it is submitted.

    Examples
    --------
    >>> with FigurePipeline() as pipe:          # doctest: +SKIP
    ...     pipe.submit(ident_jobs)             # draws while the design is computed
    ...     design = compute_design()
    ...     paths = pipe.finish(design_jobs)    # every job's paths, in submission order
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = default_workers() if workers is None else max(1, int(workers))
        self._fork = self.workers > 1 and "fork" in mp.get_all_start_methods()
        self._ids: list[int] = []
        self._serial: dict[int, list[Path]] = {}
        self._batches: list[tuple[list[int], Future[list[list[str]]]]] = []
        self._executors: list[ProcessPoolExecutor] = []

    def _register(self, jobs: Sequence[Job]) -> list[int]:
        ids = list(range(_NEXT_ID[0], _NEXT_ID[0] + len(jobs)))
        _NEXT_ID[0] += len(jobs)
        _JOBS.update(zip(ids, jobs, strict=True))
        self._ids += ids
        return ids

    def submit(self, jobs: Sequence[Job]) -> None:
        """Start ``jobs`` now, dealt over ``workers`` new processes.

        The processes are forked here, so the jobs may draw anything computed before this call;
        objects changed afterwards are not seen. Errors surface in :meth:`finish`.
        """
        ids = self._register(jobs)
        if not ids:
            return
        if not self._fork:
            for i in ids:
                self._serial[i] = [Path(p) for p in _run(i)]
            return
        # one process per worker, jobs dealt round-robin: a single long batch started late
        # would otherwise be the last thing running
        for k in range(min(self.workers, len(ids))):
            batch = ids[k::self.workers]
            ex = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("fork"),
                                     initializer=guard())
            self._executors.append(ex)
            self._batches.append((batch, ex.submit(_run_batch, batch)))

    def finish(self, jobs: Sequence[Job] = ()) -> list[list[Path]]:
        """Draw ``jobs`` on every worker, wait for the batches, and return each job's paths.

        Returns
        -------
        list of list of Path
            One list per job, submitted batches first, in submission order.

        Raises
        ------
        Exception
            An error a job raised: the final jobs' first, then the batches' in submission order.
        """
        ids = self._register(jobs)
        done: dict[int, list[Path]] = dict(self._serial)
        ok = False
        try:
            if self._fork and len(ids) > 1:
                pool = ProcessPoolExecutor(max_workers=min(self.workers, len(ids)),
                                           mp_context=mp.get_context("fork"),
                                           initializer=guard())
                self._executors.append(pool)  # so that an interruption stops it too
                # chunks of 1: jobs are small and many, so both workers stay busy to the end
                for i, paths in zip(ids, pool.map(_run, ids, chunksize=1), strict=True):
                    done[i] = [Path(p) for p in paths]
            else:
                for i in ids:
                    done[i] = [Path(p) for p in _run(i)]
            for batch_ids, fut in self._batches:
                for i, paths in zip(batch_ids, fut.result(), strict=True):
                    done[i] = [Path(p) for p in paths]
            ok = True
        finally:
            self.close(abort=not ok)
        return [done[i] for i in sorted(done)]

    def close(self, abort: bool = False) -> None:
        """Stop the background processes and forget the jobs.

        Parameters
        ----------
        abort : bool
            Cancel the running jobs (their processes are terminated) rather than wait for
            them: the run failed or was interrupted, and nothing they draw will be used.
        """
        for ex in self._executors:
            if abort:
                # the executor has no public way to stop a running job; its processes are
                # this pipeline's own, so terminating them is the cancellation
                for proc in list(getattr(ex, "_processes", {}).values()):
                    if proc.is_alive():
                        proc.terminate()
            ex.shutdown(wait=True, cancel_futures=True)
        self._executors.clear()
        self._batches.clear()
        self._serial.clear()
        for i in self._ids:
            _JOBS.pop(i, None)
        self._ids.clear()

    def __enter__(self) -> FigurePipeline:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(abort=exc_type is not None)


def render_jobs(jobs: Sequence[Job], workers: int | None = None) -> list[list[Path]]:
    """Run ``jobs`` (figure builders) and return each one's written paths, in job order.

    Parameters
    ----------
    jobs : sequence of callable
        Each builds and saves its figures and returns the paths.
    workers : int, optional
        Processes to use (default :func:`default_workers`); 1 runs the jobs here.
    """
    with FigurePipeline(workers) as pipe:
        return pipe.finish(jobs)
