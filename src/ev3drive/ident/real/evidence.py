"""What a real log shows before any fit: reversals of the command, starts from rest (the
breakaway command), a stuck encoder or a saturated sensor, travel per direction, a command of
one frequency.
"""

from __future__ import annotations

import math

import numpy as np

from ev3drive.ident.data import MIN_SEGMENT_S, IdentData
from ev3drive.ident.real.results import Flag

_MOVE_DEG = 2.0  # encoder counts (deg) that count as motion, above 1-count jitter


_MOVE_WINDOW_S = 0.1



def _reversals(u: np.ndarray) -> int:
    """Changes of the sign of the nonzero command (a pause at 0 in between still counts)."""
    s = np.sign(u[u != 0])
    return int(np.count_nonzero(s[1:] != s[:-1]))



def _moving(t: np.ndarray, y: np.ndarray, seg0: np.ndarray) -> np.ndarray:
    """Per sample: the sign of the encoder's change over the last 0.1 s (0: at rest), never
    looking back past the start ``seg0`` of the sample's segment (a restart of the log)."""
    j = np.maximum(np.searchsorted(t, t - _MOVE_WINDOW_S), seg0)
    dy = y - y[j]
    return np.where(np.abs(dy) >= _MOVE_DEG, np.sign(dy), 0.0)



def _breakaway(t: np.ndarray, u: np.ndarray, y: np.ndarray, sign: float, used: np.ndarray,
               seg0: np.ndarray) -> tuple[float, int, float]:
    """(smallest |u| in direction ``sign`` that started the wheel from rest, number of such
    starts, largest |u| of that sign held >= 0.2 s at rest).

    A start is the first sample whose encoder has moved by 2 deg over the last 0.1 s after at
    least 0.1 s at rest (or one within the first 0.1 s of the log, or of a segment after a
    restart of its time: per-step files start from rest); the command that started it is the |u|
    of that sign at that sample. Samples left out (a stuck encoder) are neither at rest nor
    moving.
    """
    mv = np.where(used, _moving(t, y, seg0), np.nan)
    rest = mv == 0
    starts = []
    for k in range(t.size):
        if mv[k] != sign or sign * u[k] <= 0:
            continue
        a = k
        while a > seg0[k] and rest[a - 1]:
            a -= 1
        if a == seg0[k] or t[k - 1] - t[a] >= _MOVE_WINDOW_S:  # at rest since the start, or long
            starts.append(abs(float(u[k])))
    held = -math.inf
    same = (np.sign(u) == sign) & rest
    k = 0
    while k < t.size:
        if same[k]:
            b = k
            while b + 1 < t.size and same[b + 1] and u[b + 1] == u[k] and seg0[b + 1] == seg0[k]:
                b += 1
            if t[b] - t[k] >= MIN_SEGMENT_S:
                held = max(held, abs(float(u[k])))
            k = b + 1
        else:
            k += 1
    brk = float(min(starts)) if starts else math.nan
    return brk, len(starts), held if math.isfinite(held) else math.nan



def _stuck_and_saturated(data: IdentData, i: int, segs: list[tuple[int, int]]
                         ) -> tuple[list[Flag], np.ndarray, list[int]]:
    """Flags for a stuck encoder (with the speed column) and saturated sensors; the mask of
    samples to use and the indices of the segments left out."""
    t, y = data.time_s, data.angle_deg[:, i]
    w = data.wheels[i]
    flags: list[Flag] = []
    out: list[int] = []
    v = None if data.speed_deg_s is None else np.asarray(data.speed_deg_s[:, i])
    used = np.array(data.kept[:, i], copy=True)
    for lo in data.left_out:
        if lo.wheel != w:
            continue
        n = segs.index((lo.start, lo.stop))  # the reader cuts the same command segments
        out.append(n)
        flags.append(Flag(w, f"segment {n}", lo.reason,
                          f"{lo.message}: its {lo.n_samples} samples are left out of every "
                          "fit, the dead zone, the mismatch account and the figures"))
    if v is not None:
        vmax = float(np.max(np.abs(v)))
        top = np.abs(v) == vmax
        # held at a limit: the encoder's own speed runs past the reading there; a steady speed
        # that repeats in integer readings matches the encoder's and is no saturation
        enc = np.abs(np.gradient(y, t))
        past = top & used & (enc > 1.1 * vmax + 10.0)
        at_max = int(np.count_nonzero(top))
        if vmax > 0 and at_max >= max(5, 0.05 * t.size) and \
                np.count_nonzero(past) >= 0.5 * np.count_nonzero(top & used):
            flags.append(Flag(w, "speed sensor", "saturated_sensor",
                              f"the speed column sits at its extreme {vmax:g} deg/s in "
                              f"{at_max} of {t.size} samples: saturated, not a measurement"))
    lim = 2 ** 31 - 1 if abs(float(np.max(np.abs(y)))) > 32767 else 32767
    pinned = int(np.count_nonzero(np.abs(y) >= lim))
    if pinned:
        flags.append(Flag(w, "encoder", "saturated_sensor",
                          f"the angle sits at the counter limit {lim} in {pinned} samples"))
    return flags, used, out



def _net_travel(y: np.ndarray, sel: np.ndarray, sign: float, restarts: tuple[int, ...] = ()
                ) -> float:
    """Sum over the runs of ``sel`` of ``max(0, sign * (y_end - y_start))``, deg; a restart
    (the encoder reset between two files) ends a run."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], sel.astype(int), [0]])))
    if restarts:
        # split each run at the restarts inside it: end one run before, start one at it
        cut = [k for k in restarts if sel[k] and sel[k - 1]]
        edges = np.sort(np.concatenate([edges, np.asarray(cut + cut, dtype=int)]))
    return float(sum(max(0.0, sign * (y[b - 1] - y[a])) for a, b in zip(edges[::2], edges[1::2],
                                                                       strict=True)))



def one_frequency_hz(t: np.ndarray, u: np.ndarray) -> float | None:
    """The frequency of a command that is one sinusoid (90 % or more of its power, about its
    mean, within one frequency bin of the strongest), else None: at one frequency the phase lag
    is one number, which Tm and a dead time share."""
    uc = np.asarray(u, float) - float(np.mean(u))
    pw = np.abs(np.fft.rfft(uc)) ** 2
    if pw.size < 4 or pw[1:].sum() <= 0:
        return None
    k = int(np.argmax(pw[1:])) + 1
    share = float(pw[max(k - 1, 1):k + 2].sum() / pw[1:].sum())
    return k / float(t[-1] - t[0]) if share >= 0.9 else None
