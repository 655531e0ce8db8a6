"""A controller's schedule in numbers: its instants and the intervals between them.

:func:`interval_stats` measures the intervals a run's controller used (``ev3drive verify
--timing`` prints them, the studio's timing view shows them); :func:`log_instants` rebuilds a
log's instants for a replay, where the interval across a restart of the log's clock is unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["IntervalStats", "interval_stats", "log_instants"]


@dataclass(frozen=True)
class IntervalStats:
    """The intervals between a run's controller instants.

    Attributes
    ----------
    n_intervals : int
    median_interval_ms, max_interval_ms : float
    """

    n_intervals: int
    median_interval_ms: float
    max_interval_ms: float


def interval_stats(time_s: np.ndarray) -> IntervalStats:
    """The number, median and largest of the intervals between the instants ``time_s`` (s).

    Parameters
    ----------
    time_s : array_like
        The controller's instants, increasing, at least two.

    Returns
    -------
    IntervalStats
    """
    dt = np.diff(np.asarray(time_s)) * 1e3
    return IntervalStats(int(dt.size), float(np.median(dt)), float(dt.max()))


def log_instants(time_s: np.ndarray, continuous: np.ndarray, ts_s: float) -> np.ndarray:
    """A log's instants with each interval across a restart of its clock replaced by ``ts_s``.

    Parameters
    ----------
    time_s : ndarray
        The log's (stitched) time stamps, s.
    continuous : ndarray of bool
        Per interval, False across a restart (:attr:`ev3drive.ident.logs.IdentData.continuous`).
    ts_s : float
        The interval assumed across a restart (the log's median interval).

    Returns
    -------
    ndarray
        Instants from ``time_s[0]``, s.
    """
    dt = np.diff(time_s)
    dt[~continuous] = ts_s
    return np.concatenate([[0.0], np.cumsum(dt)]) + float(time_s[0])
