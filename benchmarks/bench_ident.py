"""Benchmark of identification: one two-motor fit of a 10 s log, and a 40-point sweep.

Targets: the fit under 100 ms, the sweep (simulate and fit) under 5 s.

The peer, measured in the same run, is what one would write with SciPy alone:
``scipy.optimize.curve_fit`` of Km, Tm and the initial angle per motor, each evaluation
simulating G(s) with ``scipy.signal.lsim`` (zero-order hold input, ``interp=False``). For the
sweep the peer simulates and fits 8 of the 40 points one run at a time, scaled to 40.

Run: ``.venv/bin/python benchmarks/bench_ident.py`` (times are best of several repeats, after one
warm-up call that compiles the numba kernels).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import optimize, signal

from ev3drive.ident.fit import identify
from ev3drive.ident.logs import IdentData
from ev3drive.ident.sweep import run_sweep
from ev3drive.model.params import LabParams
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate

TARGET_FIT_S = 0.100
TARGET_SWEEP_S = 5.0


def best_of(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of ``repeat`` calls, s."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def peer_fit(data: IdentData) -> list[tuple[float, float]]:
    """curve_fit + lsim, one motor at a time; returns (Km, Tm) per motor."""
    t = np.asarray(data.time_s) - data.time_s[0]
    out = []
    for i in range(len(data.wheels)):
        u = np.asarray(data.command_pct[:, i])
        y = np.asarray(data.angle_deg[:, i])

        def model(tt: np.ndarray, km: float, tm: float, th0: float, u: np.ndarray = u
                  ) -> np.ndarray:
            sys = signal.lti([km], [tm, 1.0, 0.0])
            _, yy, _ = signal.lsim(sys, u, tt, interp=False)
            return yy + th0

        p, _ = optimize.curve_fit(model, t, y, p0=[5.0, 0.2, float(y[0])],
                                  bounds=([1e-3, 1e-3, -np.inf], [100.0, 5.0, np.inf]))
        out.append((float(p[0]), float(p[1])))
    return out


def _case(name: str, time_s: float, ratio: str, target: str, status: str,
          **extra: Any) -> dict[str, Any]:
    return {"case": name, "time_s": time_s, "ratio": ratio, "target": target,
            "status": status, **extra}


def main() -> dict[str, Any]:
    """Print the timings, the targets and the ratios to the peer; return them for ``run.py``."""
    cfg = SimConfig(mode="identify", lab=LabParams(vm_pct=30, sq_wave_freq_hz=1 / 6),
                    duration_s=10.0)
    data = IdentData.from_sim(simulate(cfg))
    identify(data)  # warm-up (numba kernels, caches)
    run_sweep()
    t_fit = best_of(lambda: identify(data), 7)
    res = identify(data)
    t_peer = best_of(lambda: peer_fit(data), 2)
    peer = peer_fit(data)
    cases = [
        _case("two-motor fit, 10 s log", t_fit, "1x", f"< {TARGET_FIT_S * 1e3:.0f} ms",
              "PASS" if t_fit < TARGET_FIT_S else "FAIL", n_samples=data.n_samples,
              km={w.wheel: w.km for w in res.wheels}, tm_s={w.wheel: w.tm_s for w in res.wheels}),
        _case("peer: curve_fit + lsim, same log", t_peer, f"{t_peer / t_fit:.1f}x", "-", "info",
              km=[k for k, _ in peer], tm_s=[t for _, t in peer]),
    ]
    print(f"two-motor fit of a 10 s log ({data.n_samples} samples):")
    print(f"  ev3drive.identify   {t_fit * 1e3:8.1f} ms  (target < {TARGET_FIT_S * 1e3:.0f} ms: "
          f"{'ok' if t_fit < TARGET_FIT_S else 'MISSED'}); includes the shared minimax pair "
          "and intervals")
    print(f"  curve_fit + lsim    {t_peer * 1e3:8.1f} ms  (no delay, no intervals, no shared "
          "pair)")
    print(f"  ratio peer/ev3drive {t_peer / t_fit:8.1f} x")
    for w, (km, tm) in zip(res.wheels, peer, strict=True):
        print(f"    {w.wheel}: ev3drive Km {w.km:.4f} Tm {w.tm_s:.4f} | peer Km {km:.4f} "
              f"Tm {tm:.4f}")

    t_sweep = best_of(run_sweep, 3)
    sw = run_sweep()
    nf = len(sw.axes["freq_hz"])
    # 8 of the 40 points, one per Vm, rotating through the frequencies: the peer is slow
    subset = [p for i, p in enumerate(sw.points) if i % nf == (i // nf) % nf]

    def peer_sweep() -> None:
        from ev3drive.sim.run import simulate_batch  # the peer gets the same simulations

        for p in subset:
            c = SimConfig(mode="identify", lab=LabParams(vm_pct=p.vm_pct,
                                                         sq_wave_freq_hz=p.freq_hz),
                          duration_s=p.duration_s)
            b = simulate_batch(c)
            peer_fit(IdentData(b.time_s, b.command_pct[0], b.angle_deg[0]))

    t_psweep = best_of(peer_sweep, 1) * len(sw.points) / len(subset)
    rg = sw.ranges
    cases += [
        _case("40-point sweep, simulate and fit", t_sweep, "1x", f"< {TARGET_SWEEP_S:.0f} s",
              "PASS" if t_sweep < TARGET_SWEEP_S else "FAIL", n_points=len(sw.points),
              ranges=dataclasses.asdict(rg)),
        _case("peer: per-run sim + curve_fit/lsim (8 points, scaled to 40)", t_psweep,
              f"{t_psweep / t_sweep:.1f}x", "-", "info"),
    ]
    print(f"40-point sweep (Vm x frequency, simulate and fit, {len(sw.points)} points):")
    print(f"  ev3drive.run_sweep  {t_sweep:8.2f} s   (target < {TARGET_SWEEP_S:.0f} s: "
          f"{'ok' if t_sweep < TARGET_SWEEP_S else 'MISSED'})")
    print(f"  per-run sim + curve_fit/lsim {t_psweep:8.2f} s   (measured on {len(subset)} "
          f"points, scaled to {len(sw.points)})")
    print(f"  ratio peer/ev3drive {t_psweep / t_sweep:8.1f} x")
    print(f"  ranges: Km [{rg.km_min:.3f}, {rg.km_max:.3f}] (Km0 {rg.km0:.3f}), "
          f"Tm [{rg.tm_min_s:.4f}, {rg.tm_max_s:.4f}] s (Tm0 {rg.tm0_s:.4f})")
    return {"cases": cases}


if __name__ == "__main__":
    main()
