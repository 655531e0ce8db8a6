"""Design-studio benchmark: a control change to updated views, measured in the browser.

The studio server runs in this process on an ephemeral port of 127.0.0.1; headless Chromium
(Debian's ``/usr/bin/chromium``, driven by Playwright) loads the page. Each change is a real key
press on a slider (ArrowRight/ArrowLeft, a trusted ``input`` event), cycling through Kc, Km, Tm,
battery, mass, Km0 (open loop) and SqWaveFreq. The page itself measures ``performance.now()``
from the input event's time stamp to two animation frames after the new views were drawn (so
paint is included): server time (four detailed-robot runs, the linear model, JSON) plus transfer,
parsing and drawing of every view. The median over :data:`N_CHANGES` changes, after
:data:`N_WARM` warm-up changes, is compared with the issue's 150 ms.

A change of ThDotRef, SqWaveFreq, Ts or the model box also recomputes the feasible-Kc interval
over the box (about 0.1-0.2 s, cached per box and specs); the page asks for it separately, so the
views above do not wait for it. Its arrival time is reported too (``interval_ms``), as
information.

Run: ``.venv/bin/python benchmarks/bench_studio.py`` (or ``make bench``).
"""

from __future__ import annotations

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
TARGET_MS = 150.0
N_WARM = 5
N_CHANGES = 21
#: (slider, mode) cycled through; SqWaveFreq also changes the run length and the interval key.
CONTROLS = (("kc", "closed-loop"), ("km", "closed-loop"), ("tm_s", "closed-loop"),
            ("battery_v", "closed-loop"), ("mass_kg", "closed-loop"), ("km0", "open-loop"),
            ("sq_wave_freq_hz", "closed-loop"))


def _poll(page: Any, expr: str, timeout_s: float = 20.0) -> Any:
    # Playwright's wait_for_function evaluates strings with eval(), which the page's
    # Content-Security-Policy forbids; page.evaluate goes through the debugger and is allowed.
    t_end = time.monotonic() + timeout_s
    while True:
        v = page.evaluate(expr)
        if v:
            return v
        if time.monotonic() > t_end:
            raise TimeoutError(f"timed out waiting for {expr}")
        time.sleep(0.005)


def _press(page: Any, slider: str, key: str) -> dict[str, float]:
    n = page.evaluate("window.studio.updates")
    page.focus(f"#rng-{slider}")
    page.keyboard.press(key)
    _poll(page, f"window.studio.updates > {n}")
    h = page.evaluate("window.studio.history[window.studio.history.length - 1]")
    return {k: float(v) for k, v in h.items()}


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

    from ev3drive.apps.studio.server import start_background

    srv, _ = start_background("127.0.0.1", 0)
    profile = tempfile.mkdtemp(prefix="ev3drive-bench-chromium-")
    samples: list[dict[str, float]] = []
    per_control: dict[str, list[float]] = {}
    try:
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
                viewport={"width": 1600, "height": 1400})
            page = ctx.new_page()
            t0 = time.perf_counter()
            page.goto(srv.url)
            _poll(page, "window.studio && window.studio.updates >= 1")
            first_ms = (time.perf_counter() - t0) * 1e3
            mode = "closed-loop"
            for i in range(N_WARM + N_CHANGES):
                slider, want = CONTROLS[i % len(CONTROLS)]
                if want != mode:
                    n = page.evaluate("window.studio.updates")
                    page.select_option("#mode", want)
                    _poll(page, f"window.studio.updates > {n}")
                    mode = want
                key = "ArrowRight" if (i // len(CONTROLS)) % 2 == 0 else "ArrowLeft"
                s = _press(page, slider, key)
                if i >= N_WARM:
                    samples.append(s)
                    per_control.setdefault(slider, []).append(s["total"])
            # the interval after a box-changing control: time until it is drawn
            n = page.evaluate("window.studio.intervals")
            page.fill("#num-thdot_ref_deg_s", "205")
            t1 = time.perf_counter()
            page.press("#num-thdot_ref_deg_s", "Enter")
            _poll(page, f"window.studio.intervals > {n}")
            interval_ms = (time.perf_counter() - t1) * 1e3
            ctx.close()
    finally:
        srv.shutdown()
        srv.server_close()
        shutil.rmtree(profile, ignore_errors=True)

    tot = [s["total"] for s in samples]
    med = statistics.median(tot)
    res = {
        "case": case,
        "median_ms": med,
        "p90_ms": sorted(tot)[int(0.9 * (len(tot) - 1))],
        "max_ms": max(tot),
        "server_median_ms": statistics.median(s["server"] for s in samples),
        "round_trip_median_ms": statistics.median(s["roundTrip"] for s in samples),
        "render_median_ms": statistics.median(s["render"] for s in samples),
        "n_changes": len(tot),
        "per_control_median_ms": {k: statistics.median(v) for k, v in per_control.items()},
        "first_load_ms": first_ms,
        "interval_ms": interval_ms,
        "target_ms": TARGET_MS,
        "status": "PASS" if med < TARGET_MS else "FAIL",
    }
    print(f"{'control change -> views painted (median)':46s} {med:8.1f} ms   "
          f"[{res['status']} vs {TARGET_MS:g} ms]")
    print(f"{'  p90 / max':46s} {res['p90_ms']:8.1f} / {res['max_ms']:.1f} ms")
    print(f"{'  server: views (4 robot runs + linear model)':46s} "
          f"{res['server_median_ms']:8.1f} ms")
    print(f"{'  request round trip (incl. JSON both ends)':46s} "
          f"{res['round_trip_median_ms']:8.1f} ms")
    print(f"{'  drawing every view':46s} {res['render_median_ms']:8.1f} ms")
    for k, v in res["per_control_median_ms"].items():
        print(f"{'  ' + k:46s} {v:8.1f} ms")
    print(f"{'first page load to first views':46s} {first_ms:8.1f} ms")
    print(f"{'feasible-Kc interval after ThDotRef (info)':46s} {interval_ms:8.1f} ms")
    return res


if __name__ == "__main__":
    r = main()
    sys.exit(0 if r.get("status") in ("PASS", "SKIP") else 1)
