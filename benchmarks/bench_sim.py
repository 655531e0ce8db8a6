"""Simulator benchmark: ev3drive's compiled engine against the peers a user would otherwise pick.

All peers integrate the *same equations*: the plain-Python originals (``.py_func``) of
:func:`ev3drive.model.plant.robot_rhs` and friends, with every numba callee swapped for its own
plain-Python original (:func:`pure_python`), so no peer secretly runs compiled code. The run is
the lab's closed-loop scenario on the default robot: 10 s, Ts = 5 ms (2000 samples), proportional
feedback Kc = 4 %/deg on the integer-degree encoders, integer-percent command, firmware PWM map,
no disturbance.

Cases
-----
ev3drive
    ``simulate(SimConfig(mode="closed-loop", duration_s=10))`` warm, config construction and
    result wrapping included: median of 50 calls after a warm-up, taken in blocks of
    :data:`WARM_BLOCK` spread over the benchmark (before, between and after the peers) so the
    ratios compare times taken under the same machine conditions.
python-control
    ``control.NonlinearIOSystem`` plant; the sampled-data loop as a python-control user writes it:
    per sample the P controller in Python, then ``input_output_response(sys, [t_k, t_k+1],
    U=duty held, X0=x)`` with python-control's defaults (``solve_ivp`` RK45, rtol 1e-3,
    atol 1e-6), and the last state carried on.
scipy solve_ivp
    The same loop with ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6, atol 1e-9) per sample.
plain Python
    The engine's own sample loop (``engine.LOOPS[engine.PLAIN]``, the variant the lab robot
    runs) and RK4 sub-steps, run as plain Python.
batch
    ``simulate_batch(cfg, {"Kc": linspace(2, 6, 10000)}, traces=False)``, best of
    :data:`BATCH_REPEATS` after a small warm-up batch; its CPU time (all threads, user + sys)
    is reported beside the wall time, since the machine is shared.
second process
    ``ev3drive simulate --mode closed-loop --out DIR`` run twice as a subprocess; the second is
    timed (the first may compile and fill the numba cache).

Each peer's encoder angles are compared with ev3drive's sample by sample so the timings compare
like with like.
"""

from __future__ import annotations

import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

# The compiled code caches its machine code here; it must be set before numba is imported, so a
# direct `python benchmarks/bench_sim.py` uses the same cache as `make bench` and the CLI.
ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

import control  # noqa: E402
import numpy as np  # noqa: E402
from numba.core.dispatcher import Dispatcher  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from ev3drive.model import plant, signals  # noqa: E402
from ev3drive.sim import engine  # noqa: E402
from ev3drive.sim.config import SimConfig  # noqa: E402
from ev3drive.sim.engine import N_CH, N_SUM, SUMMARY  # noqa: E402
from ev3drive.sim.packing import pack_params, pushes_array  # noqa: E402
from ev3drive.sim.run import simulate, simulate_batch  # noqa: E402

__all__ = ["main", "pure_python", "PeerController"]

DURATION_S = 10.0
#: Horizon the slow peers simulate; their time is scaled linearly to DURATION_S if shorter.
PEER_HORIZON_S = 10.0
WARM_REPEATS = 30
#: ev3drive's warm runs come in blocks of this many, one before each peer and one after.
WARM_BLOCK = 10
PLAIN_REPEATS = 3
BATCH_N = 10_000
BATCH_REPEATS = 3
#: A peer agrees with ev3drive when no encoder sample differs by more than this (deg). The
#: encoders are integer degrees inside a feedback loop, so an integration difference too small to
#: matter can still flip one count and, through Kc = 4 %/deg, the next commands.
AGREE_TOL_DEG = 3.0
SCIPY_RTOL = 1e-6
SCIPY_ATOL = 1e-9

# targets of the issue
T_WARM_S = 1e-3
T_RATIO_CONTROL = 2000.0
T_BATCH_S = 3.0
T_SECOND_PROCESS_S = 3.0


# --- plain-Python versions of the compiled code --------------------------------------------

_PURE: dict[int, types.FunctionType] = {}


def pure_python(func: Any) -> types.FunctionType:
    """Return the plain-Python original of numba function ``func``, numba-free all the way down.

    ``func.py_func`` alone still calls the *compiled* callees it finds in its module's globals
    (``rk4_step.py_func`` would call the compiled ``robot_rhs``). This rebuilds the function on a
    copy of its globals in which every numba dispatcher is replaced, recursively, by its own
    plain-Python version. The module itself is not touched.
    """
    key = id(func)
    if key in _PURE:
        return _PURE[key]
    orig = func.py_func
    glb = dict(orig.__globals__)
    new = types.FunctionType(orig.__code__, glb, orig.__name__, orig.__defaults__,
                             orig.__closure__)
    _PURE[key] = new  # registered before recursing: functions may refer to each other
    for name, value in list(glb.items()):
        if isinstance(value, Dispatcher):
            glb[name] = pure_python(value)
    return new


class PeerController:
    """The closed-loop scenario's controller, written in Python as a peer's user would.

    Same arithmetic as ``engine.run_one`` in closed-loop mode: integer-degree encoder reading,
    ``u = Kc (ref - meas)``, rounded half away from zero to an integer percent (when the firmware
    model says so), saturated to the firmware limit, mapped to the PWM duty
    ``offset + slope |u|`` (0 stays 0, the brake).
    """

    def __init__(self, cfg: SimConfig) -> None:
        ctrl_l, ctrl_r = cfg.controllers()
        ok = (cfg.mode == "closed-loop" and not cfg.disturbance and cfg.delay_samples == 0
              and ctrl_l == ctrl_r and ctrl_l.input == "error" and len(ctrl_l.num) == 1
              and ctrl_l.den == (1.0,) and cfg.references()[0] == cfg.references()[1])
        if not ok:
            raise ValueError("the peers implement only the default closed-loop scenario "
                             "(P control, same reference on both wheels, no delay/disturbance)")
        self.kc = ctrl_l.num[0]
        fw = cfg.robot.firmware
        self.lim = fw.command_limit_pct
        self.off = fw.pwm_offset_pct
        self.slope = fw.pwm_slope
        self.integer = fw.integer_command
        self.res = cfg.robot.sensors.encoder_resolution_deg
        self.quant = cfg.robot.sensors.quantise
        self.ref = cfg.references()[0]
        self._signal = signals.signal_value  # plain Python (sim/engine.py compiles a copy)

    def command(self, theta_rad: float, t: float) -> tuple[float, float]:
        """Return ``(encoder reading in deg, PWM duty in [-1, 1])`` for motor angle (rad)."""
        theta = theta_rad * (180.0 / math.pi)
        meas = math.floor(theta / self.res + 0.5) * self.res if self.quant else theta
        r = self.ref
        ref = self._signal(r.code, r.amplitude, r.freq_hz, r.start_s, t)
        u = self.kc * (ref - meas)
        if self.integer:  # the firmware's int8 command: rounded half away from zero
            u = math.copysign(math.floor(abs(u) + 0.5), u)
        cmd = min(max(u, -self.lim), self.lim)
        duty = 0.0 if cmd == 0.0 else math.copysign(self.off + self.slope * abs(cmd), cmd) / 100.0
        return meas, duty


Step = Callable[[np.ndarray, float, float, float], np.ndarray]


def sample_loop(cfg: SimConfig, n_steps: int, step: Step) -> tuple[np.ndarray, np.ndarray]:
    """Run the sampled-data loop with ``step(x, t_k, duty_l, duty_r) -> x(t_k+1)``.

    Returns the encoder readings, shape (n_steps + 1, 2), and the final state.
    """
    ctrl = PeerController(cfg)
    ts = cfg.lab.ts_s
    x = np.array(plant.INITIAL_STATE)
    angles = np.empty((n_steps + 1, 2))
    for k in range(n_steps + 1):
        t = k * ts
        meas_l, duty_l = ctrl.command(float(x[1]), t)
        meas_r, duty_r = ctrl.command(float(x[4]), t)
        angles[k] = meas_l, meas_r
        if k == n_steps:
            break
        x = step(x, t, duty_l, duty_r)
    return angles, x


def python_control_run(cfg: SimConfig, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The python-control way: a ``NonlinearIOSystem`` plant, one ``input_output_response`` per
    sample with the duty held, python-control's default solver settings."""
    rhs = pure_python(plant.robot_rhs)
    q = pure_python(plant.derive_coeffs)(pack_params(cfg))

    def updfcn(t: float, x: np.ndarray, u: np.ndarray, params: dict) -> np.ndarray:
        # the plain-Python right-hand side takes a tuple of floats (as the compiled one does)
        return np.array(rhs(tuple(x.tolist()), u[0], u[1], 0.0, 0.0, q))

    sys_ = control.NonlinearIOSystem(updfcn, None, inputs=["duty_l", "duty_r"],
                                     states=plant.N_STATE, outputs=plant.N_STATE, name="robot")
    ts = cfg.lab.ts_s

    def step(x: np.ndarray, t: float, duty_l: float, duty_r: float) -> np.ndarray:
        # zero-order hold: the same duty at both ends of [t_k, t_k+1] (U is interpolated linearly)
        u = np.array([[duty_l, duty_l], [duty_r, duty_r]])
        resp = control.input_output_response(sys_, [t, t + ts], U=u, X0=x)
        return resp.states[:, -1]

    return sample_loop(cfg, n_steps, step)


def scipy_run(cfg: SimConfig, n_steps: int) -> tuple[np.ndarray, np.ndarray, int]:
    """``solve_ivp`` (RK45, rtol :data:`SCIPY_RTOL`, atol :data:`SCIPY_ATOL`) sample by sample.

    Returns the encoder readings, the final state and the number of right-hand-side calls.
    """
    rhs = pure_python(plant.robot_rhs)
    q = pure_python(plant.derive_coeffs)(pack_params(cfg))
    ts = cfg.lab.ts_s
    nfev = 0

    def step(x: np.ndarray, t: float, duty_l: float, duty_r: float) -> np.ndarray:
        nonlocal nfev

        def f(_t: float, xx: np.ndarray) -> tuple:
            return rhs(tuple(xx.tolist()), duty_l, duty_r, 0.0, 0.0, q)

        sol = solve_ivp(f, (t, t + ts), x, method="RK45", rtol=SCIPY_RTOL, atol=SCIPY_ATOL)
        nfev += sol.nfev
        return sol.y[:, -1]

    angles, x = sample_loop(cfg, n_steps, step)
    return angles, x, nfev


def plain_python_run(cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """The lab robot's loop (``engine.LOOPS[PLAIN]``) with all its callees as plain Python."""
    p = pack_params(cfg)
    run = pure_python(engine.LOOPS[engine.kernel_kind(p)])
    traces = np.empty((cfg.n_steps + 1, N_CH))
    summary = np.empty(N_SUM)
    # the loop's arrays have a leading axis of lanes (one here)
    run(p[np.newaxis], pushes_array(cfg), cfg.n_steps, traces[np.newaxis], True,
        summary[np.newaxis], np.empty(0))
    return traces, summary


# --- helpers -------------------------------------------------------------------------------

def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


class Contention:
    """How many CPUs *other* processes kept busy while a case ran (Linux ``/proc/stat``).

    The machine is shared (other engineers run tests on the same two cores), and a timing taken
    while both cores are busy elsewhere is up to twice too slow; this puts a number on it per case.
    ``others`` is the machine's busy CPU time minus this process's own (and its children's), per
    second of wall time, so 0 means a quiet machine and 2 means both cores were busy elsewhere.
    """

    _CLK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100

    def __enter__(self) -> Contention:
        self._t0, self._busy0, self._own0 = time.perf_counter(), self._busy(), self._own()
        self.others: float | None = None
        return self

    def __exit__(self, *exc: object) -> None:
        wall = time.perf_counter() - self._t0
        busy1 = self._busy()
        if self._busy0 is None or busy1 is None or wall <= 0:
            return
        others = (busy1 - self._busy0) - (self._own() - self._own0)
        self.others = max(0.0, others / wall)

    @classmethod
    def _busy(cls) -> float | None:
        try:
            with open("/proc/stat") as f:
                ticks = [int(v) for v in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        # user nice system idle iowait irq softirq steal ...: idle and iowait are not busy
        return (sum(ticks[:8]) - ticks[3] - ticks[4]) / cls._CLK

    @staticmethod
    def _own() -> float:
        t = os.times()
        return t.user + t.system + t.children_user + t.children_system


def _fmt_time(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.0f} us"
    if s < 1.0:
        return f"{s * 1e3:.3g} ms"
    return f"{s:.3g} s"


def _agreement(angles: np.ndarray, final_x: float, ref_angles: np.ndarray, ref_x: float
               ) -> dict[str, Any]:
    diff = np.abs(angles - ref_angles[: angles.shape[0]])
    return {
        "max_abs_angle_diff_deg": float(diff.max()),
        "final_angle_diff_deg": [float(v) for v in diff[-1]],
        "final_x_diff_mm": abs(final_x - ref_x) * 1e3,
        "samples_differing": int(np.count_nonzero(diff.max(axis=1))),
        "agrees": bool(diff.max() <= AGREE_TOL_DEG),
    }


def _case(name: str, time_s: float | None, ratio: str, target: str, status: str,
          **extra: Any) -> dict[str, Any]:
    return {"case": name, "time_s": time_s, "ratio": ratio, "target": target,
            "status": status, **extra}


def _ev3drive_cli() -> str | None:
    exe = Path(sys.executable).with_name("ev3drive")
    if exe.exists():
        return str(exe)
    return shutil.which("ev3drive")


def _has_simulate_command(exe: str | None, env: dict[str, str]) -> bool:
    if exe is None:
        return False
    r = subprocess.run([exe, "simulate", "--help"], capture_output=True, text=True, env=env,
                       timeout=120, check=False)
    return r.returncode == 0 and "--mode" in r.stdout and "--out" in r.stdout


def _second_process(tmp: Path) -> dict[str, Any]:
    """Time a second CLI process after a first one (which may compile and fill the cache)."""
    env = dict(os.environ)
    env.setdefault("MPLBACKEND", "Agg")
    exe = _ev3drive_cli()
    if _has_simulate_command(exe, env):
        cmds = [[exe, "simulate", "--mode", "closed-loop", "--out", str(tmp / f"run{i}")]
                for i in (1, 2)]
        what = "ev3drive simulate --mode closed-loop --out DIR"
        stand_in = False
    else:
        code = ("from ev3drive.sim import simulate, SimConfig; "
                "simulate(SimConfig(mode='closed-loop'))")
        cmds = [[sys.executable, "-c", code]] * 2
        what = f'STAND-IN (no `ev3drive simulate` command yet): python -c "{code}"'
        stand_in = True
    times = []
    for cmd in cmds:
        dt, r = _timed(lambda c=cmd: subprocess.run(c, capture_output=True, text=True, env=env,
                                                    timeout=600, check=False))
        if r.returncode != 0:
            tail = (r.stderr or r.stdout).strip().splitlines()[-5:]
            return _case("second process start", None, "-", "< 3 s", "FAIL", command=what,
                         stand_in=stand_in, error=f"exit {r.returncode}: " + " | ".join(tail))
        times.append(dt)
    status = "PASS" if times[1] < T_SECOND_PROCESS_S else "FAIL"
    return _case("second process start" + (" (STAND-IN)" if stand_in else ""), times[1],
                 f"first {_fmt_time(times[0])}", "< 3 s", status, command=what,
                 stand_in=stand_in, first_process_s=times[0])


def print_table(cases: list[dict[str, Any]]) -> None:
    """Print the cases as a fixed-width table."""
    head = ("case", "time", "vs ev3drive", "target", "result", "others")
    rows = [(c["case"], _fmt_time(c["time_s"]), c["ratio"], c["target"], c["status"],
             _fmt_load(c.get("others_cpus"))) for c in cases]
    widths = [max(len(str(r[i])) for r in (head, *rows)) for i in range(len(head))]
    line = "  ".join("-" * w for w in widths)
    print("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)))
    print(line)
    for r in rows:
        print("  ".join(str(v).ljust(w) for v, w in zip(r, widths, strict=True)))
    print(f"others: CPUs (of {os.cpu_count()}) that other processes kept busy meanwhile")


# --- the benchmark -------------------------------------------------------------------------

def _ev3drive_block(n: int) -> list[float]:
    """Time ``n`` warm calls of the headline expression, config construction included."""
    return [_timed(lambda: simulate(SimConfig(mode="closed-loop", duration_s=DURATION_S)))[0]
            for _ in range(n)]


def _fmt_load(x: float | None) -> str:
    return "?" if x is None else f"{x:.1f}"


def main() -> dict[str, Any]:
    """Run every case, print the table and return the results as a JSON-ready dict."""
    load_start = os.getloadavg()
    cfg = SimConfig(mode="closed-loop", duration_s=DURATION_S)
    notes: list[str] = []
    cases: list[dict[str, Any]] = []
    warm: list[float] = []
    warm_load: list[float] = []

    def ev3drive_block() -> None:
        # The ev3drive timing is gathered in blocks spread over the whole benchmark, so the
        # median (and every ratio against it) sees the same machine conditions as the peers.
        with Contention() as c:
            warm.extend(_ev3drive_block(WARM_BLOCK))
        if c.others is not None:
            warm_load.append(c.others)

    # (1) ev3drive, warm. The first call in a process loads (or compiles) the machine code.
    first_s, _ = _timed(lambda: simulate(SimConfig(mode="closed-loop", duration_s=DURATION_S)))
    _ev3drive_block(3)  # warm-up
    ev3drive_block()
    ref = simulate(cfg)
    ref_angles = ref.angle_deg

    # the compiled loop alone (no config, packing or result wrapping), for the breakdown
    p, pushes = pack_params(cfg), pushes_array(cfg)
    tr, sm = np.empty((1, cfg.n_steps + 1, N_CH)), np.empty((1, N_SUM))  # one lane
    loop, fixed = engine.LOOPS[engine.kernel_kind(p)], np.empty(0)
    p = p[np.newaxis]
    with Contention() as c_kernel:
        kernel = statistics.median(
            _timed(lambda: loop(p, pushes, cfg.n_steps, tr, True, sm, fixed))[0]
            for _ in range(WARM_REPEATS))

    # (2)-(4) the peers, on the same equations
    n_peer = round(PEER_HORIZON_S / cfg.lab.ts_s)
    scale = DURATION_S / PEER_HORIZON_S
    if scale != 1.0:
        notes.append(f"python-control and scipy simulate {PEER_HORIZON_S:g} s; their times are "
                     f"scaled linearly by {scale:g} to {DURATION_S:g} s")
    ref_x_peer = float(ref.x_m[n_peer])
    peers: list[dict[str, Any]] = []

    ev3drive_block()
    with Contention() as c:
        t_ct, (ang, x) = _timed(lambda: python_control_run(cfg, n_peer))
    peers.append({"case": "python-control NonlinearIOSystem", "time_s": t_ct * scale,
                  "others_cpus": c.others, "horizon_s": PEER_HORIZON_S, "scaled": scale != 1.0,
                  "solver": "solve_ivp RK45, python-control defaults (rtol 1e-3, atol 1e-6)",
                  "agreement": _agreement(ang, float(x[10]), ref_angles, ref_x_peer)})

    ev3drive_block()
    with Contention() as c:
        t_sp, (ang, x, nfev) = _timed(lambda: scipy_run(cfg, n_peer))
    peers.append({"case": "scipy solve_ivp per sample", "time_s": t_sp * scale,
                  "others_cpus": c.others, "horizon_s": PEER_HORIZON_S, "scaled": scale != 1.0,
                  "solver": f"RK45 rtol {SCIPY_RTOL:g} atol {SCIPY_ATOL:g}", "rhs_calls": nfev,
                  "agreement": _agreement(ang, float(x[10]), ref_angles, ref_x_peer)})

    ev3drive_block()
    plain = []
    with Contention() as c:
        for _ in range(PLAIN_REPEATS):
            dt, (traces, summary) = _timed(lambda: plain_python_run(cfg))
            plain.append(dt)
    agree = _agreement(traces[:, 6:8], float(traces[-1, 10]), ref_angles, float(ref.x_m[-1]))
    agree["max_abs_diff_all_channels"] = float(np.nanmax(np.abs(traces - ref.traces)))
    peers.append({"case": "plain Python (engine loop, .py_func)",
                  "time_s": statistics.median(plain), "others_cpus": c.others,
                  "repeats": PLAIN_REPEATS, "agreement": agree})
    ev3drive_block()

    t_ev3 = statistics.median(warm)
    cases.append(_case("ev3drive simulate, 10 s warm", t_ev3, "1x", "<= 1 ms",
                       "PASS" if t_ev3 <= T_WARM_S else "FAIL", repeats=len(warm),
                       min_s=min(warm), max_s=max(warm), first_call_in_process_s=first_s,
                       others_cpus=statistics.mean(warm_load) if warm_load else None))
    cases.append(_case("  of which the compiled loop", kernel, f"{kernel / t_ev3:.2f}x", "-",
                       "info", others_cpus=c_kernel.others))
    for peer in peers:
        ratio = peer["time_s"] / t_ev3
        ok = peer["agreement"]["agrees"]
        if peer["case"].startswith("python-control"):
            target, status = ">= 2000x", "PASS" if ratio >= T_RATIO_CONTROL and ok else "FAIL"
        else:
            target, status = "-", "info" if ok else "FAIL"
        name, t = peer.pop("case"), peer.pop("time_s")
        cases.append(_case(name, t, f"{ratio:,.0f}x", target, status, ratio_value=ratio,
                           **peer))

    # (5) the batch; a small batch first so loading the four-lane loop is not timed
    warm_batch_s, _ = _timed(lambda: simulate_batch(cfg, {"Kc": np.linspace(2, 6, 4)},
                                                    traces=False, parallel=True))
    kc = np.linspace(2, 6, BATCH_N)
    runs, loads, cpus = [], [], []
    for _ in range(BATCH_REPEATS):
        with Contention() as c:
            cpu0 = time.process_time()
            dt, batch = _timed(lambda: simulate_batch(cfg, {"Kc": kc}, traces=False))
            cpus.append(time.process_time() - cpu0)  # every thread of this process
        runs.append(dt)
        loads.append(c.others)
    best = int(np.argmin(runs))
    t_batch = runs[best]
    threads = engine.batch_threads()
    per_run = t_batch / BATCH_N
    cases.append(_case(f"batch of {BATCH_N:,} runs", t_batch,
                       f"{per_run * 1e3:.3g} ms/run, {t_ev3 / per_run:.2f}x parallel gain",
                       f"<= {T_BATCH_S:g} s", "PASS" if t_batch <= T_BATCH_S else "FAIL",
                       repeats_s=runs, cpu_s=cpus[best], cpu_ms_per_run=1e3 * cpus[best] / BATCH_N,
                       others_cpus=loads[best], threads=threads, cpu_count=os.cpu_count(),
                       warm_up_batch_s=warm_batch_s,
                       diverged_runs=int(batch.summary[:, SUMMARY.index("diverged")].sum())))

    # (6) a second CLI process after a first one
    with tempfile.TemporaryDirectory(prefix="ev3drive-bench-") as tmp, Contention() as c:
        second = _second_process(Path(tmp))
    second["others_cpus"] = c.others  # over both processes; they run one after the other
    cases.append(second)
    if second.get("stand_in"):
        notes.append("second process: `ev3drive simulate` is not available yet; the stand-in "
                     "imports ev3drive and runs one closed-loop simulation (no CLI, no files)")

    load_end = os.getloadavg()
    busy = [c["others_cpus"] for c in cases if c.get("others_cpus") is not None]
    if busy and max(busy) > 0.3:
        notes.append(f"other processes kept up to {max(busy):.1f} of the {os.cpu_count()} CPUs "
                     "busy during these timings (column 'others'); times measured while the "
                     "machine is busy are slower, by up to 2x when both cores are taken")

    print(f"Simulator benchmark: closed-loop, {DURATION_S:g} s, Ts = {cfg.lab.ts_s * 1e3:g} ms, "
          f"{cfg.n_substeps} RK4 sub-steps per sample, {threads} threads")
    print_table(cases)
    print()
    print(f"Agreement with ev3drive (encoder angles, deg; a peer agrees within "
          f"{AGREE_TOL_DEG:g} deg):")
    for c in cases:
        a = c.get("agreement")
        if a:
            extra = (f", all channels {a['max_abs_diff_all_channels']:.3g}"
                     if "max_abs_diff_all_channels" in a else "")
            print(f"  {c['case']}: max |diff| {a['max_abs_angle_diff_deg']:g} deg over "
                  f"{c.get('horizon_s', DURATION_S):g} s ({a['samples_differing']} samples "
                  f"differ), at the end {a['final_angle_diff_deg']}, final x "
                  f"{a['final_x_diff_mm']:.3g} mm{extra} -> "
                  f"{'agrees' if a['agrees'] else 'DISAGREES'}")
    print(f"  ev3drive warm: median of {len(warm)} runs in {len(warm) // WARM_BLOCK} blocks "
          f"spread over the benchmark, min {_fmt_time(min(warm))}, max {_fmt_time(max(warm))}")
    print(f"  batch: {threads} threads (engine.batch_threads()), four runs per call of the "
          f"four-lane loop, best of "
          f"{BATCH_REPEATS}: {', '.join(_fmt_time(r) for r in runs)}; CPU time of the best "
          f"{_fmt_time(cpus[best])} ({1e3 * cpus[best] / BATCH_N:.3g} ms per run); load average "
          f"at the start {load_start[0]:.2f}, at the end {os.getloadavg()[0]:.2f}")
    print(f"  second process: {second.get('command')}")
    if second.get("error"):
        print(f"    error: {second['error']}")
    for n in notes:
        print(f"note: {n}")
    return {"benchmark": "sim", "config": cfg.to_dict()["sim"], "cases": cases, "notes": notes,
            "load_average": {"start": list(load_start), "end": list(load_end)}}


if __name__ == "__main__":
    main()
