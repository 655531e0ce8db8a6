"""Where the 10,000-run batch's time goes: the RK4 sub-step.

Three measurements, printed as one table:

1. **Cost per run against the number of sub-steps** (a batch of ``N_RUNS`` closed-loop runs of
   10 s at 3, 4, 6 and 8 RK4 sub-steps per 5 ms sample, CPU time of the batch's threads, best
   of 3): the slope is the cost of one sub-step of every sample, the intercept the sample
   loop's own work (controller, signals, summaries).
2. **One dependency chain or two**: the plant's ``rk4_step`` on one state for ``STEPS`` steps,
   and on two independent states interleaved in the same loop for ``STEPS / 2`` steps each. If
   the step were bound by the latency of its dependent operations, the second would take less
   time per step (the core would overlap the two chains); the same time per step means the
   step is bound by the work itself.
3. **Accuracy of 3 sub-steps**: the largest angle error against ``solve_ivp`` (DOP853, the
   reference of ``tests/test_engine_accuracy.py``) over 10 s, for 4 (the default) and 3
   sub-steps; the engine promises 0.01 degree.

Run: ``.venv/bin/python benchmarks/bench_rk4.py`` (about a minute; part of ``make bench``).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from ev3drive.model.plant import INITIAL_STATE, derive_coeffs, rk4_step  # noqa: E402
from ev3drive.sim.config import SimConfig  # noqa: E402
from ev3drive.sim.packing import pack_params  # noqa: E402
from ev3drive.sim.run import simulate, simulate_batch  # noqa: E402

__all__ = ["main"]

N_RUNS = 4000
SUBSTEPS = (3, 4, 6, 8)
STEPS = 800_000
H_S = 0.00125  # the default sub-step at Ts = 5 ms


@njit
def _one_chain(p: np.ndarray, n: int) -> float:  # pragma: no cover - compiled
    q = derive_coeffs(p)
    s = INITIAL_STATE
    for k in range(n):
        d = 0.3 if (k // 500) % 2 else -0.3
        s = rk4_step(H_S, s, d, 0.9 * d, 0.0, 0.0, q)
    return s[1]


@njit
def _two_chains(p: np.ndarray, n: int) -> float:  # pragma: no cover - compiled
    q = derive_coeffs(p)
    s = INITIAL_STATE
    s2 = INITIAL_STATE
    for k in range(n):
        d = 0.3 if (k // 500) % 2 else -0.3
        s = rk4_step(H_S, s, d, 0.9 * d, 0.0, 0.0, q)
        s2 = rk4_step(H_S, s2, -d, 0.8 * d, 0.0, 0.0, q)
    return s[1] + s2[1]


def _batch_cpu_per_run(substeps: int) -> float:
    cfg = SimConfig(mode="closed-loop", duration_s=10.0, substeps=substeps)
    kc = np.linspace(2.0, 6.0, N_RUNS)
    simulate_batch(cfg, {"Kc": kc[:300]}, traces=False, parallel=True)  # load the kernel
    best = np.inf
    for _ in range(3):
        c0 = time.process_time()
        simulate_batch(cfg, {"Kc": kc}, traces=False, parallel=True)
        best = min(best, time.process_time() - c0)
    return best / N_RUNS


def _accuracy(substeps: int) -> float:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_engine_accuracy import _reference_run, _unquantised

    cfg = _unquantised(mode="identify", duration_s=10.0, substeps=substeps)
    return float(np.max(np.abs(simulate(cfg).angle_deg - _reference_run(cfg))))


def main() -> dict[str, Any]:
    """Run the three measurements, print them and return them."""
    per_run = {m: _batch_cpu_per_run(m) for m in SUBSTEPS}
    slope, icept = np.polyfit(list(per_run), list(per_run.values()), 1)
    p = pack_params(SimConfig(mode="closed-loop", duration_s=10.0))
    _one_chain(p, 10)
    _two_chains(p, 10)
    one, two = [], []
    for _ in range(3):
        t0 = time.perf_counter()
        _one_chain(p, STEPS)
        one.append((time.perf_counter() - t0) / STEPS)
        t0 = time.perf_counter()
        _two_chains(p, STEPS // 2)
        two.append((time.perf_counter() - t0) / STEPS)
    acc = {m: _accuracy(m) for m in (4, 3)}
    print(f"batch of {N_RUNS} closed-loop runs of 10 s, CPU per run (best of 3):")
    for m, v in per_run.items():
        print(f"  {m} sub-steps: {v * 1e6:7.1f} us")
    print(f"  fit: {slope * 1e6:.1f} us per sub-step of every sample, {icept * 1e6:.1f} us "
          f"the sample loop itself ({slope / 2000 * 1e9:.0f} ns per RK4 step)")
    print(f"rk4_step, one chain: {min(one) * 1e9:.1f} ns/step; two chains interleaved: "
          f"{min(two) * 1e9:.1f} ns/step (best of 3)")
    for m, v in acc.items():
        print(f"max angle error against solve_ivp over 10 s, {m} sub-steps: {v:.2e} deg "
              f"(promised: 0.01)")
    return {"cpu_per_run_s": per_run, "per_substep_s": slope, "loop_s": icept,
            "one_chain_s_per_step": min(one), "two_chains_s_per_step": min(two),
            "max_error_deg": acc}


if __name__ == "__main__":
    main()
