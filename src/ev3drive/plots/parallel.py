"""Render independent figures in parallel processes (the workshop draws about 40).

Matplotlib draws in one thread; a figure's cost is almost all rendering and PNG compression, so
the figures of a run are spread over forked worker processes. Each job is a zero-argument
callable that builds and saves its figures and returns the written paths; with ``fork`` the
workers inherit the computed objects (nothing is pickled but the paths). Where ``fork`` is not
available (Windows, macOS' default) or only one worker is asked for, the jobs run in order in
this process. The files are the same either way: each figure is drawn from the same data with
the same settings.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

__all__ = ["render_jobs", "default_workers"]

Job = Callable[[], Sequence[Path]]
_JOBS: list[Job] = []  # the jobs of the current call, inherited by the forked workers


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


def render_jobs(jobs: Sequence[Job], workers: int | None = None) -> list[list[Path]]:
    """Run ``jobs`` (figure builders) and return each one's written paths, in job order.

    Parameters
    ----------
    jobs : sequence of callable
        Each builds and saves its figures and returns the paths.
    workers : int, optional
        Processes to use (default :func:`default_workers`); 1 runs the jobs here.
    """
    workers = default_workers() if workers is None else max(1, int(workers))
    if workers == 1 or len(jobs) < 2 or "fork" not in mp.get_all_start_methods():
        return [list(j()) for j in jobs]
    _JOBS[:] = list(jobs)
    try:
        # Longest first would balance better, but the cost is not known in advance; jobs are
        # small and many, so a chunk size of 1 keeps both workers busy to the end.
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)),
                                 mp_context=mp.get_context("fork")) as pool:
            done = list(pool.map(_run, range(len(jobs)), chunksize=1))
    finally:
        _JOBS.clear()
    return [[Path(p) for p in paths] for paths in done]
