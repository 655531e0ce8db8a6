"""The compiled sampled-data engine: controller every Ts, zero-order hold, RK4 plant in between.

One run, per sample ``k`` at ``t_k = k Ts``:

1. read the encoders (integer degrees when quantising), evaluate the reference and test signals;
2. update each wheel's discrete controller on its input (test, reference or error), plus its
   feedforward numerator on the reference if it has one; add the synchronisation layer's
   ``v = kp e_d + ki Ts sum(e_d)`` on the error difference ``e_d = e_L - e_R`` to the left
   command and take it from the right (off when both gains are 0); the controller's output
   history holds ``u + aw_beta (clamp(u) - u)`` (back-calculation anti-windup, plain when 0);
3. round the command to an integer percent and saturate it to the firmware limit; with one sample
   of computation delay the command computed at ``t_k`` is applied from ``t_{k+1}``;
4. hold the firmware duty ``offset + slope |u|`` over ``[t_k, t_{k+1})`` (zero-order hold) and
   integrate the plant with ``substeps`` classical 4th-order Runge-Kutta steps (order 4 on
   smooth stretches, ``h = Ts / substeps``; the C1 corners of the backlash and the Coulomb
   smoothing lower the observed convergence near contacts, and the solve_ivp cross-check in
   the tests bounds the actual error: below 0.003 degree over 10 s at the default 4
   sub-steps); the disturbance torque is held over each sub-step;
5. advance the simplified model G(s) = Km / (s (Tm s + 1)) by its exact ZOH discretisation
   driven by the same applied command (the lab's green blocks).

The sample instants are ``t_k = k Ts`` (fixed timing) or a schedule (:mod:`ev3drive.sim.timing`:
jitter with gaps, or a real log's time stamps): only the instants change; each interval is then
integrated with as many RK4 sub-steps as keep the step at or below ``Ts / substeps``, and the
simplified model is advanced by its exact ZOH over the actual interval. With fixed timing the
arithmetic is exactly today's (the schedule is empty and never read).

Everything is compiled with ``@njit(cache=True, nogil=True)``: a batch of runs executes on
threads without Python in the loop, and a second process loads the machine code from the disk
cache. The loop comes in three variants (:data:`PLAIN`, :data:`STICK`, :data:`BODY`, picked by
:func:`kernel_kind`), so that a first run compiles only the physics its robot has; the lab
robot's (``PLAIN``) also runs on four runs at once (:data:`LOOP_LANES`: the plant's RK4 on the
four-double vector type of :mod:`ev3drive.model.lanes`, each run's controller, summary and
divergence its own), which a large batch uses, each run equal to its single run bit for bit.
"""

from __future__ import annotations

import math
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from ev3drive import _jitcache  # the cache keyed by the compiled sources, and ensure_cached
from ev3drive.model.body import (
    BD_COM,
    BD_FC,
    BD_MU,
    BODY_INITIAL,
    body_on,
    body_step,
    derive_body,
    flush_tiny_ground,
)
from ev3drive.model.controllers import round_half_away
from ev3drive.model.lanes import LANES, lane_of, pack4, pack_lanes
from ev3drive.model.layout import (
    B_DIS,
    B_RB,
    B_VOC,
    BD_B,
    BD_RW,
    C_AW,
    C_DEN,
    C_FF,
    C_NFF,
    C_NUM,
    CTRL_L,
    CTRL_R,
    DELAY,
    ERR_WINDOW,
    F_INT,
    F_LIM,
    F_OFF,
    F_SLOPE,
    L_KM,
    L_TM,
    L_TS,
    LEFT,
    M_KE,
    M_R,
    M_REV,
    M_TS,
    RIGHT,
    S_QUANT,
    S_RES,
    SETTLE_WINDOW,
    SIG_REF_L,
    SIG_REF_R,
    SIG_TEST_L,
    SIG_TEST_R,
    SUBSTEPS,
    SYNC_KI,
    SYNC_KP,
)
from ev3drive.model.motor import zoh_terms
from ev3drive.model.plant import (
    INITIAL_STATE,
    derive_coeffs,
    disturbance_torque,
    flush_tiny,
    rk4_step,
    stick_slip_step,
)
from ev3drive.model.signals import signal_value
from ev3drive.sim.channels import CHANNELS, N_CH, N_SUM, SUMMARY

#: The one ZOH formula of model/motor.py, compiled for the loop.
_zoh_terms = njit(cache=True)(zoh_terms)
#: The one signal formula of model/signals.py, compiled for the loop.
_signal_value = njit(cache=True)(signal_value)

__all__ = ["BODY", "CHANNELS", "DIVERGED_STATES", "LANES", "LANES_MIN_RUNS", "LOOPS",
           "LOOP_LANES", "N_CH", "N_SUM", "PLAIN", "PLAUSIBLE_FACTOR", "SERIAL_MAX_RUNS", "STICK",
           "SUMMARY", "batch_threads", "kernel_kind", "run_batch", "run_one", "run_scheduled",
           "set_batch_threads"]

_RAD2DEG = 180.0 / math.pi
_DIVERGED_RAD = 1e6  # a wheel beyond ~160,000 turns in 10 s has left physics behind
#: A run is marked diverged when a state becomes non-finite or leaves the plausible range: a
#: current beyond PLAUSIBLE_FACTOR times the stall current Voc / R, or a motor or wheel speed
#: beyond PLAUSIBLE_FACTOR times the no-load speed Voc / Ke (both at the full open-circuit
#: voltage, the most the battery can drive). A push back-driving the motor can legitimately
#: exceed the no-load speed (a push of the stall torque, about 0.4 N m, roughly doubles it), so
#: the factor is 10: room for any push a hand gives, while a speed of 10x no-load (about 1500
#: rpm at the output shaft) is beyond what the plastic gears survive and only an unstable or
#: absurdly driven integration reaches it.
PLAUSIBLE_FACTOR = 10.0
#: Names of the summary's ``diverged_state`` codes.
DIVERGED_STATES = ("motor current", "motor speed", "wheel speed", "motor angle", "wheel angle",
                   "position or heading")


@njit(cache=True, error_model="numpy")
def _implausible(s: tuple, i_lim: np.ndarray, w_lim: np.ndarray) -> tuple[int, int, float]:
    """``(state code, wheel, value)`` of the first implausible state, or ``(-1, -1, 0.0)``."""
    for w in range(2):
        i = s[3 * w]
        if not abs(i) <= i_lim[w]:
            return 0, w, i
        wm = s[3 * w + 2]
        if not abs(wm) <= w_lim[w]:
            return 1, w, wm
        ww = s[8 + w]
        if not abs(ww) <= w_lim[w]:
            return 2, w, ww
        thm = s[3 * w + 1]
        if not abs(thm) <= _DIVERGED_RAD:
            return 3, w, thm
        thw = s[6 + w]
        if not abs(thw) <= _DIVERGED_RAD:
            return 4, w, thw
    for j in range(10, 14):
        if not math.isfinite(s[j]):
            return 5, -1, s[j]
    return -1, -1, 0.0


_round_half_away = njit(cache=True, error_model="numpy")(round_half_away)


#: The compiled loop comes in three variants, each compiled only when a run needs it (a first
#: run on a fresh machine compiles what it uses, not the whole physics): ``PLAIN`` integrates the
#: plant with :func:`~ev3drive.model.plant.rk4_step` only (every issue-17 effect off: the lab
#: robot), ``STICK`` adds the stick-slip motors, ``BODY`` the body of :mod:`ev3drive.model.body`
#: as well. A variant keeps the runtime tests of the one above it, so a run's arithmetic is the
#: same in every variant that can run it; only the code for effects the run cannot have is left
#: out.
PLAIN, STICK, BODY = 0, 1, 2


def kernel_kind(params: np.ndarray) -> int:
    """The smallest loop variant (:data:`PLAIN`, :data:`STICK`, :data:`BODY`) that runs every row.

    Parameters
    ----------
    params : ndarray, shape (P_SIZE,) or (N, P_SIZE)
        Flat parameter vectors (one run or a batch).

    Returns
    -------
    int
        ``BODY`` if any row switches on an effect of :mod:`ev3drive.model.body`, else ``STICK``
        if any motor has static friction, else ``PLAIN``. The tests are those of the loop
        (:func:`~ev3drive.model.body.body_on` and ``static_friction_n_m > 0``).
    """
    rows = np.atleast_2d(params)
    if np.any((rows[:, BD_COM] > 0.0) | (rows[:, BD_FC] > 0.0) | (rows[:, BD_MU] > 0.0)):
        return BODY
    if np.any((rows[:, LEFT + M_TS] > 0.0) | (rows[:, RIGHT + M_TS] > 0.0)):
        return STICK
    return PLAIN


def run_one(p: np.ndarray, pushes: np.ndarray, n_steps: int, traces: np.ndarray,
            store: bool, summary: np.ndarray) -> None:
    """Simulate one run at fixed timing (``t_k = k Ts``); see :func:`run_scheduled`."""
    run_scheduled(p, pushes, n_steps, traces, store, summary, np.empty(0))


def run_scheduled(p: np.ndarray, pushes: np.ndarray, n_steps: int, traces: np.ndarray,
                  store: bool, summary: np.ndarray, sched: np.ndarray) -> None:
    """Simulate one run of ``n_steps`` sample periods; fill ``traces`` and ``summary``.

    Runs the loop variant :func:`kernel_kind` picks for ``p`` (see :data:`LOOPS`).

    Parameters
    ----------
    p : ndarray, shape (P_SIZE,)
        Flat parameter vector (:data:`ev3drive.model.layout.PARAM_NAMES`).
    pushes : ndarray, shape (n, 4)
        Disturbance profile.
    n_steps : int
        Number of sample periods; ``n_steps + 1`` samples are recorded.
    traces : ndarray, shape (n_steps + 1, len(CHANNELS))
        Output traces, written only when ``store``.
    store : bool
        Whether to write traces.
    summary : ndarray, shape (len(SUMMARY),)
        Output summary.
    sched : ndarray, shape (0,) or (n_steps + 1,)
        The sample instants, s; empty for fixed timing ``t_k = k Ts``.
    """
    kind = kernel_kind(p)
    _from_cache("loop", kind)
    # the loop's arrays have a leading axis of lanes: this run is the one lane
    LOOPS[kind](p[np.newaxis], pushes, n_steps, traces[np.newaxis], store,
                summary[np.newaxis], sched)


def _from_cache(which: str, kind: int) -> None:
    """Make sure loop ``which`` ("loop": one run of variant ``kind``; "lanes": the ``PLAIN``
    loop on :data:`LANES` runs) is in numba's cache before this process first calls it
    (:func:`ev3drive._jitcache.ensure_cached`: compiled by a child process if it is not, so the
    first run gives the bytes of every later run)."""
    disp = LOOPS[kind] if which == "loop" else LOOP_LANES
    _jitcache.ensure_cached(disp, f"{which}-{kind}", "from ev3drive.sim.run import "
                            f"warm_kernel; warm_kernel({which!r}, {kind})", fork=True)


@njit(cache=True, error_model="numpy")
def _final_pose(row: np.ndarray, p: np.ndarray, s: tuple, sb: tuple, body: bool) -> None:
    """Write a run's final x, y (m) and heading (deg) into its summary ``row``."""
    row[8] = s[10]
    row[9] = s[11]
    if body:  # the heading is the ground's (a slipping tyre's wheel angle is not)
        row[10] = sb[2] * _RAD2DEG
    else:
        row[10] = p[BD_RW] * (s[7] - s[6]) / (2.0 * p[BD_B]) * _RAD2DEG


def _make_loop(kind: int, lanes: int = 1):  # noqa: ANN202  (returns a numba dispatcher)
    """The compiled loop of variant ``kind`` on ``lanes`` runs at once (1, or :data:`LANES`).

    ``kind`` and ``lanes`` are constants of the closure, so numba prunes the branches of the
    other variants before typing them: their callees are neither typed nor compiled. numba's
    cache keys a closure by the values it closes over, so each variant has its own cache entry.

    The arrays have a leading axis of ``lanes`` runs (``p`` (lanes, P_SIZE), ``traces`` (lanes,
    samples, channels), ``summary`` (lanes, len(SUMMARY))). With one lane this is the run of
    :func:`run_scheduled`. With :data:`LANES` (the lab robot's batch, ``PLAIN`` only) the four
    runs share Ts, the sub-steps and the schedule; each has its own controller, summary and
    divergence, and the plant's RK4 sub-steps advance all four at once on the vector type of
    :mod:`ev3drive.model.lanes`, with the arithmetic of one run in every lane (each lane equals
    its single run bit for bit).
    """

    @njit(cache=True, error_model="numpy", nogil=True)  # nogil: a batch runs it on threads
    def loop(p: np.ndarray, pushes: np.ndarray, n_steps: int, traces: np.ndarray,
             store: bool, summary: np.ndarray, sched: np.ndarray) -> None:
        ts = p[0, L_TS]  # Ts and the sub-steps: the same in every lane (run_batch groups so)
        fixed = sched.size == 0
        m = int(p[0, SUBSTEPS])
        h = ts / m
        if lanes == 1:
            s = INITIAL_STATE
            q = derive_coeffs(p[0])
        else:
            s = pack_lanes(INITIAL_STATE, INITIAL_STATE, INITIAL_STATE, INITIAL_STATE)
            q = pack_lanes(derive_coeffs(p[0]), derive_coeffs(p[1]), derive_coeffs(p[2]),
                           derive_coeffs(p[3]))
        # the real-motor effects, each off in the lab robot; the PLAIN variant has neither (its
        # caller checked, kernel_kind), so it carries no code for them; the variants with them
        # run one lane
        stick_on = False
        body = False
        if kind != PLAIN:
            stick_on = p[0, LEFT + M_TS] > 0.0 or p[0, RIGHT + M_TS] > 0.0
        modes = np.zeros(2)  # stick-slip motors start at rest: stuck (mode 0; +/-1 slipping)
        # the body of model/body.py (CoM offset, caster, tyre slip): its own ground state (v, w,
        # psi) and the modes of motors and tyres (at rest: stuck, gripping)
        if kind == BODY:
            body = body_on(p[0])
            c = derive_body(p[0])
        sb = BODY_INITIAL
        bmodes = (0.0, 0.0, 0.0, 0.0)
        discharge = False
        for ln in range(lanes):
            discharge = discharge or p[ln, B_DIS] > 0.0
        pv = p.copy() if discharge else p  # the runs' parameters with the battery as it is now
        drawn = np.zeros(lanes)  # charge drawn from the battery so far (A s)
        # per lane (rows 2 ln, 2 ln + 1: left, right wheel). Every array is of floats and at
        # most 2-D: each other shape or type is one more numba instantiation to compile
        hist_in = np.zeros((2 * lanes, 8))
        hist_out = np.zeros((2 * lanes, 8))
        hist_ref = np.zeros((2 * lanes, 8))
        meas_w = np.zeros(2)
        ref_w = np.zeros(2)
        test_w = np.zeros(2)
        sync_sum = np.zeros(lanes)
        held = np.zeros((lanes, 2))
        applied = np.zeros((lanes, 2))
        duty = np.zeros((lanes, 2))
        # exact ZOH discretisation of Km / (s (Tm s + 1)), state (angle deg, speed deg/s)
        km = np.empty(lanes)
        tm = np.empty(lanes)
        ezk = np.empty(lanes)  # over Ts; a schedule recomputes them per interval
        e1k = np.empty(lanes)
        gk = np.empty(lanes)
        model_th = np.zeros((lanes, 2))
        model_w = np.zeros((lanes, 2))
        n_err = np.zeros(lanes)  # counts, exact as floats
        n_settle = np.zeros(lanes)
        prev_meas = np.zeros((lanes, 2))
        last_dir = np.zeros((lanes, 2))  # sign of the last non-zero encoder increment
        i_lim = np.empty((lanes, 2))
        w_lim = np.empty((lanes, 2))
        diverged = np.zeros(lanes)  # 1.0 once the lane has diverged
        live = lanes
        for ln in range(lanes):
            km[ln] = p[ln, L_KM]
            tm[ln] = p[ln, L_TM]
            ezk[ln] = math.exp(-ts / tm[ln])
            e1k[ln], gk[ln] = _zoh_terms(ts, tm[ln])  # 1 - ez and ts - tm (1 - ez), any Tm
            for j in range(N_SUM):
                summary[ln, j] = 0.0
            summary[ln, 2] = np.nan
            summary[ln, 3] = np.nan
            summary[ln, 14] = np.inf
            summary[ln, 15] = np.inf
            summary[ln, 16] = -np.inf
            summary[ln, 17] = -np.inf
            for w in range(2):
                mb = LEFT if w == 0 else RIGHT
                i_lim[ln, w] = PLAUSIBLE_FACTOR * p[ln, B_VOC] / p[ln, mb + M_R]
                w_lim[ln, w] = PLAUSIBLE_FACTOR * p[ln, B_VOC] / p[ln, mb + M_KE]
            for j in range(20, 24):
                summary[ln, j] = np.nan
        for k in range(n_steps + 1):
            t = k * ts if fixed else sched[k]
            for ln in range(lanes):
                if diverged[ln] != 0.0:
                    continue
                pl = p[ln]
                sl = lane_of(s, ln)
                res = pl[S_RES]
                lim = pl[F_LIM]
                # both wheels are read before either command: the synchronisation layer needs
                # both
                for w in range(2):
                    theta = sl[1 + 3 * w] * _RAD2DEG
                    meas_w[w] = (math.floor(theta / res + 0.5) * res if pl[S_QUANT] != 0.0
                                 else theta)
                    sr = SIG_REF_L if w == 0 else SIG_REF_R
                    st = SIG_TEST_L if w == 0 else SIG_TEST_R
                    ref_w[w] = _signal_value(int(pl[sr]), pl[sr + 1], pl[sr + 2], pl[sr + 3], t,
                                             pl[sr + 4])
                    test_w[w] = _signal_value(int(pl[st]), pl[st + 1], pl[st + 2], pl[st + 3],
                                              t, pl[st + 4])
                v_sync = 0.0
                sync_kp = pl[SYNC_KP]
                sync_ki = pl[SYNC_KI]
                if sync_kp != 0.0 or sync_ki != 0.0:
                    e_d = (ref_w[0] - meas_w[0]) - (ref_w[1] - meas_w[1])
                    # the integral over the time since the last pass, as a program on the brick
                    # measures it: Ts when fixed (bit for bit as before) and at the first
                    # sample, else the schedule's actual interval (a 150 ms gap counts 150 ms)
                    sync_sum[ln] += e_d * (ts if fixed or k == 0 else sched[k] - sched[k - 1])
                    v_sync = sync_kp * e_d + sync_ki * sync_sum[ln]
                win = pl[ERR_WINDOW]
                swin = pl[SETTLE_WINDOW]
                for w in range(2):
                    meas = meas_w[w]
                    ref = ref_w[w]
                    test = test_w[w]
                    cb = CTRL_L if w == 0 else CTRL_R
                    code = int(pl[cb])
                    if code == 0:
                        inp = test
                    elif code == 1:
                        inp = ref
                    else:
                        inp = ref - meas
                    nb = int(pl[cb + 1])
                    na = int(pl[cb + 2])
                    nf = int(pl[cb + C_NFF])
                    for i in range(max(nb, na, nf) - 1, 0, -1):  # only the history it uses
                        hist_in[2 * ln + w, i] = hist_in[2 * ln + w, i - 1]
                        hist_out[2 * ln + w, i] = hist_out[2 * ln + w, i - 1]
                        hist_ref[2 * ln + w, i] = hist_ref[2 * ln + w, i - 1]
                    hist_in[2 * ln + w, 0] = inp
                    hist_ref[2 * ln + w, 0] = ref
                    acc = 0.0
                    for i in range(nb):
                        acc += pl[cb + C_NUM + i] * hist_in[2 * ln + w, i]
                    for i in range(nf):
                        acc += pl[cb + C_FF + i] * hist_ref[2 * ln + w, i]
                    for i in range(1, na):
                        acc -= pl[cb + C_DEN + i] * hist_out[2 * ln + w, i]
                    u_c = acc / pl[cb + C_DEN]
                    u = u_c + (v_sync if w == 0 else -v_sync)
                    # back-calculation: the recursion remembers what the clamp let through
                    hist_out[2 * ln + w, 0] = u_c + pl[cb + C_AW] * (min(max(u, -lim), lim) - u)
                    cmd = min(max(_round_half_away(u) if pl[F_INT] != 0.0 else u, -lim), lim)
                    if pl[DELAY] != 0.0:
                        applied[ln, w] = held[ln, w]
                        held[ln, w] = cmd
                    else:
                        applied[ln, w] = cmd
                    a = applied[ln, w]
                    duty[ln, w] = (0.0 if a == 0.0
                                   else math.copysign(pl[F_OFF] + pl[F_SLOPE] * abs(a), a) / 100.0)
                    if duty[ln, w] < 0.0:  # direction asymmetry: the reverse drive's strength
                        rev = pl[LEFT + M_REV] if w == 0 else pl[RIGHT + M_REV]
                        if rev != 1.0:
                            duty[ln, w] *= rev
                    # summary
                    au = abs(u)
                    if au > summary[ln, w]:
                        summary[ln, w] = au
                    if au > lim and math.isnan(summary[ln, 2 + w]):
                        summary[ln, 2 + w] = t
                    if t >= win - 1e-12:
                        err = abs(ref - meas)
                        if err > summary[ln, 4 + w]:
                            summary[ln, 4 + w] = err
                        summary[ln, 6 + w] += err * err
                        summary[ln, 12 + w] += ref - meas
                    if t >= swin - 1e-12:
                        e = ref - meas
                        if e < summary[ln, 14 + w]:
                            summary[ln, 14 + w] = e
                        if e > summary[ln, 16 + w]:
                            summary[ln, 16 + w] = e
                        if n_settle[ln] > 0.0:  # the previous sample was in the window too
                            dm = meas - prev_meas[ln, w]
                            if dm != 0.0:
                                sgn = 1.0 if dm > 0.0 else -1.0
                                if sgn != last_dir[ln, w] and last_dir[ln, w] != 0.0:
                                    summary[ln, 18 + w] += 1.0
                                last_dir[ln, w] = sgn
                        prev_meas[ln, w] = meas
                    if store:
                        traces[ln, k, w] = ref
                        traces[ln, k, 2 + w] = u
                        traces[ln, k, 4 + w] = a
                        traces[ln, k, 6 + w] = meas
                        traces[ln, k, 8 + w] = model_th[ln, w]
                if t >= win - 1e-12:
                    n_err[ln] += 1.0
                if t >= swin - 1e-12:
                    n_settle[ln] += 1.0
                if store:
                    v_bus = pv[ln, B_VOC] - pl[B_RB] * (duty[ln, 0] * sl[0] + duty[ln, 1] * sl[3])
                    traces[ln, k, 10] = sl[10]
                    traces[ln, k, 11] = sl[11]
                    if body:  # the heading is the ground's (a slipping tyre's wheel angle is not)
                        traces[ln, k, 12] = sb[2] * _RAD2DEG
                    else:
                        traces[ln, k, 12] = (pl[BD_RW] * (sl[7] - sl[6]) / (2.0 * pl[BD_B])
                                             * _RAD2DEG)
                    traces[ln, k, 13] = duty[ln, 0] * v_bus
                    traces[ln, k, 14] = duty[ln, 1] * v_bus
                    traces[ln, k, 15] = v_bus
            if k == n_steps:
                break
            # this interval: Ts, or the schedule's (sub-steps no longer than Ts / substeps, so a
            # 200 ms gap does not make RK4 unstable; the model's ZOH over the actual interval)
            hk, mk, hs = ts, m, h
            if not fixed:
                hk = sched[k + 1] - sched[k]
                mk = max(m, int(math.ceil(hk / h - 1e-9)))
                hs = hk / mk
                for ln in range(lanes):
                    ezk[ln] = math.exp(-hk / tm[ln])
                    e1k[ln], gk[ln] = _zoh_terms(hk, tm[ln])
            if lanes == 1:
                for j in range(mk):
                    # the load torque is held over each sub-step, read at its midpoint so that a
                    # push starting on a sample instant is not missed by rounding of k * Ts
                    tq_l, tq_r = disturbance_torque(t + (j + 0.5) * hs, q, pushes)
                    if kind == BODY and body:
                        s, sb, bmodes = body_step(hs, s, sb, duty[0, 0], duty[0, 1], tq_l, tq_r,
                                                  q, c, bmodes)
                    elif kind != PLAIN and stick_on:
                        s, modes[0], modes[1] = stick_slip_step(hs, s, duty[0, 0], duty[0, 1],
                                                                tq_l, tq_r, q, modes[0],
                                                                modes[1])
                    else:
                        s = rk4_step(hs, s, duty[0, 0], duty[0, 1], tq_l, tq_r, q)
            else:  # the four lanes' duties and load torques side by side, one RK4 for all
                d_l = pack4(duty[0, 0], duty[1, 0], duty[2, 0], duty[3, 0])
                d_r = pack4(duty[0, 1], duty[1, 1], duty[2, 1], duty[3, 1])
                for j in range(mk):
                    tj = t + (j + 0.5) * hs
                    l0, r0 = disturbance_torque(tj, lane_of(q, 0), pushes)
                    l1, r1 = disturbance_torque(tj, lane_of(q, 1), pushes)
                    l2, r2 = disturbance_torque(tj, lane_of(q, 2), pushes)
                    l3, r3 = disturbance_torque(tj, lane_of(q, 3), pushes)
                    s = rk4_step(hs, s, d_l, d_r, pack4(l0, l1, l2, l3), pack4(r0, r1, r2, r3),
                                 q)
            s = flush_tiny(s)  # an unpowered motor's decay must not end in subnormals (slow)
            if kind == BODY and body:
                sb = flush_tiny_ground(sb)
            if discharge:
                # battery current d_L i_L + d_R i_R at the interval's end, times its length: the
                # open-circuit voltage falls with the charge drawn (braking returns none)
                for ln in range(lanes):
                    sl = lane_of(s, ln)
                    drawn[ln] += max(duty[ln, 0] * sl[0] + duty[ln, 1] * sl[3], 0.0) * hk
                    pv[ln, B_VOC] = max(p[ln, B_VOC] - p[ln, B_DIS] * drawn[ln], 0.0)
                if lanes == 1:
                    q = derive_coeffs(pv[0])
                else:
                    q = pack_lanes(derive_coeffs(pv[0]), derive_coeffs(pv[1]),
                                   derive_coeffs(pv[2]), derive_coeffs(pv[3]))
            for ln in range(lanes):
                if diverged[ln] != 0.0:
                    continue
                for w in range(2):
                    u_m = applied[ln, w]
                    model_th[ln, w] += tm[ln] * e1k[ln] * model_w[ln, w] + km[ln] * gk[ln] * u_m
                    model_w[ln, w] = ezk[ln] * model_w[ln, w] + km[ln] * e1k[ln] * u_m
                sl = lane_of(s, ln)
                code, wh, val = _implausible(sl, i_lim[ln], w_lim[ln])
                if code >= 0:
                    diverged[ln] = 1.0
                    live -= 1
                    summary[ln, 20] = t + hk
                    summary[ln, 21] = wh
                    summary[ln, 22] = code
                    summary[ln, 23] = val if math.isfinite(val) else np.nan
                    _final_pose(summary[ln], p[ln], sl, sb, body)
                    if store:
                        for kk in range(k + 1, n_steps + 1):
                            for ch in range(traces.shape[2]):
                                traces[ln, kk, ch] = np.nan
                    duty[ln, 0] = 0.0  # the other lanes go on; this one rests (unpowered)
                    duty[ln, 1] = 0.0
            if live == 0:
                break
        for ln in range(lanes):
            if n_err[ln] > 0.0:
                summary[ln, 6] = math.sqrt(summary[ln, 6] / n_err[ln])
                summary[ln, 7] = math.sqrt(summary[ln, 7] / n_err[ln])
                summary[ln, 12] /= n_err[ln]
                summary[ln, 13] /= n_err[ln]
            if n_settle[ln] == 0.0:
                for j in range(14, 18):
                    summary[ln, j] = np.nan
            if diverged[ln] == 0.0:
                _final_pose(summary[ln], p[ln], lane_of(s, ln), sb, body)
            summary[ln, 11] = diverged[ln]

    return loop


#: The compiled loop of each variant (index: :data:`PLAIN`, :data:`STICK`, :data:`BODY`), on
#: one run; and the lab robot's loop on :data:`LANES` runs at once (the batch's, below).
LOOPS = (_make_loop(PLAIN), _make_loop(STICK), _make_loop(BODY))
LOOP_LANES = _make_loop(PLAIN, LANES)


#: A batch of at most this many runs goes through the single-run loop, row after row, unless
#: the caller asks for parallel runs: a few hundred runs take less than threads cost to start.
#: Either way every row equals its single run bit for bit.
SERIAL_MAX_RUNS = 256
#: A parallel batch of the lab robot runs :data:`LANES` rows per call of :data:`LOOP_LANES`
#: (about half the CPU per run, ``benchmarks/README.md``) when it is in numba's cache, when
#: the caller asked for ``parallel=True`` (it runs many batches: the certificate's chunks), or
#: when the batch has at least this many rows; else the one-run loop on each row. On a fresh
#: machine the four-lane loop's first compile costs about as much CPU as the one-run loop's
#: (several seconds, ``benchmarks/bench_cli.py``), which about this many runs pay back, and a
#: command that has compiled the one-run loop and then runs a few thousand (``verify --robots
#: 1000``) stays within its first-run goal by not compiling both.
LANES_MIN_RUNS = 10_000


_CAP = threading.local()  # set_batch_threads's cap, per calling thread


def set_batch_threads(n: int | None) -> None:
    """Cap the threads of the parallel batches this thread starts (``None``: no cap).

    Parameters
    ----------
    n : int or None
        At most this many threads (at least 1); the default is :func:`batch_threads`'s
        ``NUMBA_NUM_THREADS`` (the cores). A certificate's Dask worker sets its share.
    """
    _CAP.n = None if n is None else max(1, int(n))


def batch_threads() -> int:
    """How many threads a parallel batch started by this thread uses: numba's configured
    thread count (``NUMBA_NUM_THREADS``, default the cores), capped by
    :func:`set_batch_threads`. (numba's own threading layer is never started: the batch runs
    the ``nogil`` loops on a thread pool.)"""
    import numba

    n = numba.config.NUMBA_NUM_THREADS
    cap = getattr(_CAP, "n", None)
    return max(1, min(n, cap) if cap is not None else n)


def run_batch(params: np.ndarray, pushes: np.ndarray, n_steps: int, traces: np.ndarray,
              store: bool, summaries: np.ndarray, instants: np.ndarray,
              parallel: bool | None = None) -> None:
    """Run every row of ``params``: in parallel when ``parallel``, else one after another in
    the single-run loop; by default in parallel when there are more than
    :data:`SERIAL_MAX_RUNS` rows.

    ``traces`` has shape ``(N, n_steps + 1, len(CHANNELS))`` when ``store`` and ``(N, 1, ...)``
    otherwise; ``summaries`` has shape ``(N, len(SUMMARY))``; ``instants`` is the runs' common
    schedule of sample instants (empty: fixed timing). The rows share Ts and the sub-steps
    (``ValueError`` otherwise). Every row runs in the variant :func:`kernel_kind` picks for the
    whole batch (a row without the effects runs the same arithmetic in any variant).

    In parallel, the rows are shared among :func:`batch_threads` threads, each calling the compiled
    loop (which releases the GIL); the ``PLAIN`` variant runs :data:`LANES` rows per call
    (:data:`LOOP_LANES`, when :data:`LANES_MIN_RUNS` says so), the last group padded with
    copies of the last row. Each row equals its single run (:func:`run_scheduled`) bit for bit
    in every case.
    """
    for col, name in ((L_TS, "Ts"), (SUBSTEPS, "substeps")):
        if params.shape[0] and np.any(params[:, col] != params[0, col]):
            raise ValueError(f"run_batch: every row must have the same {name}")
    kind = kernel_kind(params)
    n = params.shape[0]
    asked = parallel is True
    if parallel is None:
        parallel = n > SERIAL_MAX_RUNS
    if parallel and kind == PLAIN and (asked or n >= LANES_MIN_RUNS or _jitcache.is_cached(
            LOOP_LANES, f"lanes-{PLAIN}")):
        _from_cache("lanes", kind)
        loop, width = LOOP_LANES, LANES
    else:
        _from_cache("loop", kind)
        loop, width = LOOPS[kind], 1
    whole = n - n % width

    def rows(g0: int, g1: int) -> None:  # groups g0 .. g1 - 1 of `width` rows
        for a in range(g0 * width, g1 * width, width):
            loop(params[a:a + width], pushes, n_steps, traces[a:a + width], store,
                 summaries[a:a + width], instants)

    groups = whole // width
    threads = min(batch_threads(), groups) if parallel else 1
    if threads <= 1:
        rows(0, groups)
    else:
        # contiguous chunks, several per thread, so that a thread whose runs end early (a
        # divergence) takes more; the results do not depend on which thread ran what
        bounds = np.linspace(0, groups, min(groups, 8 * threads) + 1).astype(int)
        with ThreadPoolExecutor(threads) as ex:
            list(ex.map(rows, bounds[:-1], bounds[1:]))
    if whole < n:  # the last rows, padded to a group of LANES by copies of the last row
        pad = np.concatenate([params[whole:], np.repeat(params[-1:], LANES - (n - whole), 0)])
        tr = np.empty((LANES,) + traces.shape[1:])
        sm = np.empty((LANES,) + summaries.shape[1:])
        loop(pad, pushes, n_steps, tr, store, sm, instants)
        traces[whole:] = tr[:n - whole]
        summaries[whole:] = sm[:n - whole]
