"""Certificate engine benchmark: chunked runs in process and on a Dask LocalCluster.

Cases (robots are the default population, Kc 3.6 closed loop, seed 0):

baseline
    Today's path: the two compiled batches of ``verify_robustness`` (triangle and ramp,
    ``simulate_batch(..., traces=False)``) and the judge, on all ``N_INPROC`` robots at once.
in-process
    :func:`ev3drive.validate.runner.run_chunks` on the same robots in chunks of
    :data:`DEFAULT_CHUNK`. Target: at least 90 % of the baseline's robots/s.
chunk-size study
    ``run_chunks`` in process with chunks of 250, 1000 and 4000 robots.
LocalCluster
    ``run_chunks`` on a ``LocalCluster`` of 2 single-threaded worker processes (each numba
    batch gets one core) against in-process on ``N_LARGE`` robots. Target: at least 85 % of the
    in-process robots/s. The cluster's start-up is timed separately and not counted.

Sizes come from the environment: ``EV3DRIVE_BENCH_CERT_N`` (default 8000) and
``EV3DRIVE_BENCH_CERT_LARGE`` (default 100000, the issue's run; set it lower on a busy
machine). The per-chunk cost printed here is what the README's cluster scaling estimate uses.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from ev3drive.model.params import LabParams
from ev3drive.sim.engine import SUMMARY
from ev3drive.sim.run import simulate_batch
from ev3drive.validate.population import default_population
from ev3drive.validate.runner import DEFAULT_CHUNK, Design, run_chunks
from ev3drive.validate.verify import _configs, _judge, make_controller

N_INPROC = int(os.environ.get("EV3DRIVE_BENCH_CERT_N", "8000"))
N_LARGE = int(os.environ.get("EV3DRIVE_BENCH_CERT_LARGE", "100000"))
#: Interleaved repetitions of the baseline and the in-process chunks (the ratio's median).
REPEATS = 3
LAB = LabParams(kc=3.6)
DESIGN = Design("closed-loop", make_controller("closed-loop", LAB), LAB)
POP = default_population()


def _baseline(n: int) -> float:
    variations = POP.draw(0, 0, n, DESIGN.robot)  # the robots run_chunks(seed 0) runs
    tri_cfg, ramp_cfg = _configs(DESIGN.kind, DESIGN.controller, DESIGN.robot, DESIGN.lab, 0,
                                 False)
    t0 = time.perf_counter()
    tri = simulate_batch(tri_cfg, variations, traces=False)
    rmp = simulate_batch(ramp_cfg, variations, traces=False)
    for i in range(n):
        _judge(dict(zip(SUMMARY, map(float, tri.summary[i]), strict=True)),
               dict(zip(SUMMARY, map(float, rmp.summary[i]), strict=True)), LAB, DESIGN.robot)
    return time.perf_counter() - t0


def _chunked(n: int, chunk: int, client: Any = None, threads: int | None = None) -> float:
    t0 = time.perf_counter()
    table = run_chunks(DESIGN, POP, n, 0, chunk_size=chunk, client=client, threads=threads)
    dt = time.perf_counter() - t0
    assert table["robot"].size == n
    return dt


def main() -> dict[str, Any]:
    """Run the cases, print a table and return the results."""
    _chunked(200, 100)  # compile / load the numba cache outside the timings
    out: dict[str, Any] = {"robots": N_INPROC, "large_robots": N_LARGE}
    # interleaved, median of REPEATS: the machine is shared, and a single pair can be off by 10 %
    pairs = [(_baseline(N_INPROC), _chunked(N_INPROC, DEFAULT_CHUNK)) for _ in range(REPEATS)]
    base = float(np.median([b for b, _ in pairs]))
    inproc = float(np.median([c for _, c in pairs]))
    ratio = float(np.median([b / c for b, c in pairs]))
    out["baseline_robots_per_s"] = N_INPROC / base
    out["inprocess_robots_per_s"] = N_INPROC / inproc
    out["repeats"] = REPEATS
    out["inprocess_vs_baseline"] = {"ratio": ratio, "target": 0.9,
                                    "status": "ok" if ratio >= 0.9 else "FAIL"}
    print(f"baseline (simulate_batch x2 + judge): {N_INPROC / base:8.0f} robots/s")
    print(f"in-process chunks of {DEFAULT_CHUNK}:     {N_INPROC / inproc:8.0f} robots/s "
          f"({100 * ratio:.0f} % of baseline, median of {REPEATS} interleaved pairs; "
          "target 90 %)")
    study = {}
    for chunk in (250, 1000, 4000):
        dt = _chunked(N_INPROC, chunk)
        study[str(chunk)] = {"robots_per_s": N_INPROC / dt,
                             "s_per_chunk": dt / -(-N_INPROC // chunk)}
        print(f"  chunk {chunk:5d}: {N_INPROC / dt:8.0f} robots/s, "
              f"{1e3 * dt / -(-N_INPROC // chunk):.0f} ms per chunk")
    out["chunk_study"] = study
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        startup = time.perf_counter() - t0
        _chunked(400, 100, client, 1)  # each worker loads the numba cache
        dask_dt = _chunked(N_LARGE, DEFAULT_CHUNK, client, 1)
    local_dt = _chunked(N_LARGE, DEFAULT_CHUNK)
    r = local_dt / dask_dt
    out["cluster"] = {"startup_s": startup, "dask_s": dask_dt, "inprocess_s": local_dt,
                      "dask_robots_per_s": N_LARGE / dask_dt,
                      "inprocess_robots_per_s": N_LARGE / local_dt,
                      "s_per_chunk_per_worker": 2 * dask_dt / -(-N_LARGE // DEFAULT_CHUNK),
                      "ratio": r, "target": 0.85, "status": "ok" if r >= 0.85 else "FAIL"}
    print(f"{N_LARGE} robots: in-process {local_dt:.1f} s, LocalCluster 2 workers "
          f"{dask_dt:.1f} s ({100 * r:.0f} % of in-process throughput, target 85 %; "
          f"start-up {startup:.1f} s)")
    out["large_under_2_min"] = {"seconds": local_dt, "target": 120.0,
                                "status": "ok" if min(local_dt, dask_dt) < 120 else "FAIL"}
    return out


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
