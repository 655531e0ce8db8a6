"""The design studio end to end: headless Chromium (Debian's) driven by Playwright.

Every request the page makes is routed through the test: those to 127.0.0.1 go on, any other is
aborted and recorded, and the last test asserts there were none.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from fractions import Fraction
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import pytest

pw = pytest.importorskip("playwright.sync_api")

from ev3drive.apps.studio.server import start_background  # noqa: E402
from ev3drive.design.proportional import saturation_limit_kc  # noqa: E402
from ev3drive.io.paramfile import load_param_file  # noqa: E402
from ev3drive.model.controllers import open_loop_inverse  # noqa: E402
from ev3drive.model.params import FeedbackSpecs  # noqa: E402
from ev3drive.sim.config import SimConfig  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]

if not CHROMIUM.exists():
    # on CI the browser is part of the machine (.ci/run installs it): a missing one is a failure,
    # not a green run without the studio's end-to-end test
    if os.environ.get("CI", "").strip().lower() in ("1", "true", "yes"):
        pytest.fail(f"{CHROMIUM} not found on CI (.ci/run installs Debian's chromium)",
                    pytrace=False)
    pytest.skip(f"{CHROMIUM} not found (apt-get install chromium)", allow_module_level=True)


class Requests:
    """Every URL the browser asked for, and those that did not go to 127.0.0.1."""

    def __init__(self) -> None:
        self.seen: list[str] = []
        self.blocked: list[str] = []

    def route(self, route: Any) -> None:
        url = route.request.url
        self.seen.append(url)
        if urlparse(url).hostname == "127.0.0.1":
            route.continue_()
        else:
            self.blocked.append(url)
            route.abort()


VIEWPORTS = [(1440, 900), (1024, 768)]


@pytest.fixture(scope="module", params=VIEWPORTS, ids=lambda v: f"{v[0]}x{v[1]}")
def studio(request, tmp_path_factory):
    width, height = request.param
    srv, _ = start_background("127.0.0.1", 0)
    reqs = Requests()
    with pw.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("chromium-profile")), executable_path=str(CHROMIUM),
            headless=True, args=ARGS, accept_downloads=True,
            viewport={"width": width, "height": height})
        ctx.route("**/*", reqs.route)
        page = ctx.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(srv.url)
        wait(page, "window.studio && window.studio.updates >= 1 && !window.studio.busy")
        page.studio_url = srv.url  # type: ignore[attr-defined]
        yield page, reqs, errors
        ctx.close()
    srv.shutdown()
    srv.server_close()


def wait(page: Any, expr: str, timeout_s: float = 30.0) -> Any:
    # page.wait_for_function evaluates with eval(), which the page's CSP forbids (as it should).
    end = time.monotonic() + timeout_s
    while True:
        v = page.evaluate(expr)
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {expr}")
        time.sleep(0.02)


def settle(page: Any, n_before: int) -> None:
    """Wait until an update newer than ``n_before`` is shown and none is pending."""
    wait(page, f"window.studio.updates > {n_before} && !window.studio.busy")


def verdict(page: Any, spec: str, model: str) -> str:
    return page.inner_text(f'#specs td[data-spec="{spec}"][data-model="{model}"] b')


def test_page_draws_every_view_from_its_own_server(studio):
    page, reqs, errors = studio
    assert errors == []
    assert page.locator("#specs td.verdict").count() == 6
    for spec in ("stability", "ramp", "saturation"):
        assert verdict(page, spec, "linear") == "PASS" and verdict(page, spec, "robot") == "PASS"
    # the plots out of view were not drawn: each draws the newest answer once it is seen
    assert page.evaluate("window.studio.deferred") > 0
    for plot in PLOTS:
        _shown(page, f"plot-{plot}")
        assert page.locator(f"#plot-{plot} .uplot canvas").count() == 1, plot
        assert page.evaluate(f"window.studio.plots['plot-{plot}'].u.series.length") >= 2, plot
    page.evaluate("window.scrollTo(0, 0)")
    assert "gain margin" in page.inner_text("#margins")
    assert re.search(r"left \d+(\.\d+)? %", page.inner_text("#fit"))
    wait(page, "window.studio.intervals >= 1")
    assert "Feasible Kc over the box" in page.inner_text("#interval-text")
    assert page.locator("#kcbar .band").count() == 1
    assert reqs.blocked == []
    assert {urlparse(u).path for u in reqs.seen} >= {
        "/", "/static/app.js", "/static/style.css", "/static/vendor/uPlot.iife.min.js",
        "/static/vendor/uPlot.min.css", "/api/schema", "/api/update"}


PLOTS = ("step", "tri", "cmd", "bode-mag", "bode-phase", "rel", "locus", "zplane", "nyquist",
         "xy", "ident")


def _box(page: Any, sel: str) -> dict[str, float]:
    return page.eval_on_selector(sel, "e => { const r = e.getBoundingClientRect(); "
                                      "return {x: r.left, y: r.top, w: r.width, h: r.height}; }")


def test_layout_every_view_present_and_clear_of_the_sticky_controls(studio, tmp_path):
    page, _, _ = studio
    width, height = page.viewport_size["width"], page.viewport_size["height"]
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(tmp_path / f"studio-{width}.png"))
    side = _box(page, "#sidebar")
    assert side["x"] >= 0 and side["x"] + side["w"] <= 320
    for plot in PLOTS:
        b = _box(page, f"#plot-{plot}")
        assert b["w"] >= 300 and b["h"] >= 150, (plot, b)
        assert b["x"] >= side["x"] + side["w"], (plot, b)  # nothing under the controls
        assert b["x"] + b["w"] <= width, (plot, b)  # nor off the right edge
    # the step response is on the first screen, beside the Kc slider
    step, kc = _box(page, "#plot-step"), _box(page, "#rng-kc")
    assert step["y"] + 0.5 * step["h"] < height and 0 < kc["y"] < height
    # scrolled to the bottom, the controls are still on screen (sticky)
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    page.wait_for_timeout(50)
    kc = _box(page, "#rng-kc")
    assert 0 < kc["y"] < height
    page.evaluate("window.scrollTo(0, 0)")
    # number boxes show the whole value
    assert page.eval_on_selector("#num-sq_wave_freq_hz", "e => e.scrollWidth <= e.clientWidth")


#: Page height bounds per viewport width (measured 3381 px at 1024 and 2790 px at 1440, with the
#: views in two columns, the timing panel and the (closed) families panel; at 1024 px the page
#: was 3892 px tall in one column before those panels, which add about 520 px).
MAX_PAGE_PX = {1024: 3550, 1440: 2950}


def test_step_and_triangle_stay_in_view_beside_the_kc_control(studio):
    page, _, _ = studio
    width, height = page.viewport_size["width"], page.viewport_size["height"]
    page.evaluate("window.scrollTo(0, 0)")
    assert page.evaluate("document.documentElement.scrollHeight") <= MAX_PAGE_PX[width]
    header = _box(page, "header")["h"]
    side = _box(page, "#sidebar")

    def watchable() -> None:
        for sel in ("#plot-step", "#plot-tri"):
            b = _box(page, sel)  # the whole plot area on screen, below the sticky header
            assert header <= b["y"] and b["y"] + b["h"] <= height, (sel, b)
            assert side["x"] + side["w"] <= b["x"] and b["x"] + b["w"] <= width, (sel, b)
        for sel in ("#rng-kc", "#num-kc"):
            b = _box(page, sel)
            assert header <= b["y"] and b["y"] + b["h"] <= height, (sel, b)

    watchable()
    # moving Kc with the keyboard neither scrolls the page nor hides the responses
    page.focus("#rng-kc")
    n = page.evaluate("window.studio.updates")
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    settle(page, n)
    assert page.evaluate("window.scrollY") == 0
    watchable()
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)


def test_ts_slider_steps_to_periods_the_robot_accepts(studio):
    page, _, _ = studio
    page.focus("#rng-ts_s")
    for key, want in (("ArrowRight", "0.006"), ("ArrowLeft", "0.005")):
        n = page.evaluate("window.studio.updates")
        page.keyboard.press(key)
        settle(page, n)
        assert page.input_value("#num-ts_s") == want
        assert page.locator(".msg:visible").count() == 0  # no refusal next to Ts
        assert page.evaluate("window.studio.error") is None


def test_moving_kc_past_the_saturation_bound_fails_the_spec_and_back_passes(studio):
    page, _, _ = studio
    bound = saturation_limit_kc(7.0, 0.1, FeedbackSpecs())  # the model point's bound, 4.9
    page.focus("#rng-kc")
    n = page.evaluate("window.studio.updates")
    presses = 0
    while float(page.input_value("#num-kc")) < 1.25 * bound:  # a drag, one key step at a time
        page.keyboard.press("ArrowRight")
        presses += 1
        assert presses < 200
    settle(page, n)
    kc = float(page.input_value("#num-kc"))
    assert kc > bound
    assert verdict(page, "saturation", "linear") == "FAIL"
    assert verdict(page, "saturation", "robot") == "FAIL"
    assert verdict(page, "ramp", "linear") == "PASS"  # a higher gain only helps spec 2
    n = page.evaluate("window.studio.updates")
    for _ in range(presses):
        page.keyboard.press("ArrowLeft")
    settle(page, n)
    assert float(page.input_value("#num-kc")) == pytest.approx(4.0, rel=0.01)
    assert verdict(page, "saturation", "linear") == "PASS"
    assert verdict(page, "saturation", "robot") == "PASS"
    assert page.evaluate("window.studio.lastMs") < 2000


def _type(page: Any, box: str, text: str) -> None:
    page.fill(box, text)
    page.press(box, "Enter")


def test_bad_input_shows_a_message_and_the_page_recovers(studio):
    page, _, _ = studio
    for text, needle in (("abc", "Kc = 'abc': is not a number"),
                         ("-2", "Kc = '-2': must be in [0.01, 1000] %/deg"),
                         ("1e400", "Kc = '1e400'")):
        e = page.evaluate("window.studio.errors")
        _type(page, "#num-kc", text)
        wait(page, f"window.studio.errors > {e}")
        msg = page.inner_text("#msg-kc")
        assert page.is_visible("#msg-kc") and needle in msg, msg
        # the message is next to the field, on screen
        box, field = _box(page, "#msg-kc"), _box(page, "#num-kc")
        assert 0 <= box["y"] - field["y"] < 60 and box["y"] + box["h"] <= page.viewport_size[
            "height"]
        assert "Traceback" not in msg and "File " not in msg
        assert "invalid" in page.get_attribute("#num-kc", "class")
    # a combination: open loop needs Ts < To
    page.fill("#num-kc", "4")
    e = page.evaluate("window.studio.errors")
    page.select_option("#mode", "open-loop")
    _type(page, "#num-ts_s", "0.03")
    wait(page, f"window.studio.errors > {e}")
    assert "must be smaller than To" in page.inner_text("#msg-ts_s")
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-ts_s", "0.005")
    page.select_option("#mode", "closed-loop")
    settle(page, n)
    assert page.locator(".msg:visible").count() == 0
    assert page.locator("input.num.invalid").count() == 0
    assert verdict(page, "saturation", "linear") == "PASS"


def test_diverging_kc_keeps_the_robot_trace_readable(studio):
    page, _, _ = studio
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "100")
    settle(page, n)
    assert verdict(page, "stability", "linear") == "FAIL"
    assert page.get_attribute("#plot-step", "data-linear-axis") == "own"
    for plot in ("step", "tri"):
        # the robot's traces fill most of the left axis, G(s) has its own scale at the right
        share = page.evaluate(f"""(() => {{
            const u = window.studio.plots['plot-{plot}'].u, y = u.scales.y;
            const vals = [...u.data[3], ...u.data[4]].filter(v => v !== null);
            return (Math.max(...vals) - Math.min(...vals)) / (y.max - y.min); }})()""")
        assert share > 0.6, (plot, share)
        assert page.evaluate(f"window.studio.plots['plot-{plot}'].u.series[2].scale") == "lin"
    assert "diverges" in page.inner_text("#step-readout")
    # no headroom or margin number for the diverging loop (it was "-4.5e28 %")
    why = page.inner_text("#kc-why")
    assert why.startswith("Kc = 100 is unstable at corner (Km_max, Tm_max) of the model box "
                          "(Kc 86.2 % past that point's stability limit)"), why
    assert "e+" not in why and "headroom -" not in why
    margins = page.inner_text("#margins")
    assert margins.startswith("Sampled loop: unstable (Kc = 100 is past the stability limit "
                              "Kc = 57.62): no gain or phase margin"), margins
    assert "gain margin -" not in margins
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)
    assert page.get_attribute("#plot-step", "data-linear-axis") == "shared"


def test_current_kc_is_marked_on_the_feasible_bar_with_the_reason(studio):
    page, _, _ = studio
    wait(page, "window.studio.intervals >= 1")
    cls = page.get_attribute("#kc-current", "class")
    assert cls == "tick cur out"  # Kc = 4 is above the box's 3.914
    why = page.inner_text("#kc-why")
    assert why.startswith("Kc = 4 passes on the built-in robot (one model point) but fails "
                          '"no saturation" at corner (Km_min, Tm_max) of the model box'), why
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "3.4")
    settle(page, n)
    assert page.get_attribute("#kc-current", "class") == "tick cur in"
    assert page.inner_text("#kc-why").startswith("Kc = 3.4 holds over the whole model box")
    assert page.evaluate("document.getElementById('plot-locus').dataset.feasibleLegend") == \
        "feasible Kc"
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)


def test_plot_csv_and_png_exports(studio, tmp_path):
    page, _, _ = studio
    with page.expect_download() as dl:
        page.click("[data-plot=step] .plotbar button[data-act=csv]")
    path = tmp_path / dl.value.suggested_filename
    dl.value.save_as(path)
    rows = path.read_text().splitlines()
    assert rows[0] == "t s,reference,G(s),robot left,robot right"
    assert len(rows) == 1 + len(page.evaluate("window.studio.plots['plot-step'].data[0]"))
    assert [float(v) for v in rows[1].split(",")][0] == 0.0
    with page.expect_download() as dl:
        page.click("[data-plot=bode] .plotbar button[data-act=png] >> nth=1")
    png = tmp_path / "bode.png"
    dl.value.save_as(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


SVG_NS = "{http://www.w3.org/2000/svg}"
PLOT_IDS = ["plot-step", "plot-tri", "plot-cmd", "plot-bode-mag", "plot-bode-phase", "plot-rel",
            "plot-locus", "plot-zplane", "plot-nyquist", "plot-xy", "plot-ident"]


def _svg_of(page: Any, tmp_path: Path, plot_id: str, click: bool) -> Any:
    import xml.etree.ElementTree as ET

    path = tmp_path / f"{plot_id}.svg"
    if click:  # the button, as a student downloads it
        bar = page.locator(f"#{plot_id}").locator(
            "xpath=preceding-sibling::div[contains(concat(' ', @class, ' '), ' plotbar ')][1]")
        with page.expect_download() as dl:
            bar.locator("button[data-act=svg]").click()
        assert dl.value.suggested_filename == f"{plot_id}.svg"
        dl.value.save_as(path)
    else:  # the text that button downloads (Chromium refuses an 11th download from one tab)
        path.write_text(page.evaluate(f"window.studio.plots['{plot_id}'].svgText()"))
    root = ET.parse(path).getroot()  # raises on anything that is not well-formed XML
    assert root.tag == f"{SVG_NS}svg"
    return root


def test_every_plot_exports_svg_with_its_curves(studio, tmp_path):
    page, _, _ = studio
    # a fresh tab: the module's page has used up part of Chromium's per-tab download allowance
    tab = page.context.new_page()
    tab.goto(page.studio_url)
    wait(tab, "window.studio && window.studio.updates >= 1 && !window.studio.busy")
    for plot_id in PLOT_IDS:
        root = _svg_of(tab, tmp_path, plot_id, click=plot_id in ("plot-step", "plot-locus"))
        paths = {p.get("data-series"): p for p in root.iter(f"{SVG_NS}path")
                 if p.get("data-series") is not None}
        shown = tab.evaluate(f"""window.studio.plots['{plot_id}'].series
            .filter(s => s.stroke && !/rgba\\(0, ?0, ?0, ?0\\)/.test(s.stroke))
            .map(s => s.label)""")
        assert sorted(paths) == sorted(shown), plot_id
        # a curve is drawn: a non-empty path with as many vertices as it has points
        assert all(p.get("d").count("M") + p.get("d").count("L") == int(p.get("data-points"))
                   for p in paths.values()), plot_id
        assert max(int(p.get("data-points")) for p in paths.values()) > 50, plot_id
        assert any(t.text and t.text.strip() for t in root.iter(f"{SVG_NS}text")), plot_id
        if plot_id == "plot-step":
            n = len(tab.evaluate("window.studio.plots['plot-step'].data[0]"))
            assert int(paths["robot left"].get("data-points")) == n
        if plot_id == "plot-locus":
            # the marks too: x for the two open-loop poles (two strokes each), a square per
            # closed-loop pole (two continuous, two sampled) and the region Re s > 0 shaded
            marks = next(g for g in root.iter(f"{SVG_NS}g") if g.get("class") == "marks")
            assert len(marks.findall(f"{SVG_NS}rect")) == 5
            assert sum(1 for p in marks.findall(f"{SVG_NS}path")
                       if p.get("d").count("M") == 2) == 2
    tab.close()


def _page_xy(page: Any, plot_id: str, x: float, y: float) -> tuple[float, float]:
    return tuple(page.evaluate(f"""(() => {{ const u = window.studio.plots['{plot_id}'].u,
        r = u.over.getBoundingClientRect();
        return [r.left + u.valToPos({x}, 'x'), r.top + u.valToPos({y}, 'y')]; }})()"""))


def test_dragging_a_closed_loop_pole_sets_kc(studio):
    import cmath

    from ev3drive.apps.studio.controls import Controls
    from ev3drive.model.sampled_loop import SampledLoop

    page, _, _ = studio
    assert page.input_value("#num-kc") == "4"  # the other tests leave the default
    page.locator("#plot-locus").scroll_into_view_if_needed()
    c = Controls()
    # grab the upper sampled pole at Kc = 4 where the page drew it
    sq = max(page.evaluate("window.studio.plots['plot-locus'].poles.points().slice(0, 2)"),
             key=lambda p: p[1])
    x0, y0 = _page_xy(page, "plot-locus", *sq)
    # ... and drop it where the library puts that pole for Kc = 6 (in the view fitted at Kc 4)
    z = max(SampledLoop.proportional(6.0, c.km, c.tm_s, c.ts_s).poles, key=lambda p: p.imag)
    s = cmath.log(z) / c.ts_s
    x1, y1 = _page_xy(page, "plot-locus", s.real, s.imag)
    # the pixel's corners in the view the drag sees (the axes stay put while a pole is
    # dragged; the fitted view follows the poles after the drop)
    corners = page.evaluate(f"""(() => {{ const u = window.studio.plots['plot-locus'].u,
        r = u.over.getBoundingClientRect(), out = [];
        for (const dx of [-1, 1]) for (const dy of [-1, 1])
          out.push([u.posToVal({x1} - r.left + dx, 'x'), u.posToVal({y1} - r.top + dy, 'y')]);
        return out; }})()""")
    n = page.evaluate("window.studio.updates")
    drags = page.evaluate("window.studio.poleDrags || 0")
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x1, y1, steps=8)
    page.mouse.up()
    wait(page, f"window.studio.poleDrags > {drags}")
    # the answer for the drop point, not one for a point the pointer passed on its way (on a
    # loaded machine the first answer can arrive while the newest position still waits)
    wait(page, "!window.studio.poleDragBusy")
    settle(page, n)
    wait(page, "!window.studio.busy")
    kc = float(page.input_value("#num-kc"))
    assert kc == float(f"{page.evaluate('window.studio.lastPoleKc'):.6g}")
    # the drop lands on a whole pixel: Kc is the library's gain for a point within a pixel of
    # the Kc = 6 pole (kc_for_pole at the pixel's corners bounds it)
    from ev3drive.analysis.locus import kc_for_pole

    ks = [kc_for_pole(c.km, c.tm_s, c.ts_s, complex(*p), plane="s") for p in corners]
    assert min(ks) * 0.999 <= kc <= max(ks) * 1.001, (kc, ks)
    assert min(ks) < 6.0 < max(ks)
    assert page.evaluate("window.studio.plots['plot-locus'].zoomed") is False  # not a box zoom
    assert page.inner_text("#locus-caption").startswith(f"Closed-loop poles at Kc = {kc:.4g}:")
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)


def test_exported_programs_parse(studio, tmp_path):
    page, _, _ = studio
    page.select_option("#export-target", "pybricks")
    page.click("#programs")
    wait(page, "document.querySelectorAll('#export-files button').length === 4")
    for name in ("control_loop.py", "export.json", "ident_test.py", "loop_probe.py"):
        with page.expect_download() as dl:
            page.click(f'#export-files button[data-file="{name}"]')
        path = tmp_path / name
        dl.value.save_as(path)
        if name.endswith(".py"):
            compile(path.read_text(), name, "exec")
        else:
            assert json.loads(path.read_text())["target"] == "pybricks"


def test_stored_designs_are_compared_side_by_side(studio):
    page, _, _ = studio
    page.click("#store")
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "3.4")
    settle(page, n)
    page.click("#store")
    assert page.locator("#designs-table th button[data-load]").count() == 2
    head = page.inner_text("#designs-table tr:first-child")
    assert "#1 closed-loop Kc 4" in head and "#2 closed-loop Kc 3.4" in head
    assert page.evaluate("window.studio.plots['plot-compare'].u.series.length") == 3
    n = page.evaluate("window.studio.updates")
    page.click('#designs-table button[data-load="0"]')
    settle(page, n)
    assert page.input_value("#num-kc") == "4"


def test_a_foreign_origin_page_gets_403(studio):
    page, _, _ = studio
    url = page.studio_url
    other = page.context.new_page()
    statuses: list[int] = []
    sent: list[str | None] = []

    def relay(route: Any) -> None:  # what the browser sent, and what the studio answered
        sent.append(route.request.headers.get("origin"))
        resp = route.fetch()
        statuses.append(resp.status)
        route.fulfill(response=resp)

    other.route(url + "api/**", relay)
    evil = "http://127.0.0.1:9/evil.html"  # another origin on this machine (never contacted)
    html = ("<html><body><script>fetch('" + url + "api/identify', {method: 'POST', mode: "
            "'no-cors', headers: {'Content-Type': 'text/plain'}, body: '{}'})"
            ".then(() => document.title = 'sent', () => document.title = 'failed');"
            "</script></body></html>")
    other.route(evil, lambda route: route.fulfill(status=200, body=html,
                                                  content_type="text/html"))
    other.goto(evil)
    wait(other, "document.title === 'sent' || document.title === 'failed'")
    wait(other, "true")
    end = time.monotonic() + 10
    while not statuses and time.monotonic() < end:
        other.wait_for_timeout(50)
    other.close()
    assert sent == ["http://127.0.0.1:9"] and statuses == [403]


def test_a_stopped_server_shows_not_reachable(studio):
    srv, _ = start_background("127.0.0.1", 0, warm=False)
    page = studio[0].context.new_page()
    try:  # a second studio, stopped under the page
        page.goto(srv.url)
        wait(page, "window.studio && window.studio.updates >= 1")
        assert not page.is_visible("#offline")
        srv.shutdown()
        srv.server_close()
        _type(page, "#num-kc", "3")
        wait(page, "window.studio.offline")
        assert page.is_visible("#offline")
        assert page.inner_text("#offline").startswith("Server not reachable")
        assert page.inner_text("#status") == "server not reachable"
        assert page.locator(".msg:visible").count() == 0  # no "input refused" beside it
    finally:
        page.close()


def test_auto_fit_sets_km_and_tm_from_the_robot(studio):
    page, _, _ = studio

    def fits() -> list[float]:  # "fit of G(s) ... at Vm = 30 %: left 95.17 %, right 94.22 %"
        text = page.inner_text("#fit")
        return [float(v) for v in re.findall(r"(?:left|right) (\d+(?:\.\d+)?) %", text)]

    before = fits()
    n = page.evaluate("window.studio.updates")
    page.click("#autofit")
    settle(page, n)
    km, tm = float(page.input_value("#num-km")), float(page.input_value("#num-tm_s"))
    assert 6.5 < km < 7.5 and 0.08 < tm < 0.11  # reference.md: Km about 7, Tm about 0.095
    assert "Auto-fit" in page.inner_text("#autofit-result")
    after = fits()
    assert len(after) == 2 and min(after) > 90
    assert min(after) >= min(before) - 1e-9  # the worse wheel is matched at least as well
    assert after[0] == pytest.approx(after[1], abs=0.02)  # both wheels equally well


def test_save_downloads_a_file_the_cli_reads_and_load_reads_it_back(studio, tmp_path):
    page, _, _ = studio
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "3.3")
    settle(page, n)
    with page.expect_download() as dl:
        page.click("#save")
    path = tmp_path / dl.value.suggested_filename
    dl.value.save_as(path)
    cfg = SimConfig.from_dict(load_param_file(path).data)
    assert cfg.lab.kc == 3.3 and cfg.mode == "closed-loop"
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)
    edited = tmp_path / "edited.toml"
    edited.write_text(path.read_text().replace("Kc = 3.3", "Kc = 2.75"))
    n = page.evaluate("window.studio.updates")
    page.set_input_files("#load", str(edited))
    settle(page, n)
    assert page.input_value("#num-kc") == "2.75"
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)


def test_export_shows_the_discrete_controller(studio):
    page, _, _ = studio
    page.click("#export")
    wait(page, "!document.getElementById('panel-export').hidden && document.getElementById("
               "'export-title').textContent.startsWith('Discrete controllers')")
    text = page.inner_text("#export-text")
    num = re.search(r"num = \[([^\]]+)\]", text).group(1)
    den = re.search(r"den = \[([^\]]+)\]", text).group(1)
    ol = open_loop_inverse(6.95, 0.095, 0.02, 0.005)
    assert [float(v) for v in num.split(",")] == pytest.approx(ol.num, rel=1e-12)
    assert [float(v) for v in den.split(",")] == pytest.approx(ol.den, rel=1e-12)


def _timing_done(page: Any, n_before: int) -> None:
    wait(page, f"(window.studio.timingChecks || 0) > {n_before} && !window.studio.timingBusy")


def test_timing_control_reruns_the_robot_checks_under_jitter(studio):
    page, _, _ = studio
    # fixed Ts without delay is the table's robot column: no second verification is run
    assert page.evaluate("window.studio.timingChecks") is None
    assert page.inner_text("#timing-verdict").startswith(
        "Fixed Ts without delay is the detailed robot's column above.")
    assert page.is_hidden("#plot-timing")
    assert page.is_hidden("#num-timing_mean_ms")  # fixed Ts: only the delay applies
    n = 0
    page.select_option("#timing-kind", "jitter")
    _timing_done(page, n)
    text = page.inner_text("#timing-verdict")
    # the schedule `ev3drive verify --timing jitter:6,1,0.01,150 --seed 0` prints: passes of
    # about 6 ms at Ts = 5 ms run every other grid sample (median 10 ms), and the 150 ms gaps
    # then saturate the command (spec 3), as on the brick
    assert ("Under jitter:6,1,0.01,150 (seed 0): 1375 intervals, median 10 ms, max 150 ms "
            "(delay 0): FAIL; at fixed Ts with the same delay: PASS.") == text
    r = page.evaluate("window.studio.timing")
    ramp = page.inner_text('#timing-table tr[data-spec="ramp"]')
    assert f"{r['timed']['specs'][1]['robot']['value']:.4g} deg" in ramp
    assert f"{r['fixed']['specs'][1]['robot']['value']:.4g} deg" in ramp
    assert page.evaluate("window.studio.plots['plot-timing'].u.series.length") == 6
    # the timed traces are drawn on their own (irregular) instants
    assert page.evaluate("window.studio.plots['plot-timing'].data[4][0][1]") == pytest.approx(
        r["timed"]["triangle"]["t"][1])
    # one sample of delay on the brick's loop: saturation fails under both timings
    n = page.evaluate("window.studio.timingChecks")
    _type(page, "#num-timing_delay", "1")
    _timing_done(page, n)
    assert page.get_attribute("#timing-verdict", "data-verdict") == "FAIL"
    assert "FAIL" in page.inner_text('#timing-table tr[data-spec="saturation"]')
    # a refused value is explained next to its box; the views keep the last good check
    _type(page, "#num-timing_gap_prob", "1.5")
    wait(page, "window.studio.timingError !== null && window.studio.timingError !== undefined"
               " && !window.studio.timingBusy")
    assert page.is_visible("#msg-timing_gap_prob")
    assert "timing.gap_prob = 1.5: must be in [0, 1)" in page.inner_text("#msg-timing_gap_prob")
    assert "invalid" in page.get_attribute("#num-timing_gap_prob", "class")
    assert page.locator("#msg-kc:visible").count() == 0  # the design's controls are untouched
    # fixed Ts with one sample of delay is checked (the delay is what the table lacks): it
    # passes; the saturation failure above needs the jitter and the delay together
    n = page.evaluate("window.studio.timingChecks")
    _type(page, "#num-timing_gap_prob", "0.01")
    page.select_option("#timing-kind", "fixed")
    wait(page, f"window.studio.timingChecks > {n} && !window.studio.timingBusy && "
               "window.studio.timing.schedule.kind === 'fixed'")
    assert page.locator(".msg:visible").count() == 0
    assert page.inner_text("#timing-verdict") == (
        "Under fixed Ts = 5 ms (delay 1): PASS; at fixed Ts with the same delay: PASS.")
    _type(page, "#num-timing_delay", "0")
    wait(page, "window.studio.timing === null && !window.studio.timingBusy")
    assert page.is_hidden("#plot-timing")


def test_a_precomputed_map_is_drawn_with_the_current_design_marked(studio, tmp_path):
    from ev3drive.encoding import dumps
    from ev3drive.validate.passmap import pass_rate_map

    page, _, errors = studio
    # seed 9: the Kc 3 cells fail 2 of the 4 robots (see tests/test_studio_api.py small_map)
    m = pass_rate_map([3.0, 4.0, 5.0], [0.005, 0.01], [0, 1], robots=4, seed=9)
    (tmp_path / "map.json").write_text(dumps(m.to_dict()), encoding="utf-8")
    assert page.is_hidden("#panel-map")
    page.set_input_files("#map-file", str(tmp_path / "map.json"))
    wait(page, "(window.studio.maps || 0) >= 1 && (window.studio.mapCells || 0) >= 1")
    assert page.is_visible("#panel-map")
    for i, delay in enumerate(m.delays):
        assert page.locator(f"#plot-map-{i} .uplot canvas").count() == 1
        assert page.inner_text(f'.mapcell[data-plot="map{i}"] .maptitle') == (
            f"delay {delay}: every robot passes in {int(m.feasible[i].sum())} of 6 cells")
    # the default design (Kc 4, Ts 5 ms, delay 0) sits in a cell where all 4 robots pass
    assert page.inner_text("#map-marker") == (
        "Current design Kc = 4, Ts = 5 ms, delay 0 (the timing control's): in the cell Kc = 4, "
        "Ts = 5 ms: pass rate 1 (0 of 4 robots fail), inside the region where every robot "
        "passes.")
    assert page.evaluate("window.studio.plots['plot-map-0'].data[1][0][0]") == 4
    assert page.evaluate("window.studio.plots['plot-map-1'].data[1][0].length") == 0
    # the marker follows Kc (and moves to the delay-1 panel with the timing control's delay)
    n = page.evaluate("window.studio.mapCells")
    _type(page, "#num-kc", "3.2")
    wait(page, f"window.studio.mapCells > {n} && window.studio.mapCell.kc === 3.2")
    assert "in the cell Kc = 3, Ts = 5 ms: pass rate 0.5 (2 of 4 robots fail), outside" in \
        page.inner_text("#map-marker")
    n = page.evaluate("window.studio.mapCells")
    _type(page, "#num-timing_delay", "1")
    wait(page, f"window.studio.mapCells > {n} && window.studio.mapCell.delay === 1")
    assert page.evaluate("window.studio.plots['plot-map-1'].data[1][0][0]") == 3.2
    assert page.evaluate("window.studio.plots['plot-map-0'].data[1][0].length") == 0
    # a file of another kind is refused with a clear message; the loaded map stays
    (tmp_path / "verify.json").write_text(json.dumps({"kind": "ev3drive.verify"}),
                                          encoding="utf-8")
    page.set_input_files("#map-file", str(tmp_path / "verify.json"))
    wait(page, "window.studio.mapError")
    assert page.inner_text("#msg-map") == (
        "Map not loaded: map 'verify.json' kind = 'ev3drive.verify': is not 'ev3drive.map': "
        "not a map written by `ev3drive map --out DIR`")
    assert page.is_visible("#panel-map") and page.inner_text("#map-name") == "map.json"
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-timing_delay", "0")
    _type(page, "#num-kc", "4")
    settle(page, n)
    assert errors == []


def test_a_controller_family_is_certified_with_its_parameters_as_controls(studio):
    page, _, errors = studio
    assert page.is_hidden("#family-plots")  # nothing computed until a family is chosen
    page.select_option("#family-name", "lead")
    wait(page, "(window.studio.familyViews || 0) >= 1 && !window.studio.familyBusy")
    # the rule over the default box: lead placed for the phase margin, it just saturates
    # (at the exact SqWaveFreq 1/6: at the 0.166667 the box shows, it would be -0.6335 %)
    assert [page.input_value(f"#num-family_{n}") for n in ("k", "zero_rad_s", "pole_rad_s")] \
        == ["3.61991", "9.55635", "20.3185"]
    assert page.inner_text("#family-verdict") == (
        "lead fails a spec in the box Km 6.5-7.5, Tm 0.08-0.12 s (25 points): smallest headroom "
        '-0.634 % ("saturation" at corner (Km_min, Tm_max)).')
    assert "-0.6339 %" in page.inner_text('#family-table tr[data-row="headroom_saturation"]')
    for plot in ("family-step", "family-tri"):
        assert page.evaluate(f"window.studio.plots['plot-{plot}'].u.series.length") == 4
    # a parameter box reruns the certificate with that value
    n = page.evaluate("window.studio.familyViews")
    _type(page, "#num-family_k", "3.2")
    wait(page, f"window.studio.familyViews > {n} && !window.studio.familyBusy")
    assert page.evaluate("window.studio.family.parameters.k") == 3.2
    assert page.input_value("#num-family_pole_rad_s") == "20.3185"
    # a refused value is explained by the boxes; the rule button restores the design rule
    _type(page, "#num-family_zero_rad_s", "-1")
    wait(page, "window.studio.familyError && !window.studio.familyBusy")
    assert page.inner_text("#msg-family") == "Not applied: family.zero_rad_s = -1.0: must be > 0"
    assert "invalid" in page.get_attribute("#num-family_zero_rad_s", "class")
    n = page.evaluate("window.studio.familyViews")
    page.click("#family-rule")
    wait(page, f"window.studio.familyViews > {n} && !window.studio.familyBusy")
    assert page.input_value("#num-family_zero_rad_s") == "9.55635"
    assert page.is_hidden("#msg-family")
    # 2DOF: the lab's C_OL as feedforward plus a low P gain holds over the box
    n = page.evaluate("window.studio.familyViews")
    page.select_option("#family-name", "2dof")
    wait(page, f"window.studio.familyViews > {n} && !window.studio.familyBusy")
    assert page.get_attribute("#family-verdict", "data-verdict") == "PASS"
    assert page.input_value("#num-family_fb_kc") == "0.5"
    assert errors == []


def test_nothing_was_requested_outside_127_0_0_1(studio):
    page, reqs, errors = studio
    assert errors == []
    assert reqs.seen and reqs.blocked == []
    assert all(urlparse(u).hostname == "127.0.0.1" for u in reqs.seen)


# --- exact values, verdicts equal to verify's, refusals that clear the views -------------------

# (box -> text typed); SqWaveFreq's default is the lab's 1/6, shown as 0.166667
EXACT_SETTINGS = [
    {"kc": "4.5"},
    {"kc": "3.2", "sq_wave_freq_hz": "1/6"},
    {"kc": "6", "sq_wave_freq_hz": "1/4", "ts_s": "0.01"},
    {"kc": "1/3"},
]


def _verify_json(tmp_path: Path, typed: dict[str, str]) -> dict[str, Any]:
    """`ev3drive verify --json` of the same design, SqWaveFreq and Ts through a parameter file
    written as the lab's script would (the CLI's .m reader evaluates 1/6 itself)."""
    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app

    lines = [f"SqWaveFreq = {typed.get('sq_wave_freq_hz', '1/6')};",
             f"Ts = {typed.get('ts_s', '0.005')};", f"Kc = {typed['kc']};"]
    script = tmp_path / "Robot_model_param.m"
    script.write_text("\n".join(lines) + "\n")
    out = CliRunner().invoke(app, ["verify", "--params", str(script), "--json"])
    assert out.exit_code in (0, 1), out.output
    return json.loads(out.stdout)


@pytest.mark.parametrize("typed", EXACT_SETTINGS, ids=lambda t: ",".join(f"{k}={v}"
                                                                         for k, v in t.items()))
def test_the_page_computes_what_was_typed_and_its_verdicts_are_verifys(studio, tmp_path, typed):
    page, _, errors = studio
    for name, text in typed.items():
        n = page.evaluate("window.studio.updates")
        _type(page, f"#num-{name}", text)
        settle(page, n)
    # the page computed at what was typed (1/6, not the 0.166667 the default shows): its
    # verdicts and margins are verify's
    ver = _verify_json(tmp_path, typed)
    rows = {r["key"]: r["robot"] for r in page.evaluate("window.studio.data.specs")}
    for key, spec in (("stability", "stable"), ("ramp", "ramp_error"),
                      ("saturation", "no_saturation")):
        checks = [c for c in ver["checks"] if c["spec"] == spec]
        worst = min(checks, key=lambda c: (c["passed"], -math.inf if c["margin"] is None
                                           else c["margin"] / c["limit"]))
        assert rows[key]["ok"] == worst["passed"], (key, rows[key], worst)
        assert rows[key]["status"] == worst["status"] and rows[key]["text"] == worst["detail"]
        if worst["margin"] is None:  # not meaningful (a loop that does not settle)
            assert rows[key]["margin"] is None
            continue
        # the page's numbers are the library's rounded to 6 significant digits (at 0.166667
        # instead of 1/6 the saturation margin at Kc 4.5 was 9.53 % against 9.325 %)
        assert rows[key]["margin"] == pytest.approx(worst["margin"], rel=5.1e-6, abs=1e-9), key
    # Save writes the exact values: 1/6 is 0.16666666666666666 in the file, not 0.166667
    with page.expect_download() as dl:
        page.click("#save")
    path = tmp_path / "saved.toml"
    dl.value.save_as(path)
    cfg = SimConfig.from_dict(load_param_file(path).data)
    sq = {"1/6": 1 / 6, "1/4": 0.25}[typed.get("sq_wave_freq_hz", "1/6")]
    assert cfg.lab.sq_wave_freq_hz == sq and cfg.lab.kc == float(Fraction(typed["kc"]))
    # back to the defaults for the next test
    for name in typed:
        default = {"kc": "4", "sq_wave_freq_hz": "1/6", "ts_s": "0.005"}[name]
        if page.input_value(f"#num-{name}") != default:  # an unchanged box sends no change
            n = page.evaluate("window.studio.updates")
            _type(page, f"#num-{name}", default)
            settle(page, n)
    assert errors == []


def test_a_refused_input_clears_the_verdicts_and_plots_it_no_longer_vouches_for(studio):
    page, _, errors = studio
    e = page.evaluate("window.studio.errors")
    _type(page, "#num-kc", "abc")
    wait(page, f"window.studio.errors > {e} && !window.studio.busy")
    assert page.locator("#specs td.verdict").count() == 0
    assert "No verdicts" in page.inner_text("#specs tbody")
    for plot in PLOTS:
        assert page.evaluate(f"window.studio.plots['plot-{plot}'].u") is None, plot
        assert page.locator(f"#plot-{plot} canvas").count() == 0, plot
    assert page.inner_text("#kc-why") == "" and page.inner_text("#margins") == ""
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)
    assert page.locator("#specs td.verdict").count() == 6
    # drawn again, or (out of view) holding the answer to draw when seen
    assert all(page.evaluate(f"(p => p.u !== null || (p.pending !== null && !p.visible))"
                             f"(window.studio.plots['plot-{p}'])") for p in PLOTS)
    assert errors == []


def test_an_unstable_family_design_is_a_verdict_and_lag_is_called_lag(studio):
    page, _, errors = studio
    page.select_option("#family-name", "p")
    wait(page, "window.studio.family && window.studio.family.family === 'p' "
               "&& !window.studio.familyBusy")
    n = page.evaluate("window.studio.familyViews")
    _type(page, "#num-family_kc", "60")
    wait(page, f"window.studio.familyViews > {n} && !window.studio.familyBusy")
    assert page.get_attribute("#family-verdict", "data-verdict") == "FAIL"
    assert "smallest headroom unstable" in page.inner_text("#family-verdict")
    assert page.inner_text('#family-table tr[data-row="headroom_stability"] td.fail') \
        == "unstable"
    assert page.is_hidden("#msg-family")
    # a refused parameter clears the certificate of the previous one
    _type(page, "#num-family_kc", "-1")
    wait(page, "window.studio.familyError && !window.studio.familyBusy")
    assert page.is_hidden("#family-verdict") and page.is_hidden("#family-plots")
    assert page.locator("#family-table tr").count() == 0
    n = page.evaluate("window.studio.familyViews")
    page.select_option("#family-name", "lag")
    wait(page, f"window.studio.familyViews > {n} && !window.studio.familyBusy")
    assert page.inner_text("#family-verdict").startswith("lag ")
    assert page.evaluate("window.studio.plots['plot-family-step'].series[1].label") == "lag loop"
    # the parameters sent back are the exact ones the rule gave, not the 6 digits shown
    rule = page.evaluate("window.studio.family.parameters")
    n = page.evaluate("window.studio.familyViews")
    page.select_option("#family-method", "zoh")
    wait(page, f"window.studio.familyViews > {n} && !window.studio.familyBusy")
    assert page.evaluate("window.studio.family.parameters") == rule
    page.select_option("#family-method", "tustin")
    assert errors == []


# --- layout that fits ---------------------------------------------------------------------------

#: Measures the page as laid out: its scroll width, text cut by the box that clips it, boxes
#: wider than their panel, selects too narrow for their option, and any two elements of a panel
#: (titles, readouts, button bars, legends, plot areas, tables) drawn over each other (text
#: blocks by their text, a button bar by its buttons).
LAYOUT_PROBE = (Path(__file__).parent / "studio_layout_probe.js").read_text(encoding="utf-8")
#: Every plot drawn at its box's width (the page redraws 100 ms after a resize).
PLOTS_SIZED = ("Object.values(window.studio.plots).every((p) => !p.u || "
               "Math.abs(p.u.width - Math.max(p.el.clientWidth, 200)) < 2)")


def test_layout_fits_at_1440_1024_and_800_px(studio, tmp_path):
    from ev3drive.encoding import dumps
    from ev3drive.validate.passmap import pass_rate_map

    page, _, errors = studio
    if page.viewport_size["width"] != 1440:
        pytest.skip("the 1440 px page is measured at all three widths")
    # every panel open: a family, a map, the timing check
    page.select_option("#family-name", "lead")
    wait(page, "window.studio.family && !window.studio.familyBusy")
    m = pass_rate_map([3.0, 4.0, 5.0], [0.005, 0.01], [0, 1], robots=4, seed=9)
    (tmp_path / "map.json").write_text(dumps(m.to_dict()), encoding="utf-8")
    n = page.evaluate("window.studio.maps || 0")
    page.set_input_files("#map-file", str(tmp_path / "map.json"))
    wait(page, f"(window.studio.maps || 0) > {n} && !!window.studio.mapCell")
    page.select_option("#timing-kind", "jitter")
    wait(page, "window.studio.timing && !window.studio.timingBusy")
    try:
        for width in (1440, 1024, 800):
            page.set_viewport_size({"width": width, "height": 900})
            wait(page, f"window.innerWidth === {width} && {PLOTS_SIZED}")
            r = page.evaluate(LAYOUT_PROBE)
            assert r["scrollWidth"] <= r["innerWidth"] == width, (width, r["wide"])
            assert r["cut"] == [], (width, r["cut"])
            assert r["wide"] == [], (width, r["wide"])
            assert r["selects"] == [], (width, r["selects"])
            assert r["overlaps"] == [], (width, r["overlaps"])
            # the sticky controls start under the header, however many lines it takes
            head, side = _box(page, "header"), _box(page, "#sidebar")
            assert side["y"] >= head["y"] + head["h"] - 1, width
            page.screenshot(path=str(tmp_path / f"layout-{width}.png"), full_page=True)
        # the map: one colour scale, the same Ts and Kc ticks on both panels
        assert page.is_visible("#map-colorbar")
        grad = page.eval_on_selector("#map-colorbar-grad", "e => e.style.background")
        assert grad.startswith("linear-gradient") and grad.count("rgb(") == 11
        ticks = [page.evaluate(f"window.studio.plots['plot-map-{i}'].u.axes[1]._splits")
                 for i in (0, 1)]
        assert ticks[0] == ticks[1] == pytest.approx([5.0, 10.0])
        # the locus: its axes fitted to the poles (0 and -1/Tm apart) and the feasible segment
        wait(page, "window.studio.intervals >= 1")
        _shown(page, "plot-locus")
        loc = page.evaluate("""() => {
            const p = window.studio.plots['plot-locus'], u = p.u, sx = u.scales.x, sy = u.scales.y;
            const fe = [5, 6].flatMap((k) => p.data[k][0].map((x, i) => [x, p.data[k][1][i]]))
                .filter(([x, y]) => x !== null && y !== null);
            return {apart: u.valToPos(0, "x") - u.valToPos(-10, "x"), n: fe.length,
                    inside: fe.every(([x, y]) => x >= sx.min && x <= sx.max && y >= sy.min
                                     && y <= sy.max)};
        }""")
        # (the pole markers are 12 px wide; at +/-150 1/s the two were 20 px apart)
        assert loc["apart"] > 30 and loc["n"] > 0 and loc["inside"], loc
    finally:
        page.set_viewport_size({"width": 1440, "height": 900})
        page.select_option("#timing-kind", "fixed")
    assert errors == []


def _frames(page: Any) -> None:
    """Let the page finish a layout it started (a scroll or resize redraws the plots)."""
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def _shown(page: Any, plot_id: str) -> None:
    """Scroll a plot into view and wait until it has drawn the newest data (a plot out of
    view defers its drawing until it is seen)."""
    page.locator(f"#{plot_id}").scroll_into_view_if_needed()
    plot = f"window.studio.plots['{plot_id}']"
    wait(page, f"{plot}.visible && !{plot}.pending")
    _frames(page)


def _drag(page: Any, plot_id: str, start: tuple[float, float], dx: float, dy: float) -> float:
    """Drag from the plot point ``start`` by ``(dx, dy)`` pixels; return the Kc the page ends
    on once every answer of the drag is applied."""
    wait(page, "!window.studio.busy && !window.studio.poleDragBusy")
    _frames(page)
    x0, y0 = _page_xy(page, plot_id, *start)
    n = page.evaluate("window.studio.updates")
    drags = page.evaluate("window.studio.poleDrags || 0")
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x0 + dx, y0 + dy, steps=6)
    page.mouse.up()
    wait(page, f"window.studio.poleDrags > {drags} && !window.studio.poleDragBusy")
    settle(page, n)
    wait(page, "!window.studio.busy")
    return float(page.input_value("#num-kc"))


def _reset_kc(page: Any) -> None:
    if page.input_value("#num-kc") != "4":
        n = page.evaluate("window.studio.updates")
        _type(page, "#num-kc", "4")
        settle(page, n)


def test_a_small_drag_of_a_pole_is_a_small_change_of_kc(studio):
    page, _, errors = studio
    assert page.input_value("#num-kc") == "4"
    try:
        _shown(page, "plot-locus")
        top = max(page.evaluate("window.studio.plots['plot-locus'].poles.points().slice(0, 2)"),
                  key=lambda p: p[1])
        kc = _drag(page, "plot-locus", top, 0, -8)  # 8 px up the branch
        assert 4.0 < kc < 6.0, kc
        _reset_kc(page)
        # 28 px on the z-plane, down across the real axis: along the grabbed branch (the
        # pointer mirrored), not to the conjugate branch or the 0.01 floor
        _shown(page, "plot-zplane")
        ztop = max(page.evaluate("window.studio.plots['plot-zplane'].poles.points()"),
                   key=lambda p: p[1])
        kc = _drag(page, "plot-zplane", ztop, 0, 28)
        assert kc > 0.3, kc  # was the 0.01 floor (the nearest pole over the whole range)
        # the pointer's mirror image is where the grabbed (upper) pole went
        zz = max(page.evaluate("window.studio.data.root_locus.poles_sampled_z"),
                 key=lambda p: p[1])
        assert zz[1] > 0
    finally:  # the next test starts from Kc = 4 whatever happened here
        _reset_kc(page)
    assert errors == []


def test_undo_and_redo_step_through_the_design_changes(studio):
    page, _, errors = studio
    assert page.input_value("#num-kc") == "4"
    for text in ("5", "1/6"):
        n = page.evaluate("window.studio.updates")
        _type(page, "#num-kc", text)
        settle(page, n)

    def step(button: str, want_box: str, want_kc: float) -> None:
        n = page.evaluate("window.studio.updates")
        if button.startswith("Control"):
            page.locator("body").click(position={"x": 5, "y": 5})  # not in a text box
            page.keyboard.press(button)
        else:
            page.click(button)
        settle(page, n)
        assert page.input_value("#num-kc") == want_box
        assert page.evaluate("window.studio.data.root_locus.kc") == pytest.approx(want_kc,
                                                                                  rel=1e-15)

    step("#undo", "5", 5.0)
    step("#undo", "4", 4.0)
    step("#redo", "5", 5.0)
    step("#redo", "1/6", 1 / 6)  # the text typed, and its exact value
    assert page.is_disabled("#redo")
    step("Control+z", "5", 5.0)
    step("Control+Shift+z", "1/6", 1 / 6)
    # a new change after an undo drops the changes undone
    step("#undo", "5", 5.0)
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)
    assert page.is_disabled("#redo") and not page.is_disabled("#undo")
    assert errors == []


def test_requirements_are_drawn_and_red_where_violated(studio):
    page, _, errors = studio
    sel = {p: f"#plot-{p}" for p in ("zplane", "locus", "cmd")}
    assert all(page.get_attribute(s, "data-requirement") == "met" for s in sel.values())
    assert page.evaluate("window.studio.plots['plot-zplane'].series[0].stroke") == "#888"
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "60")  # past the stability and the saturation limit
    settle(page, n)
    assert all(page.get_attribute(s, "data-requirement") == "violated" for s in sel.values())
    assert page.evaluate("window.studio.plots['plot-zplane'].series[0].label") == \
        "unit circle (a pole outside: unstable)"
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)
    assert all(page.get_attribute(s, "data-requirement") == "met" for s in sel.values())
    assert errors == []


def test_step_characteristics_are_marked_where_they_occur(studio):
    page, _, errors = studio
    info = page.evaluate("window.studio.data.step.info.linear")
    assert not info["diverged"] and info["overshoot_pct"] > 0
    # the SVG replays the marks: the 2 % band, a settling line and a peak ring per trace marked
    svg = page.evaluate("window.studio.plots['plot-step'].svgText()")
    assert svg.count('stroke-dasharray="4 3"') >= 2  # the settling times (linear, robot left)
    assert "deg step at 0.1 s; o peak, dashed settling time" in page.inner_text("#step-caption")
    cmd = page.evaluate("window.studio.plots['plot-cmd'].svgText()")
    assert "A4 4 0 1 0" in cmd  # the ring (radius 4 px) at the peak command
    assert errors == []


def test_dragging_the_bode_magnitude_scales_kc(studio):
    page, _, errors = studio
    assert page.input_value("#num-kc") == "4"
    _shown(page, "plot-bode-mag")
    # a point of |L(z)| a third of the way along, and what 5 px up is in dB in this view (the
    # curve follows the pointer: about 9 dB here)
    x0, y0, db = page.evaluate("""(() => { const p = window.studio.plots['plot-bode-mag'],
        u = p.u, r = u.over.getBoundingClientRect(), i = Math.floor(p.data[0].length / 3);
        const py = u.valToPos(p.data[1][i], 'y');
        return [r.left + u.valToPos(p.data[0][i], 'x'), r.top + py,
                u.posToVal(py - 5, 'y') - u.posToVal(py, 'y')]; })()""")
    n = page.evaluate("window.studio.updates")
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x0, y0 - 5, steps=5)
    page.mouse.up()
    settle(page, n)
    wait(page, "!window.studio.busy")
    want = 4.0 * 10 ** (db / 20)  # |Kc G| in dB moves rigidly with Kc
    assert page.evaluate("window.studio.gainDrags") >= 1
    assert float(page.input_value("#num-kc")) == pytest.approx(want, rel=1e-5)
    assert page.evaluate("window.studio.data.root_locus.kc") == pytest.approx(want, rel=1e-9)
    assert page.evaluate("window.studio.plots['plot-bode-mag'].zoomed") is False  # not a zoom
    # the whole drag is one undo step
    n = page.evaluate("window.studio.updates")
    page.click("#undo")
    settle(page, n)
    assert page.input_value("#num-kc") == "4"
    assert errors == []


def test_save_in_a_lab_says_where_the_design_went(studio, tmp_path):
    """In a lab, Save records the design in lab.toml and the page says so, with the file; its
    margin targets go with it, and the lab opened again starts from them."""
    from ev3drive.apps.studio.labstate import studio_lab
    from ev3drive.lab.state import LAB_FILE, init_lab, load_lab

    main_page, _, _ = studio
    if main_page.viewport_size["width"] != 1024:
        pytest.skip("one width is enough")
    root = tmp_path / "lab"
    init_lab(root)
    srv, _ = start_background("127.0.0.1", 0, warm=False, lab=studio_lab(load_lab(root)))
    page = main_page.context.new_page()  # the same browser, another studio
    try:
        page.goto(srv.url)
        wait(page, "window.studio && window.studio.updates >= 1 && !window.studio.busy")
        assert page.is_hidden("#lab-saved")
        for box, text in (("#num-kc", "3.7"), ("#num-target_gain_margin_db", "6")):
            n = page.evaluate("window.studio.updates")
            _type(page, box, text)
            settle(page, n)
        with page.expect_download():
            page.click("#save")
        wait(page, "window.studio.saved")
        said = page.inner_text("#lab-saved")
        srv.shutdown()
        srv.server_close()
        # the lab opened again: its saved design and targets are where the page starts
        srv, _ = start_background("127.0.0.1", 0, warm=False, lab=studio_lab(load_lab(root)))
        page.goto(srv.url)
        wait(page, "window.studio && window.studio.updates >= 1 && !window.studio.busy")
        again = [page.input_value(b) for b in ("#num-kc", "#num-target_gain_margin_db",
                                               "#num-target_phase_margin_deg")]
        judged = page.evaluate("window.studio.data.bode.targets.map(t => t.target)")
    finally:
        page.close()
        srv.shutdown()
        srv.server_close()
    assert said.startswith(f"saved into lab {root / LAB_FILE}: Kc = 3.7, gain margin at least "
                           "6 dB (and downloaded ")
    assert load_lab(root).table("controller")["kc"] == 3.7
    assert load_lab(root).table("targets")["gain_margin_db"] == 6.0
    assert again == ["3.7", "6", ""] and judged == ["gain_margin"]


def test_dragging_a_family_zero_on_the_locus_moves_its_parameter(studio):
    page, _, errors = studio
    page.select_option("#family-name", "lead")
    wait(page, "window.studio.family && window.studio.family.family === 'lead' && "
               "!window.studio.familyBusy")
    wait(page, "!window.studio.busy")
    _shown(page, "plot-locus")
    z0 = float(page.input_value("#num-family_zero_rad_s"))
    # the zero (at -zero_rad_s) on the screen, and 12 px to its left in this view
    x0, y0, want = page.evaluate("""(() => { const u = window.studio.plots['plot-locus'].u,
        r = u.over.getBoundingClientRect(), s = window.studio.family.singularities[0].s;
        const px = u.valToPos(s[0], 'x'), py = u.valToPos(s[1], 'y');
        return [r.left + px, r.top + py, -u.posToVal(px - 12, 'x')]; })()""")
    n = page.evaluate("window.studio.familyDrags || 0")
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x0 - 12, y0, steps=4)
    page.mouse.up()
    wait(page, f"(window.studio.familyDrags || 0) > {n} && !window.studio.familyDragBusy")
    got = page.evaluate("window.studio.family.parameters.zero_rad_s")
    # further left by about the pointer's travel (the exact mapping is the library's,
    # tested on the API): a small drag is a small change
    assert got - z0 == pytest.approx(want - z0, rel=0.15)
    assert float(page.input_value("#num-family_zero_rad_s")) == pytest.approx(got, rel=1e-5)
    assert page.evaluate("window.studio.family.singularities[0].s[0]") == pytest.approx(-got)
    # the Kc loop is untouched: only the family's parameter moved
    assert page.input_value("#num-kc") == "4"
    page.select_option("#family-name", "")
    assert errors == []


def test_nichols_chart_and_margin_targets(studio):
    page, _, errors = studio
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-target_gain_margin_db", "6")
    settle(page, n)
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-target_phase_margin_deg", "80")
    settle(page, n)
    m = page.evaluate("window.studio.data.bode.margins")
    gm = page.get_attribute('#targets-verdict [data-target="gain_margin"]', "data-verdict")
    pm = page.get_attribute('#targets-verdict [data-target="phase_margin"]', "data-verdict")
    assert gm == ("PASS" if m["gain_margin_db"] >= 6 else "FAIL")
    assert pm == ("PASS" if m["phase_margin_deg"] >= 80 else "FAIL")
    assert page.get_attribute('#targets-verdict [data-target="ramp_bound"]',
                              "data-verdict") == "PASS"  # Kc 4: Kv = 27.8 > 20 1/s
    labels = page.evaluate("window.studio.plots['plot-nichols'].series.map(s => s.label)")
    assert labels == ["L(z)", "L(s)"]
    # the Nichols curve is the Bode curves' (phase, magnitude)
    b = page.evaluate("window.studio.data.bode")
    assert page.evaluate("window.studio.plots['plot-nichols'].data[1][0]") == b["ld_phase_deg"]
    assert "ramp bound" in page.evaluate(
        "window.studio.plots['plot-bode-mag'].series.map(s => s.label)")
    # a refused target is named by its box, and clearing it removes the target
    _type(page, "#num-target_phase_margin_deg", "120")
    wait(page, "!!window.studio.error && !window.studio.busy")
    assert page.inner_text("#msg-target_phase_margin_deg").endswith(
        "targets.phase_margin_deg = '120': must be in [0, 90] deg")
    n = page.evaluate("window.studio.updates")
    for box in ("#num-target_phase_margin_deg", "#num-target_gain_margin_db"):
        page.fill(box, "")
        page.press(box, "Enter")
    settle(page, n)
    assert page.evaluate("window.studio.data.bode.targets") == []
    assert errors == []


def _family(page: Any, name: str) -> None:
    page.select_option("#family-name", name)
    wait(page, f"window.studio.family && window.studio.family.family === '{name}' && "
               "!window.studio.familyBusy && !window.studio.busy")


def _drag_marker(page: Any, plot_id: str, index: int, dx: float) -> tuple[float, float]:
    """Drag the family's ``index``-th zero or pole on the z-plane by ``dx`` px along the real
    axis; return where the pointer ended (as ``s = ln(z) / Ts``, its real part) and the
    marker's new ``s``."""
    _shown(page, plot_id)
    x0, y0, want = page.evaluate(f"""(() => {{ const u = window.studio.plots['{plot_id}'].u,
        r = u.over.getBoundingClientRect(), z = window.studio.family.singularities[{index}].z;
        const px = u.valToPos(z[0], 'x'), py = u.valToPos(z[1], 'y');
        return [r.left + px, r.top + py, u.posToVal(px + {dx}, 'x')]; }})()""")
    n = page.evaluate("window.studio.familyDrags || 0")
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move(x0 + dx, y0, steps=4)
    page.mouse.up()
    wait(page, f"(window.studio.familyDrags || 0) > {n} && !window.studio.familyDragBusy")
    ts = page.evaluate("window.studio.family.design.ts_s")
    return math.log(want) / ts, page.evaluate(f"window.studio.family.singularities[{index}].s[0]")


def test_a_family_s_zeros_and_poles_are_dragged_on_the_z_plane_too(studio):
    """Lead's pole and 2-DOF's feedforward pole (To), grabbed on the z-plane at exp(s Ts) and
    moved along the real axis: the parameter follows the pointer through s = ln(z) / Ts."""
    page, _, errors = studio
    try:
        _family(page, "lead")
        p0 = page.evaluate("window.studio.family.parameters.pole_rad_s")
        s_want, s_got = _drag_marker(page, "plot-zplane", 1, -10)
        got = page.evaluate("window.studio.family.parameters.pole_rad_s")
        assert got > p0 and s_got == pytest.approx(-got)
        # moved by about the pointer's travel (the exact mapping is the library's, tested on
        # the API): a small drag is a small change
        assert s_got + p0 == pytest.approx(s_want + p0, rel=0.15)
        assert float(page.input_value("#num-family_pole_rad_s")) == pytest.approx(got, rel=1e-5)
        _family(page, "2dof")
        # its feedforward's zero and pole are drawn (teal), beside the loop's poles
        parts = page.evaluate("window.studio.family.singularities.map(s => s.part)")
        assert parts == ["feedforward", "feedforward"]
        to0 = page.evaluate("window.studio.family.parameters.to_s")
        s_want, s_got = _drag_marker(page, "plot-zplane", 1, 6)
        to = page.evaluate("window.studio.family.parameters.to_s")
        assert to > to0 and s_got == pytest.approx(-1.0 / to)
        assert s_got + 1.0 / to0 == pytest.approx(s_want + 1.0 / to0, rel=0.15)
        assert float(page.input_value("#num-family_to_s")) == pytest.approx(to, rel=1e-5)
        assert page.input_value("#num-kc") == "4"  # only the family moved
    finally:
        page.select_option("#family-name", "")
    wait(page, "!window.studio.family")
    assert errors == []


def test_live_panel_tunes_kc_on_the_stand_in_brick_and_stops_it(studio, tmp_path, monkeypatch):
    """The live panel against the stand-in brick (paced, on its virtual clock): a Kc sent from
    the page lands at the brick's next sample boundary, one outside the certified range is
    refused, and STOP ends the run with the motors stopped."""
    pytest.importorskip("ev3dev2")
    pytest.importorskip("asyncssh")
    from ev3drive.brick.standin import StandinBrick

    page, _, errors = studio
    if page.viewport_size["width"] != 1024:
        pytest.skip("one width is enough")
    monkeypatch.delenv("SSH_AUTH_SOCK", raising=False)  # the user's agent is not the test's
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "3.5")  # inside the box's certified range (3.08 to 3.91)
    settle(page, n)
    assert page.is_hidden("#panel-live")
    page.click("#live-open")
    with StandinBrick(tmp_path / "brick", paced=True) as brick:
        for box, text in (("#live-host", "robot@127.0.0.1"), ("#live-port", str(brick.port)),
                          ("#live-identity", str(brick.client_key)),
                          ("#live-known-hosts", str(tmp_path / "known_hosts")),
                          ("#live-accept", brick.fingerprint()), ("#live-duration", "30"),
                          ("#live-delay", "0")):
            page.fill(box, text)
        page.click("#live-start")
        wait(page, "window.studioLive.rows >= 20 || !!window.studioLive.error")
        assert page.evaluate("window.studioLive.error") is None
        assert page.inner_text("#live-range") == ("certified Kc range: 3.077 to 3.914 %/deg "
                                                  "(outside: override)")
        page.fill("#live-kc", "3.75")
        page.click("#live-send")
        wait(page, "window.studioLive.acks.length >= 1")
        ack = page.evaluate("window.studioLive.acks[0]")
        assert ack["applied"] and ack["after"] + 1 <= ack["sample"] <= ack["after"] + 2, ack
        assert "applied at sample" in page.inner_text("#live-acks")
        page.fill("#live-kc", "5")
        page.click("#live-send")
        wait(page, "!!window.studioLive.error")
        assert page.inner_text("#live-msg") == ("kc = 5.0: is outside the certified range "
                                                "3.077 to 3.914 %/deg: give override to run "
                                                "it anyway")
        # a family design from the page: the P family at its rule's gain, which the page's
        # certificate passes, lands at a sample boundary; one it fails is refused
        try:
            page.select_option("#family-name", "p")
            wait(page, "window.studio.family && window.studio.family.family === 'p' "
                       "&& !window.studio.familyBusy")
            assert page.evaluate("window.studio.family.certificate.passed")
            fam_kc = page.evaluate("window.studio.family.parameters.kc")
            page.click("#live-send-family")
            wait(page, "window.studioLive.acks.length >= 2 || !!window.studioLive.error")
            assert page.evaluate("window.studioLive.error") is None
            ack = page.evaluate("window.studioLive.acks[1]")
            assert ack["applied"] and ack["after"] + 1 <= ack["sample"] <= ack["after"] + 2
            assert f"Kc {fam_kc!r} (override)" in ack["text"], ack  # past the P range
            assert page.evaluate("window.studioLive.family.certified")
            n = page.evaluate("window.studio.familyViews")
            _type(page, "#num-family_kc", "60")
            wait(page, f"window.studio.familyViews > {n} && !window.studio.familyBusy")
            page.click("#live-send-family")
            wait(page, "!!window.studioLive.error")
            assert page.inner_text("#live-msg") == (
                "family = 'p': is not certified over the page's model box (binding: stability, "
                "at corner (Km_max, Tm_min)): give override to run it anyway")
        finally:
            page.select_option("#family-name", "")
        page.click("#live-stop")
        wait(page, "window.studioLive.status === 'ended' || window.studioLive.status === 'lost'")
        run = brick.wait_for_run()
    assert page.evaluate("window.studioLive.end").startswith("aborted: stopped from the host")
    assert "loop times over" in page.inner_text("#live-timing")
    assert page.locator("#live-plot .uplot canvas").count() == 1
    rec = json.loads(Path(run["record"]).read_text())
    assert all(m["command"] == "stop" and m["duty"] == 0 for m in rec["motors"].values())
    page.click("#live-close")
    assert page.is_hidden("#panel-live")
    n = page.evaluate("window.studio.updates")
    _type(page, "#num-kc", "4")
    settle(page, n)
    assert errors == []
