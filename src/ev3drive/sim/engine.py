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

Everything is compiled with ``@njit(cache=True)`` so a batch of runs executes in parallel
without Python in the loop, and a second process loads the machine code from the disk cache.
The loop comes in three variants (:data:`PLAIN`, :data:`STICK`, :data:`BODY`, picked by
:func:`kernel_kind`), so that a first run compiles only the physics its robot has.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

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

__all__ = ["BATCHES", "BODY", "CHANNELS", "DIVERGED_STATES", "LOOPS", "N_CH", "N_SUM", "PLAIN",
           "PLAUSIBLE_FACTOR", "SERIAL_MAX_RUNS", "STICK", "SUMMARY", "kernel_kind", "run_batch",
           "run_one", "run_scheduled"]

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


@njit(cache=True, error_model="numpy")
def _round_half_away(x: float) -> float:
    return math.copysign(math.floor(abs(x) + 0.5), x)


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
    LOOPS[kind](p, pushes, n_steps, traces, store, summary, sched)


def _from_cache(which: str, kind: int) -> None:
    """Make sure kernel ``which`` ("loop" or "batch") of variant ``kind`` is in numba's cache
    before this process first calls it (:func:`ev3drive._jitcache.ensure_cached`: compiled by
    a child process if it is not, so the first run gives the bytes of every later run)."""
    disp = (LOOPS if which == "loop" else BATCHES)[kind]
    _jitcache.ensure_cached(disp, f"{which}-{kind}", "from ev3drive.sim.run import "
                            f"warm_kernel; warm_kernel({which!r}, {kind})",
                            fork=which == "loop")  # the batch kernel runs on OpenMP threads


def _make_loop(kind: int):  # noqa: ANN202  (returns a numba dispatcher)
    """The compiled loop of variant ``kind``.

    ``kind`` is a constant of the closure, so numba prunes the branches of the other variants
    before typing them: their callees are neither typed nor compiled. numba's cache keys a
    closure by the values it closes over, so each variant has its own cache entry.
    """

    @njit(cache=True, error_model="numpy")
    def loop(p: np.ndarray, pushes: np.ndarray, n_steps: int, traces: np.ndarray,
             store: bool, summary: np.ndarray, sched: np.ndarray) -> None:
        ts = p[L_TS]
        fixed = sched.size == 0
        m = int(p[SUBSTEPS])
        h = ts / m
        s = INITIAL_STATE
        q = derive_coeffs(p)
        # issue 17's effects, each off in the lab robot (which then runs exactly the old loop)
        # issue 17's effects, each off in the lab robot; the PLAIN variant has neither (its
        # caller checked, kernel_kind), so it carries no code for them
        stick_on = False
        body = False
        if kind != PLAIN:
            stick_on = p[LEFT + M_TS] > 0.0 or p[RIGHT + M_TS] > 0.0
        modes = np.zeros(2)  # stick-slip motors start at rest: stuck (mode 0; +/-1 slipping)
        # the body of model/body.py (CoM offset, caster, tyre slip): its own ground state (v, w,
        # psi) and the modes of motors and tyres (at rest: stuck, gripping)
        if kind == BODY:
            body = body_on(p)
            c = derive_body(p)
        sb = BODY_INITIAL
        bmodes = (0.0, 0.0, 0.0, 0.0)
        rev_l = p[LEFT + M_REV]
        rev_r = p[RIGHT + M_REV]
        discharge = p[B_DIS] > 0.0
        pv = p.copy() if discharge else p  # the run's parameters with the battery as it is now
        drawn = 0.0  # charge drawn from the battery so far (A s)
        hist_in = np.zeros((2, 8))
        hist_out = np.zeros((2, 8))
        hist_ref = np.zeros((2, 8))
        meas_w = np.zeros(2)
        ref_w = np.zeros(2)
        test_w = np.zeros(2)
        sync_kp = p[SYNC_KP]
        sync_ki = p[SYNC_KI]
        sync_on = sync_kp != 0.0 or sync_ki != 0.0
        sync_sum = 0.0
        held = np.zeros(2)
        applied = np.zeros(2)
        duty = np.zeros(2)
        # exact ZOH discretisation of Km / (s (Tm s + 1)), state (angle deg, speed deg/s)
        km = p[L_KM]
        tm = p[L_TM]
        ez = math.exp(-ts / tm)
        e1, g = _zoh_terms(ts, tm)  # 1 - ez and ts - tm (1 - ez), accurate for any Tm
        model_th = np.zeros(2)
        model_w = np.zeros(2)
        res = p[S_RES]
        quant = p[S_QUANT] != 0.0
        delay = p[DELAY] != 0.0
        lim = p[F_LIM]
        integer = p[F_INT] != 0.0
        win = p[ERR_WINDOW]
        for j in range(N_SUM):
            summary[j] = 0.0
        summary[2] = np.nan
        summary[3] = np.nan
        n_err = 0
        swin = p[SETTLE_WINDOW]
        n_settle = 0
        summary[14] = np.inf
        summary[15] = np.inf
        summary[16] = -np.inf
        summary[17] = -np.inf
        prev_meas = np.zeros(2)
        i_lim = np.empty(2)
        w_lim = np.empty(2)
        for w in range(2):
            mb = LEFT if w == 0 else RIGHT
            i_lim[w] = PLAUSIBLE_FACTOR * p[B_VOC] / p[mb + M_R]
            w_lim[w] = PLAUSIBLE_FACTOR * p[B_VOC] / p[mb + M_KE]
        for j in range(20, 24):
            summary[j] = np.nan
        last_dir = np.zeros(2)  # sign of the last non-zero encoder increment in the window
        diverged = False
        for k in range(n_steps + 1):
            t = k * ts if fixed else sched[k]
            # both wheels are read before either command: the synchronisation layer needs both
            for w in range(2):
                theta = s[1 + 3 * w] * _RAD2DEG
                meas_w[w] = math.floor(theta / res + 0.5) * res if quant else theta
                sr = SIG_REF_L if w == 0 else SIG_REF_R
                st = SIG_TEST_L if w == 0 else SIG_TEST_R
                ref_w[w] = _signal_value(int(p[sr]), p[sr + 1], p[sr + 2], p[sr + 3], t, p[sr + 4])
                test_w[w] = _signal_value(int(p[st]), p[st + 1], p[st + 2], p[st + 3], t, p[st + 4])
            v_sync = 0.0
            if sync_on:
                e_d = (ref_w[0] - meas_w[0]) - (ref_w[1] - meas_w[1])
                # the integral over the time since the last pass, as a program on the brick measures
                # it: Ts when fixed (bit for bit as before) and at the first sample, else the
                # schedule's actual interval (a 150 ms gap counts 150 ms, not 5)
                sync_sum += e_d * (ts if fixed or k == 0 else sched[k] - sched[k - 1])
                v_sync = sync_kp * e_d + sync_ki * sync_sum
            for w in range(2):
                meas = meas_w[w]
                ref = ref_w[w]
                test = test_w[w]
                cb = CTRL_L if w == 0 else CTRL_R
                code = int(p[cb])
                if code == 0:
                    inp = test
                elif code == 1:
                    inp = ref
                else:
                    inp = ref - meas
                nb = int(p[cb + 1])
                na = int(p[cb + 2])
                nf = int(p[cb + C_NFF])
                for i in range(max(nb, na, nf) - 1, 0, -1):  # only the history the controller uses
                    hist_in[w, i] = hist_in[w, i - 1]
                    hist_out[w, i] = hist_out[w, i - 1]
                    hist_ref[w, i] = hist_ref[w, i - 1]
                hist_in[w, 0] = inp
                hist_ref[w, 0] = ref
                acc = 0.0
                for i in range(nb):
                    acc += p[cb + C_NUM + i] * hist_in[w, i]
                for i in range(nf):
                    acc += p[cb + C_FF + i] * hist_ref[w, i]
                for i in range(1, na):
                    acc -= p[cb + C_DEN + i] * hist_out[w, i]
                u_c = acc / p[cb + C_DEN]
                u = u_c + (v_sync if w == 0 else -v_sync)
                # back-calculation: the recursion remembers what the clamp let through (beta = 1)
                hist_out[w, 0] = u_c + p[cb + C_AW] * (min(max(u, -lim), lim) - u)
                cmd = min(max(_round_half_away(u) if integer else u, -lim), lim)
                if delay:
                    applied[w] = held[w]
                    held[w] = cmd
                else:
                    applied[w] = cmd
                a = applied[w]
                duty[w] = (0.0 if a == 0.0
                           else math.copysign(p[F_OFF] + p[F_SLOPE] * abs(a), a) / 100.0)
                if duty[w] < 0.0:  # direction asymmetry: the reverse drive's relative strength
                    rev = rev_l if w == 0 else rev_r
                    if rev != 1.0:
                        duty[w] *= rev
                # summary
                au = abs(u)
                if au > summary[w]:
                    summary[w] = au
                if au > lim and math.isnan(summary[2 + w]):
                    summary[2 + w] = t
                if t >= win - 1e-12:
                    err = abs(ref - meas)
                    if err > summary[4 + w]:
                        summary[4 + w] = err
                    summary[6 + w] += err * err
                    summary[12 + w] += ref - meas
                if t >= swin - 1e-12:
                    e = ref - meas
                    if e < summary[14 + w]:
                        summary[14 + w] = e
                    if e > summary[16 + w]:
                        summary[16 + w] = e
                    if n_settle > 0:  # the previous sample was in the window too
                        dm = meas - prev_meas[w]
                        if dm != 0.0:
                            sgn = 1.0 if dm > 0.0 else -1.0
                            if sgn != last_dir[w] and last_dir[w] != 0.0:
                                summary[18 + w] += 1.0
                            last_dir[w] = sgn
                    prev_meas[w] = meas
                if store:
                    traces[k, w] = ref
                    traces[k, 2 + w] = u
                    traces[k, 4 + w] = a
                    traces[k, 6 + w] = meas
                    traces[k, 8 + w] = model_th[w]
            if t >= win - 1e-12:
                n_err += 1
            if t >= swin - 1e-12:
                n_settle += 1
            v_bus = pv[B_VOC] - p[B_RB] * (duty[0] * s[0] + duty[1] * s[3])
            if store:
                r = p[BD_RW]
                traces[k, 10] = s[10]
                traces[k, 11] = s[11]
                if body:  # the heading is the ground's (a slipping tyre's wheel angle is not)
                    traces[k, 12] = sb[2] * _RAD2DEG
                else:
                    traces[k, 12] = r * (s[7] - s[6]) / (2.0 * p[BD_B]) * _RAD2DEG
                traces[k, 13] = duty[0] * v_bus
                traces[k, 14] = duty[1] * v_bus
                traces[k, 15] = v_bus
            if k == n_steps:
                break
            # this interval: Ts, or the schedule's (sub-steps no longer than Ts / substeps, so a
            # 200 ms gap does not make RK4 unstable; the model's ZOH over the actual interval)
            hk, mk, hs = ts, m, h
            ezk, e1k, gk = ez, e1, g
            if not fixed:
                hk = sched[k + 1] - sched[k]
                mk = max(m, int(math.ceil(hk / h - 1e-9)))
                hs = hk / mk
                ezk = math.exp(-hk / tm)
                e1k, gk = _zoh_terms(hk, tm)
            for j in range(mk):
                # the load torque is held over each sub-step, read at its midpoint so that a push
                # starting on a sample instant is not missed by floating-point rounding of k * Ts
                tq_l, tq_r = disturbance_torque(t + (j + 0.5) * hs, q, pushes)
                if kind == BODY and body:
                    s, sb, bmodes = body_step(hs, s, sb, duty[0], duty[1], tq_l, tq_r, q, c,
                                              bmodes)
                elif kind != PLAIN and stick_on:
                    s, modes[0], modes[1] = stick_slip_step(hs, s, duty[0], duty[1], tq_l, tq_r,
                                                            q, modes[0], modes[1])
                else:
                    s = rk4_step(hs, s, duty[0], duty[1], tq_l, tq_r, q)
            s = flush_tiny(s)  # an unpowered motor's decay must not end in subnormals (slow)
            if kind == BODY and body:
                sb = flush_tiny_ground(sb)
            if discharge:
                # battery current d_L i_L + d_R i_R at the interval's end, times its length: the
                # open-circuit voltage falls with the charge drawn (braking returns none)
                drawn += max(duty[0] * s[0] + duty[1] * s[3], 0.0) * hk
                pv[B_VOC] = max(p[B_VOC] - p[B_DIS] * drawn, 0.0)
                q = derive_coeffs(pv)
            for w in range(2):
                u_m = applied[w]
                model_th[w] += tm * e1k * model_w[w] + km * gk * u_m
                model_w[w] = ezk * model_w[w] + km * e1k * u_m
            code, wh, val = _implausible(s, i_lim, w_lim)
            if code >= 0:
                diverged = True
                summary[20] = t + hk
                summary[21] = wh
                summary[22] = code
                summary[23] = val if math.isfinite(val) else np.nan
                if store:
                    for kk in range(k + 1, n_steps + 1):
                        for ch in range(traces.shape[1]):
                            traces[kk, ch] = np.nan
                break
        if n_err > 0:
            summary[6] = math.sqrt(summary[6] / n_err)
            summary[7] = math.sqrt(summary[7] / n_err)
            summary[12] /= n_err
            summary[13] /= n_err
        if n_settle == 0:
            for j in range(14, 18):
                summary[j] = np.nan
        r = p[BD_RW]
        summary[8] = s[10]
        summary[9] = s[11]
        if body:
            summary[10] = sb[2] * _RAD2DEG
        else:
            summary[10] = r * (s[7] - s[6]) / (2.0 * p[BD_B]) * _RAD2DEG
        summary[11] = 1.0 if diverged else 0.0

    return loop


#: The compiled loop of each variant (index: :data:`PLAIN`, :data:`STICK`, :data:`BODY`).
LOOPS = (_make_loop(PLAIN), _make_loop(STICK), _make_loop(BODY))


def _make_batch(kind: int):  # noqa: ANN202  (returns a numba dispatcher)
    """The parallel batch kernel over the loop variant ``kind`` (pruned as in :func:`_make_loop`).

    (The loops are named through the module's globals, not closed over: numba's cache key
    pickles a closure's values, and a dispatcher pickles differently in every process.)
    """

    @njit(cache=True, error_model="numpy", parallel=True)
    def batch(params: np.ndarray, pushes: np.ndarray, n_steps: int, traces: np.ndarray,
              store: bool, summaries: np.ndarray, instants: np.ndarray) -> None:
        n = params.shape[0]
        for i in prange(n):
            if kind == PLAIN:
                _LOOP_PLAIN(params[i], pushes, n_steps, traces[i], store, summaries[i],
                            instants)
            elif kind == STICK:
                _LOOP_STICK(params[i], pushes, n_steps, traces[i], store, summaries[i],
                            instants)
            else:
                _LOOP_BODY(params[i], pushes, n_steps, traces[i], store, summaries[i],
                           instants)

    return batch


_LOOP_PLAIN, _LOOP_STICK, _LOOP_BODY = LOOPS
#: The batch kernel of each variant, compiled on the first batch that needs it.
BATCHES = (_make_batch(PLAIN), _make_batch(STICK), _make_batch(BODY))


#: A batch of at most this many runs goes through the single-run loop, row after row, instead
#: of the parallel kernel: the parallel kernel's first compile costs several seconds of CPU on
#: a fresh machine (as much as the loop's own), more than the second core saves on a few
#: hundred runs, and such a batch then equals its single runs bit for bit.
SERIAL_MAX_RUNS = 256


def run_batch(params: np.ndarray, pushes: np.ndarray, n_steps: int, traces: np.ndarray,
              store: bool, summaries: np.ndarray, instants: np.ndarray,
              parallel: bool | None = None) -> None:
    """Run every row of ``params``: in parallel (numba ``prange`` over runs) when ``parallel``,
    else one after another in the single-run loop; by default in parallel when there are more
    than :data:`SERIAL_MAX_RUNS` rows.

    ``traces`` has shape ``(N, n_steps + 1, len(CHANNELS))`` when ``store`` and ``(N, 1, ...)``
    otherwise; ``summaries`` has shape ``(N, len(SUMMARY))``; ``instants`` is the runs' common
    schedule of sample instants (empty: fixed timing). Every row runs in the variant
    :func:`kernel_kind` picks for the whole batch (a row without the effects runs the same
    arithmetic in any variant). (Not named ``sched``: numba's parfor lowering then declares the
    name twice.)
    """
    kind = kernel_kind(params)
    if parallel is None:
        parallel = params.shape[0] > SERIAL_MAX_RUNS
    if not parallel:
        _from_cache("loop", kind)
        loop = LOOPS[kind]
        for i in range(params.shape[0]):
            loop(params[i], pushes, n_steps, traces[i], store, summaries[i], instants)
        return
    _from_cache("batch", kind)
    BATCHES[kind](params, pushes, n_steps, traces, store, summaries, instants)
