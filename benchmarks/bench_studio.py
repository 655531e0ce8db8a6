"""Design-studio benchmark: a control change to updated views, measured in the browser, and a
load test of the server (:func:`load_test`: a burst of 20 connections, then 20 keep-alive
clients for 20 s against ``ev3drive studio`` in its own process; resets and p99 latency).

The studio server runs as ``ev3drive studio --port 0`` in its own process (as a student runs
it: the driver's Python, pressing keys at 60 Hz, must not share the server's GIL) on an
ephemeral port of 127.0.0.1; headless Chromium
(Debian's ``/usr/bin/chromium``, driven by Playwright) loads the page. Each change is a real key
press on a slider (ArrowRight/ArrowLeft, a trusted ``input`` event), cycling through Kc, Km, Tm,
battery, mass, Km0 (open loop), SqWaveFreq and Ts (its slider steps through the periods that
divide the 6 s ramp test), or a typed Kc never used before (``kc_new``: the slider's steps
revisit values the server has cached, a drag does not). The page itself measures
``performance.now()`` from the input event's time stamp until the frame showing the new views
has been painted (an animation frame, then a posted message): server time (four detailed-robot
runs, the linear model, JSON) plus transfer, parsing and drawing of every view. The p90 over
:data:`N_CHANGES` changes, after :data:`N_WARM` warm-up changes, is compared with the issue's
targets: 100 ms for Kc, Km and Tm (:data:`FAST_CONTROLS`), 200 ms for the others (Ts and
battery change every robot run's grid or model). The machine's load average is printed before
and after: on a shared machine the numbers move with it.

The targets hold "with one other busy process on the machine" (2 cores: every process gets a
core). The **baseline** row measures how far the machine is from that in the same run: a fixed
single-threaded workload (:func:`_reference`, NumPy and Python, about 20 ms of CPU) run between
the changes, its wall time over its CPU time (1.0 when it has a core to itself). The goal rows
compare the p90 divided by that slowdown with the target: the page's work is a chain of
single-threaded steps (the server's job, the browser's parse and drawing), each slowed by the
same factor when every runnable thread waits its turn. The raw p90 is printed beside it, and
the CPU time per change of the server's process and of the browser's processes (from
``/proc``): what the page's work costs, whatever else runs.

A change of ThDotRef, SqWaveFreq, Ts or the model box also recomputes the feasible-Kc interval
over the box (about 0.1-0.2 s, cached per box and specs); the page asks for it separately, so the
views above do not wait for it. Its arrival time is reported too (``interval_ms``), as
information.

Run: ``.venv/bin/python benchmarks/bench_studio.py`` (or ``make bench``).
"""

from __future__ import annotations

import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
os.environ.setdefault("MPLBACKEND", "Agg")

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]
TARGET_MS = 100.0  # p90, Kc/Km/Tm
SLOW_TARGET_MS = 200.0  # p90, every other control
DRAG_TARGET_MS = 150.0  # p90 trail of the views behind a 60 Hz drag of Kc
DRAG_HZ = 60.0
DRAG_STEPS = 120  # 2 s: right for the first half, back for the second
FAST_CONTROLS = ("kc", "kc_new", "km", "tm_s")
N_WARM = 8
N_CHANGES = 64
#: (slider, mode) cycled through; SqWaveFreq also changes the run length and the interval key.
CONTROLS = (("kc", "closed-loop"), ("km", "closed-loop"), ("kc_new", "closed-loop"),
            ("tm_s", "closed-loop"), ("ts_s", "closed-loop"), ("battery_v", "closed-loop"),
            ("mass_kg", "closed-loop"), ("km0", "open-loop"), ("sq_wave_freq_hz", "closed-loop"))


def _poll(page: Any, name: str, above: float, timeout_s: float = 20.0) -> None:
    """Wait until the page's counter ``window.studio[name]`` exceeds ``above``.

    The page mirrors its counters in ``<body data-NAME>`` as it paints; a MutationObserver
    on that attribute wakes this wait, so the waiting costs the page nothing between updates
    (a poll from here was a debugger call into the page's main thread every few ms, and a
    timer in the page woke it 250 times a second: both competed with the very work
    measured). (Playwright's wait_for_function would evaluate a string with eval(), which the
    page's Content-Security-Policy forbids; a function passed to page.evaluate is allowed.)"""
    page.evaluate(
        """([name, above, ms]) => new Promise((ok, fail) => {
             const done = () => window.studio && window.studio[name] > above;
             if (done()) { ok(true); return; }
             const obs = new MutationObserver(() => {
               if (done()) { obs.disconnect(); clearTimeout(timer); ok(true); }
             });
             const timer = setTimeout(() => {
               obs.disconnect();
               if (done()) ok(true); else fail(new Error(`timed out waiting for ${name}`));
             }, ms);
             obs.observe(document.body, { attributes: true, attributeFilter: ["data-" + name] });
           })""", [name, above, timeout_s * 1e3])


_fresh = iter(range(10**6))


def _drag(page: Any, where: dict[str, float] | None = None) -> list[dict[str, float]]:
    """Kc moved at 60 Hz for 2 s (a trusted key press per step, as a drag of the slider sends
    an input event per frame) and the updates painted meanwhile.

    The page coalesces the inputs that arrive while a request is in flight. For each painted
    update it records ``trail``, the time since the newest input it shows (how far the views
    trail the pointer: the issue's measure), and ``total``, the time since the earliest input it
    had not shown yet (an input's wait for its effect, an upper bound of the trail).

    ``where``, if given, receives where the time went (information, not part of the measure):
    ``wall_s`` of the key presses (2 s when the page keeps up with 60 Hz), ``main_busy`` (the
    page's main thread's task time over that wall time, Chromium's Performance domain),
    ``net_p50_ms`` (an update request's network time, sent to last byte received, from the
    Resource Timing entries) beside the page's own round trip."""
    cdp = None
    if where is not None:
        cdp = page.context.new_cdp_session(page)
        cdp.send("Performance.enable")
        page.evaluate("performance.clearResourceTimings(); "
                      "performance.setResourceTimingBufferSize(2000)")
        task0 = _task_s(cdp)
    page.focus("#rng-kc")
    start = page.evaluate("performance.now()")
    t_start = time.perf_counter()
    for k in range(DRAG_STEPS):
        page.keyboard.press("ArrowRight" if k < DRAG_STEPS // 2 else "ArrowLeft")
        wait = t_start + (k + 1) / DRAG_HZ - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
    if cdp is not None and where is not None:
        wall = time.perf_counter() - t_start
        where["wall_s"] = wall
        where["main_busy"] = (_task_s(cdp) - task0) / wall
        net = page.evaluate("performance.getEntriesByType('resource')"
                            ".filter(e => e.name.endsWith('/api/update'))"
                            ".map(e => e.responseEnd - e.startTime)")
        where["net_p50_ms"] = statistics.median(net) if net else math.nan
        cdp.detach()
    # the last input's update, then a quiet moment
    n = page.evaluate("window.studio.updates")
    deadline = time.perf_counter() + 10.0
    while time.perf_counter() < deadline:
        time.sleep(0.3)
        m = page.evaluate("window.studio.updates")
        if m == n:
            break
        n = m
    hist = page.evaluate(f"window.studio.history.filter(h => h.t0 >= {start})")
    return [{k: float(v) for k, v in h.items()} for h in hist]


def _task_s(cdp: Any) -> float:
    """Seconds of task time so far on the page's main thread (CDP Performance.getMetrics)."""
    return next(m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]
                if m["name"] == "TaskDuration")


def _reference() -> tuple[float, float]:
    """A fixed single-threaded workload: (wall, CPU) seconds (the baseline's slowdown)."""
    import numpy as np

    rng = np.random.default_rng(0)
    t0, c0 = time.perf_counter(), time.thread_time()
    acc = 0.0
    for _ in range(40):
        a = rng.standard_normal(4000)
        acc += float(np.sort(a)[100]) + sum(v * v for v in a[:2000].tolist())
    return time.perf_counter() - t0, time.thread_time() - c0


def _cpu_s(server_pid: int) -> tuple[float, float]:
    """CPU seconds (user + system) so far of the studio's server process and of the Chromium
    processes under this one: unlike wall time, what the page's work costs does not move with
    the other jobs on the machine."""
    ticks = os.sysconf("SC_CLK_TCK")
    procs: dict[int, tuple[int, str, float]] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            raw = (d / "stat").read_text()
        except OSError:
            continue
        comm = raw[raw.index("(") + 1:raw.rindex(")")]
        f = raw[raw.rindex(")") + 2:].split()
        procs[int(d.name)] = (int(f[1]), comm, (int(f[11]) + int(f[12])) / ticks)
    me = os.getpid()

    def under(pid: int) -> bool:
        while pid > 1 and pid in procs:
            pid = procs[pid][0]
            if pid == me:
                return True
        return False

    browser = sum(cpu for pid, (_, comm, cpu) in procs.items()
                  if "chrom" in comm.lower() and under(pid))
    return procs[server_pid][2] if server_pid in procs else math.nan, browser


def _press(page: Any, slider: str, key: str) -> dict[str, float]:
    n = page.evaluate("window.studio.updates")
    if slider == "kc_new":  # a Kc never shown before, as along a drag (no cache helps)
        page.fill("#num-kc", f"{3.0 + 0.0173 * next(_fresh):.4f}")
        page.press("#num-kc", "Enter")
    else:
        page.focus(f"#rng-{slider}")
        page.keyboard.press(key)
    _poll(page, "updates", n)
    h = page.evaluate("window.studio.history[window.studio.history.length - 1]")
    return {k: float(v) for k, v in h.items()}


# --- load test: 20 concurrent keep-alive clients against a studio in its own process -----------

LOAD_CLIENTS = 20
LOAD_SECONDS = 20.0
LOAD_P99_TARGET_MS = 1000.0
#: Each client waits this long after an answer before its next request: a student's page sends
#: one request at a time, at most one per control change (the page keeps one in flight).
LOAD_THINK_S = 0.5


def _start_studio_process() -> tuple[Any, str]:
    """``ev3drive studio --port 0`` in a subprocess (its own GIL, as a user runs it)."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT / "src"), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.Popen([sys.executable, "-m", "ev3drive.apps.cli", "studio", "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    assert proc.stdout is not None
    # the lab's source lines come first; the address is printed once the simulator is warm
    # and the port bound
    line = ""
    while " at http" not in line:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("ev3drive studio ended before printing its address")
    url = line.split(" at ", 1)[1].split()[0]
    return proc, url


def load_test(clients: int = LOAD_CLIENTS, seconds: float = LOAD_SECONDS,
              think_s: float = LOAD_THINK_S) -> dict[str, Any]:
    """A burst of ``clients`` simultaneous connections, then ``clients`` keep-alive clients for
    ``seconds`` (POST /api/update with each client's own Kc, Km and Ts, ``think_s`` apart).

    Counts connection resets/refusals and non-200 answers; latency percentiles of the answers.
    All traffic goes to 127.0.0.1; every loop is bounded by ``seconds``.
    """
    import http.client
    import json
    import threading
    from urllib.parse import urlparse

    proc, url = _start_studio_process()
    u = urlparse(url)
    host, port = u.hostname, u.port
    lat: list[float] = []
    resets = 0
    bad: dict[int, int] = {}
    lock = threading.Lock()
    try:
        # 1. the burst: every client opens its connection at the same moment
        barrier = threading.Barrier(clients)
        burst_ok = [0]

        def burst(i: int) -> None:
            nonlocal resets
            barrier.wait()
            try:
                c = http.client.HTTPConnection(host, port, timeout=60)
                c.request("GET", "/")
                r = c.getresponse()
                r.read()
                c.request("POST", "/api/update", json.dumps({"kc": 2 + 0.1 * i}),
                          {"Content-Type": "application/json"})
                r2 = c.getresponse()
                r2.read()
                with lock:
                    burst_ok[0] += r.status == 200 and r2.status == 200
                c.close()
            except (ConnectionError, OSError):
                with lock:
                    resets += 1

        ts = [threading.Thread(target=burst, args=(i,)) for i in range(clients)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        burst_resets = resets

        # 2. sustained: keep-alive clients for `seconds`
        end = time.monotonic() + seconds

        def client(i: int) -> None:
            nonlocal resets
            c = http.client.HTTPConnection(host, port, timeout=60)
            k = 0
            while time.monotonic() < end:
                body = json.dumps({"kc": 2 + 0.05 * ((i * 7 + k) % 40), "km": 6.5 + 0.05 * i,
                                   "ts_s": (0.004, 0.005, 0.01)[(i + k) % 3]})
                t0 = time.perf_counter()
                try:
                    c.request("POST", "/api/update", body, {"Content-Type": "application/json"})
                    r = c.getresponse()
                    r.read()
                except (ConnectionError, OSError):
                    with lock:
                        resets += 1
                    c.close()
                    c = http.client.HTTPConnection(host, port, timeout=60)
                    continue
                dt = (time.perf_counter() - t0) * 1e3
                with lock:
                    lat.append(dt)
                    if r.status != 200:
                        bad[r.status] = bad.get(r.status, 0) + 1
                k += 1
                time.sleep(think_s)
            c.close()

        ts = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
        for t in ts:
            t.start()
        for t in ts:
            t.join()
    finally:
        proc.terminate()
        proc.wait(10)
    lat.sort()

    def pct(q: float) -> float:
        return lat[min(len(lat) - 1, int(q * len(lat)))] if lat else math.nan

    ok = resets == 0 and not bad and pct(0.99) <= LOAD_P99_TARGET_MS
    res = {"case": f"{clients} keep-alive clients for {seconds:g} s, {think_s:g} s think time",
           "burst_ok": burst_ok[0], "burst_resets": burst_resets, "resets": resets,
           "non_200": bad, "requests": len(lat), "p50_ms": pct(0.5), "p90_ms": pct(0.9),
           "p99_ms": pct(0.99), "max_ms": lat[-1] if lat else math.nan,
           "target_p99_ms": LOAD_P99_TARGET_MS, "status": "PASS" if ok else "FAIL"}
    print(f"{'burst of ' + str(clients) + ' connections: ok / reset':46s} "
          f"{burst_ok[0]:5d} / {burst_resets}")
    print(f"{'sustained: requests, resets, non-200':46s} {len(lat):5d}, {resets}, {bad}")
    print(f"{'  latency p50 / p90 / p99 / max':46s} {res['p50_ms']:.0f} / {res['p90_ms']:.0f} / "
          f"{res['p99_ms']:.0f} / {res['max_ms']:.0f} ms   [{res['status']} vs p99 "
          f"{LOAD_P99_TARGET_MS:g} ms, no reset]")
    return res


def main() -> dict[str, Any]:
    """Run the benchmark; print a table and PASS/FAIL; return the results."""
    case = "control change to updated views, in the browser"
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        print("SKIP: the playwright package is not installed (pip install playwright)")
        return {"case": case, "status": "SKIP", "reason": "playwright not installed"}
    if not Path(CHROMIUM).exists():
        print(f"SKIP: {CHROMIUM} not found (apt-get install chromium)")
        return {"case": case, "status": "SKIP", "reason": f"{CHROMIUM} missing"}

    load_before = os.getloadavg()
    proc, url = _start_studio_process()
    profile = tempfile.mkdtemp(prefix="ev3drive-bench-chromium-")
    samples: list[dict[str, float]] = []
    slow: list[float] = []  # the baseline: wall / CPU of the reference workload
    per_control: dict[str, list[float]] = {}
    try:
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
                viewport={"width": 1600, "height": 1400})
            page = ctx.new_page()
            t0 = time.perf_counter()
            page.goto(url)
            _poll(page, "updates", 0)
            first_ms = (time.perf_counter() - t0) * 1e3
            mode = "closed-loop"
            for i in range(N_WARM + N_CHANGES):
                if i == N_WARM:
                    cpu0 = _cpu_s(proc.pid)
                slider, want = CONTROLS[i % len(CONTROLS)]
                if want != mode:
                    n = page.evaluate("window.studio.updates")
                    page.select_option("#mode", want)
                    _poll(page, "updates", n)
                    mode = want
                key = "ArrowRight" if (i // len(CONTROLS)) % 2 == 0 else "ArrowLeft"
                s = _press(page, slider, key)
                if i % 4 == 0:
                    w, cpu = _reference()
                    slow.append(w / cpu if cpu > 0 else math.nan)
                if i >= N_WARM:
                    samples.append(s)
                    per_control.setdefault(slider, []).append(s["total"])
            cpu1 = _cpu_s(proc.pid)
            server_cpu_ms = (cpu1[0] - cpu0[0]) / N_CHANGES * 1e3
            browser_cpu_ms = (cpu1[1] - cpu0[1]) / N_CHANGES * 1e3
            where: dict[str, float] = {}
            drag = _drag(page, where)
            # the interval after a box-changing control: time until it is drawn
            n = page.evaluate("window.studio.intervals")
            page.fill("#num-thdot_ref_deg_s", "205")
            t1 = time.perf_counter()
            page.press("#num-thdot_ref_deg_s", "Enter")
            _poll(page, "intervals", n)
            interval_ms = (time.perf_counter() - t1) * 1e3
            ctx.close()
    finally:
        proc.terminate()
        proc.wait(10)
        shutil.rmtree(profile, ignore_errors=True)

    tot = [s["total"] for s in samples]
    med = statistics.median(tot)

    def p90(v: list[float]) -> float:
        return sorted(v)[int(0.9 * (len(v) - 1))]

    fast = [v for k, vs in per_control.items() if k in FAST_CONTROLS for v in vs]
    slow_c = [v for k, vs in per_control.items() if k not in FAST_CONTROLS for v in vs]
    trail = [h["trail"] for h in drag]
    waits = [h["total"] for h in drag]
    drag_p90 = p90(trail) if trail else math.inf
    factor = max(1.0, statistics.median(slow))  # a core to itself at best
    fast_n, slow_n, drag_n = p90(fast) / factor, p90(slow_c) / factor, drag_p90 / factor
    goals = [
        {"case": "single change of Kc, Km or Tm: p90 / baseline", "p90_ms": p90(fast),
         "baseline_slowdown": factor, "p90_at_one_busy_ms": fast_n, "target_ms": TARGET_MS,
         "status": "PASS" if fast_n <= TARGET_MS else "FAIL"},
        {"case": "single change of the other controls: p90 / baseline",
         "p90_ms": p90(slow_c), "baseline_slowdown": factor, "p90_at_one_busy_ms": slow_n,
         "target_ms": SLOW_TARGET_MS,
         "status": "PASS" if slow_n <= SLOW_TARGET_MS else "FAIL"},
        {"case": "60 Hz drag of Kc: views trail p90 / baseline", "trail_p90_ms": drag_p90,
         "baseline_slowdown": factor, "trail_p90_at_one_busy_ms": drag_n,
         "updates_painted": len(trail), "main_thread_busy": where.get("main_busy", math.nan),
         "target_ms": DRAG_TARGET_MS,
         "status": "PASS" if drag_n <= DRAG_TARGET_MS else "FAIL"},
    ]
    ok = all(g["status"] == "PASS" for g in goals)  # the run's verdict: each goal met
    res = {
        "case": case,
        "median_ms": med,
        "baseline_slowdown": factor, "baseline_samples": len(slow),
        "cpu_per_change_server_ms": server_cpu_ms, "cpu_per_change_browser_ms": browser_cpu_ms,
        "p90_fast_ms": p90(fast), "p90_slow_ms": p90(slow_c),
        "p90_fast_at_one_busy_ms": fast_n, "p90_slow_at_one_busy_ms": slow_n,
        "drag_trail_p90_at_one_busy_ms": drag_n,
        "p90_ms": p90(tot),
        "max_ms": max(tot),
        "server_median_ms": statistics.median(s["server"] for s in samples),
        "round_trip_median_ms": statistics.median(s["roundTrip"] for s in samples),
        "render_median_ms": statistics.median(s["render"] for s in samples),
        "n_changes": len(tot),
        "per_control_median_ms": {k: statistics.median(v) for k, v in per_control.items()},
        "first_load_ms": first_ms,
        "drag_updates": len(trail), "drag_trail_p90_ms": drag_p90,
        "drag_trail_max_ms": max(trail) if trail else math.inf,
        "drag_input_to_paint_p90_ms": p90(waits) if waits else math.inf,
        "drag_target_ms": DRAG_TARGET_MS,
        "drag_keys_wall_s": where.get("wall_s", math.nan),
        "drag_main_thread_busy": where.get("main_busy", math.nan),
        "drag_network_p50_ms": where.get("net_p50_ms", math.nan),
        "drag_round_trip_p50_ms": statistics.median(h["roundTrip"] for h in drag)
        if drag else math.nan,
        "interval_ms": interval_ms,
        "target_ms": TARGET_MS, "slow_target_ms": SLOW_TARGET_MS,
        "load_average_before": load_before, "load_average_after": os.getloadavg(),
        "status": "PASS" if ok else "FAIL",
        # the three goals as rows of their own (the results file shows each with its verdict)
        "goals": goals,
    }
    print(f"{'load average before / after (1, 5, 15 min)':46s} "
          f"{' '.join(f'{v:.2f}' for v in load_before)} / "
          f"{' '.join(f'{v:.2f}' for v in res['load_average_after'])}")
    print(f"{'baseline: reference workload, wall / CPU':46s} {factor:8.2f} x    "
          f"(1.00 = a core to itself; median of {len(slow)})")
    print(f"{'control change -> views painted: p90 Kc/Km/Tm':46s} {p90(fast):8.1f} ms   "
          f"/ {factor:.2f} = {fast_n:.1f} ms  "
          f"[{'PASS' if fast_n <= TARGET_MS else 'FAIL'} vs {TARGET_MS:g} ms]")
    print(f"{'  p90 of the other controls':46s} {p90(slow_c):8.1f} ms   "
          f"/ {factor:.2f} = {slow_n:.1f} ms  "
          f"[{'PASS' if slow_n <= SLOW_TARGET_MS else 'FAIL'} vs {SLOW_TARGET_MS:g} ms]")
    print(f"{'  median / p90 / max, all':46s} {med:8.1f} / {res['p90_ms']:.1f} / "
          f"{res['max_ms']:.1f} ms")
    print(f"{'  server: views (4 robot runs + linear model)':46s} "
          f"{res['server_median_ms']:8.1f} ms")
    print(f"{'  request round trip (incl. JSON both ends)':46s} "
          f"{res['round_trip_median_ms']:8.1f} ms")
    print(f"{'  drawing the views in sight (one frame)':46s} {res['render_median_ms']:8.1f} ms")
    print(f"{'CPU per change: the studio server process':46s} {server_cpu_ms:8.1f} ms")
    print(f"{'CPU per change: the browser (every process)':46s} {browser_cpu_ms:8.1f} ms")
    for k, v in res["per_control_median_ms"].items():
        print(f"{'  ' + k:46s} {v:8.1f} ms")
    print(f"{'60 Hz drag of Kc, 2 s: views trail, p90 / max':46s} {drag_p90:8.1f} / "
          f"{res['drag_trail_max_ms']:.1f} ms ({len(trail)} updates painted), / {factor:.2f} = "
          f"{drag_n:.1f} ms  [{'PASS' if drag_n <= DRAG_TARGET_MS else 'FAIL'} vs "
          f"{DRAG_TARGET_MS:g} ms]")
    print(f"{'  earliest input not yet shown -> painted, p90':46s} "
          f"{res['drag_input_to_paint_p90_ms']:8.1f} ms (info)")
    print(f"{'  where it waits: the 120 key presses took':46s} {res['drag_keys_wall_s']:8.2f} s   "
          f"(2 s at 60 Hz); page main thread busy {100 * res['drag_main_thread_busy']:.0f} %")
    print(f"{'  update: network / page round trip, p50':46s} {res['drag_network_p50_ms']:8.1f} / "
          f"{res['drag_round_trip_p50_ms']:.1f} ms (the rest waits for the main thread)")
    print(f"{'first page load to first views':46s} {first_ms:8.1f} ms")
    print(f"{'feasible-Kc interval after ThDotRef (info)':46s} {interval_ms:8.1f} ms")
    res["load"] = load_test()
    return res


if __name__ == "__main__":
    r = main()
    sys.exit(0 if r.get("status") in ("PASS", "SKIP") else 1)
