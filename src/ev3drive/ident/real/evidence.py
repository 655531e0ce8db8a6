"""What a real log shows before any fit: reversals of the command, starts from rest (the
breakaway command), a stuck encoder or a saturated sensor, travel per direction, a command of
one frequency; and, from a model's residual, the lag after reversals against the lag after
starts that keep the direction (:func:`reversal_lag`: gear play or not).
"""

from __future__ import annotations

import math

import numpy as np

from ev3drive.ident.data import MIN_SEGMENT_S, IdentData
from ev3drive.ident.real.results import Flag, ReversalLag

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



def reversal_indices(u: np.ndarray) -> np.ndarray:
    """Samples where the command turns to the direction opposite its last nonzero one (a
    pause at 0 in between still counts; a start after a pause in the same direction not)."""
    su = np.sign(u)
    nz = np.flatnonzero(su != 0)
    if nz.size < 2:
        return np.array([], dtype=int)
    return nz[1:][su[nz[1:]] != su[nz[:-1]]].astype(int)



def same_direction_changes(t: np.ndarray, u: np.ndarray, win: float) -> list[int]:
    """Samples where a command held for ``win`` or longer changes to another one of the same
    direction as the last nonzero command (a start after a pause, a level change), itself held
    for ``win``: each a start that crosses no gear play."""
    edges = np.flatnonzero(np.diff(u) != 0) + 1
    bounds = np.concatenate([[0], edges, [u.size]]).astype(int)
    out = []
    last = 0.0
    for j in range(1, bounds.size - 1):
        a, k, b = int(bounds[j - 1]), int(bounds[j]), int(bounds[j + 1])
        if u[a] != 0:
            last = float(np.sign(u[a]))
        held = t[k - 1] - t[a] >= win and t[b - 1] - t[k] >= win
        if held and u[k] != 0 and np.sign(u[k]) == last and u[k] != u[a]:
            out.append(k)
    return out



def reversal_lag(t: np.ndarray, u: np.ndarray, r: np.ndarray, part: np.ndarray, win: float,
                 step_deg: float = 1.0) -> ReversalLag:
    """Measure and credit the lag after reversals of ``u`` in the residual ``r`` (see
    :class:`ReversalLag`).

    Parameters
    ----------
    t, u, r : ndarray, shape (K,)
        Time s, command %, the residual (measured - model) deg (nan where left out).
    part : ndarray of int, shape (K,)
        The experiment of each sample: a lag is measured within one (after a rest, from the
        new experiment's first sample, which holds the rest's angle).
    win : float
        The window after each change, s.
    step_deg : float
        One encoder count, deg: no lag within it is credited.

    Returns
    -------
    ReversalLag
    """

    def lag(k: int) -> float | None:
        kend = int(np.searchsorted(t, t[k] + win))
        if kend >= t.size or part[k] != part[kend]:
            return None
        k0 = k - 1 if part[k - 1] == part[k] else k
        d = float(r[kend] - r[k0])
        return float(np.sign(u[k])) * d if math.isfinite(d) else None

    def rows(ks: list[int]) -> tuple[tuple[str, float], ...]:
        out = []
        for k in ks:
            v = lag(int(k))
            if v is not None:
                out.append(("+" if u[k] > 0 else "-", v))
        return tuple(out)

    rev_k = reversal_indices(u)
    rev, same = rows(list(rev_k)), rows(same_direction_changes(t, u, win))
    exc, var = [], []
    for d in "+-":
        a = [x for s, x in rev if s == d]
        b = [x for s, x in same if s == d]
        if a and b:
            exc.append(float(np.mean(a) - np.mean(b)))
            var.append(float(np.var(a, ddof=1) / len(a) if len(a) > 1 else math.nan)
                       + float(np.var(b, ddof=1) / len(b) if len(b) > 1 else math.nan))
    excess = float(np.mean(exc)) if exc else math.nan
    se = float(np.sqrt(np.sum(var)) / len(var)) if var else math.nan
    lag_rev = float(np.mean([x for _, x in rev])) if rev else math.nan
    lag_same = float(np.mean([x for _, x in same])) if same else math.nan
    if not rev:
        verdict = "not_measured"
    elif abs(lag_rev) <= step_deg and not (abs(lag_same) > step_deg):
        verdict = "none"
    elif not math.isfinite(excess):
        verdict = "cannot_tell"
    elif (abs(excess) > step_deg and not (abs(excess) <= 2.0 * se)
          and abs(lag_rev) > abs(lag_same)):
        verdict = "gear_play"
    else:
        verdict = "start_lag" if max(abs(lag_rev), abs(lag_same)) > step_deg else "none"
    return ReversalLag(win, rev, same, int(rev_k.size), excess, se, verdict)
