"""The design studio's server and views, in-process on an ephemeral port of 127.0.0.1."""

from __future__ import annotations

import cmath
import dataclasses
import http.client
import json
import math
import socket
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app  # noqa: F401  (studio_cmd registers `studio`)
from ev3drive.apps.studio import api as api_mod
from ev3drive.apps.studio import jobs as jobs_mod
from ev3drive.apps.studio import server as server_mod
from ev3drive.apps.studio.controls import Controls, parse_controls
from ev3drive.apps.studio.server import start_background
from ev3drive.apps.studio.views import linear_loop
from ev3drive.design.openloop import design_open_loop
from ev3drive.design.proportional import feasible_kc_interval, saturation_limit_kc
from ev3drive.errors import ParameterError
from ev3drive.io.paramfile import load_param_file
from ev3drive.model.controllers import open_loop_inverse
from ev3drive.model.feedback import analyze_feedback
from ev3drive.model.params import FeedbackSpecs, ModelRanges
from ev3drive.model.proportional_loop import (
    closed_loop_poles,
    peak_command_pct,
    stability_limit_kc,
)
from ev3drive.model.sampled_loop import SampledLoop
from ev3drive.sim.config import SimConfig

runner = CliRunner()


@pytest.fixture(scope="module")
def srv():
    s, _ = start_background("127.0.0.1", 0)
    yield s
    s.shutdown()
    s.server_close()


def request(srv, method: str, path: str, body: Any = None, *, raw: bytes | None = None,
            headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
    host, port = srv.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=30)
    data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
    conn.request(method, path, data, {"Content-Type": "application/json", **(headers or {})})
    r = conn.getresponse()
    out = r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    conn.close()
    return out


def post(srv, path: str, body: Any) -> tuple[int, dict[str, Any]]:
    status, _, data = request(srv, "POST", path, body)
    return status, json.loads(data)


def spec_row(views: dict[str, Any], key: str) -> dict[str, Any]:
    return next(r for r in views["specs"] if r["key"] == key)


# --- page and routing ---------------------------------------------------------------------------


def test_page_and_static_files_are_served_locally(srv):
    status, hdr, body = request(srv, "GET", "/")
    assert status == 200 and hdr["content-type"].startswith("text/html")
    html = body.decode()
    assert '<script src="/static/app.js"' in html and "/static/style.css" in html
    assert "http://" not in html and "https://" not in html  # nothing from elsewhere
    assert "default-src 'self'" in hdr["content-security-policy"]
    for name, ctype in (("app.js", "text/javascript"), ("style.css", "text/css")):
        status, hdr, body = request(srv, "GET", f"/static/{name}")
        assert status == 200 and hdr["content-type"].startswith(ctype)
        # the one http:// allowed is the SVG namespace name written into exported SVG files
        # (an identifier, never fetched)
        body = body.replace(b'xmlns="http://www.w3.org/2000/svg"', b"", 1)
        assert b"http://" not in body and b"https://" not in body and b"@import" not in body
    status, _, body = request(srv, "GET", "/api/schema")
    schema = json.loads(body)
    labels = {c["label"] for c in schema["controls"]}
    assert {"Km", "Tm", "Km0", "Tm0", "To", "Kc", "Ts", "ThDotRef", "SqWaveFreq", "Vm",
            "Battery", "Mass"} <= labels
    assert schema["defaults"] == Controls().to_dict()


@pytest.mark.parametrize(("method", "path", "status"), [
    ("GET", "/nope", 404), ("GET", "/static/../server.py", 404), ("GET", "/api/update", 405),
    ("POST", "/api/nope", 404), ("DELETE", "/", 405), ("PUT", "/api/update", 405),
    ("TRACE", "/", 405), ("OPTIONS", "/api/update", 405), ("POST", "/", 405),
])
def test_unknown_routes_answer_json(srv, method, path, status):
    got, hdr, body = request(srv, method, path, {})
    assert got == status
    assert hdr["content-type"] == "application/json"
    err = json.loads(body)
    assert err["status"] == status and (path in err["error"] or method in err["error"])
    assert "server" not in hdr  # no banner (the stdlib sent "Python/3.11.7")


def test_garbage_request_line_gets_no_html_and_no_banner(srv):
    host, port = srv.server_address[:2]
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall(b"\x16\x03\x01 garbage\r\n\r\n")
        reply = b""
        while chunk := s.recv(65536):  # the server closes the connection after its answer
            reply += chunk
    assert reply.startswith(b"HTTP/1.1 400")
    head, _, body = reply.partition(b"\r\n\r\n")
    assert b"server:" not in head.lower() and b"application/json" in head
    assert json.loads(body) == {"error": "not a valid HTTP/1.1 request (Invalid HTTP request "
                                         "received)", "status": 400}
    assert post(srv, "/api/update", {})[0] == 200


def test_foreign_host_header_is_refused(srv):
    status, _, body = request(srv, "GET", "/", headers={"Host": "evil.example:8050"})
    assert status == 403 and "127.0.0.1" in json.loads(body)["error"]


def test_foreign_origin_is_refused_before_anything_is_computed(srv, monkeypatch):
    calls: list[Any] = []
    monkeypatch.setattr(api_mod, "identify_view", lambda c: calls.append(c) or {})
    host, port = srv.server_address[:2]
    for origin in ("http://evil.example", f"http://localhost:{port}", "null",
                   f"http://127.0.0.1:{port + 1}"):
        status, _, body = request(srv, "POST", "/api/identify", {},
                                  headers={"Origin": origin})
        assert status == 403, origin
        assert json.loads(body) == {
            "error": f"Origin {origin!r} refused: only the studio's own page "
                     f"(http://{host}:{port}) may call it", "status": 403}
    assert calls == []
    status, _, _ = request(srv, "POST", "/api/identify", {},
                           headers={"Origin": f"http://{host}:{port}"})
    assert status == 200 and len(calls) == 1  # the studio's own page is served


@pytest.mark.parametrize("ctype", ["text/plain", "application/x-www-form-urlencoded",
                                   "multipart/form-data; boundary=x", ""])
def test_post_must_be_application_json(srv, ctype, monkeypatch):
    calls: list[Any] = []
    monkeypatch.setattr(api_mod, "update_views", lambda c: calls.append(c) or {})
    status, _, body = request(srv, "POST", "/api/update", raw=b"{}",
                              headers={"Content-Type": ctype})
    assert status == 415
    assert json.loads(body) == {"error": f"Content-Type {ctype!r} refused: send "
                                         "application/json", "status": 415}
    assert calls == []


# --- the views ----------------------------------------------------------------------------------


def test_default_views_agree_with_the_library(srv):
    status, v = post(srv, "/api/update", {})
    assert status == 200
    for key in ("bode", "root_locus", "step", "triangle", "command", "xy", "specs", "ident",
                "kc_limits", "server_ms"):
        assert key in v
    assert all(r["linear"]["ok"] and r["robot"]["ok"] for r in v["specs"])
    c = Controls()
    a = analyze_feedback(c.kc, c.km, c.tm_s, c.ts_s)  # python-control's margins
    m = v["bode"]["margins"]
    assert m["phase_margin_deg"] == pytest.approx(a.margins_d.phase_margin_deg, abs=0.05)
    assert m["gain_margin"] == pytest.approx(a.margins_d.gain_margin, rel=1e-3)
    assert m["phase_margin_continuous_deg"] == pytest.approx(a.margins.phase_margin_deg, abs=1e-3)
    assert m["kc_stability_limit"] == pytest.approx(stability_limit_kc(c.km, c.tm_s, c.ts_s),
                                                    rel=1e-5)
    poles = np.sort_complex([complex(*p) for p in v["root_locus"]["poles_sampled_z"]])
    want = np.sort_complex(closed_loop_poles(c.kc, c.km, c.tm_s, c.ts_s))
    assert np.allclose(poles, want, atol=1e-5)
    specs = FeedbackSpecs.from_lab(c.lab())
    sat = spec_row(v, "saturation")["linear"]
    assert sat["value"] == pytest.approx(peak_command_pct(c.kc, c.km, c.tm_s, specs), rel=1e-5)
    assert v["kc_limits"]["saturation"] == pytest.approx(
        saturation_limit_kc(c.km, c.tm_s, specs), rel=1e-5)
    ramp = spec_row(v, "ramp")["linear"]
    assert ramp["value"] == pytest.approx(c.thdot_ref_deg_s / (c.kc * c.km), rel=1e-6)
    # the robot's ramp error is what the reference (reference.md) says: 7-8 deg at Kc = 4
    assert 6.5 < spec_row(v, "ramp")["robot"]["value"] < 8.5
    n = len(v["triangle"]["t"])
    assert n <= 1200 and all(len(v["triangle"][k]) == n for k in ("ref", "linear", "robot_left"))
    assert v["ident"]["fit_pct"]["left"] > 80


def test_kc_past_the_saturation_bound_fails_and_back_passes(srv):
    bound = saturation_limit_kc(7.0, 0.1, FeedbackSpecs())
    _, hi = post(srv, "/api/update", {"kc": str(1.3 * bound)})
    sat = spec_row(hi, "saturation")
    assert not sat["linear"]["ok"] and not sat["robot"]["ok"]
    assert sat["linear"]["margin"] < 0 and "first saturation at" in sat["robot"]["text"]
    _, lo = post(srv, "/api/update", {"kc": 4})
    assert spec_row(lo, "saturation")["linear"]["ok"] and spec_row(lo, "saturation")["robot"]["ok"]


def test_unstable_gain_fails_stability_on_both_models(srv):
    _, v = post(srv, "/api/update", {"kc": 80})
    st = spec_row(v, "stability")
    assert not st["linear"]["ok"] and st["linear"]["margin"] < 1
    assert not st["robot"]["ok"]  # a saturated limit cycle, not a settled servo
    status, _, data = request(srv, "POST", "/api/update", {"kc": 1000})  # diverging G(s) loop
    assert status == 200
    v = json.loads(data)
    assert None in v["triangle"]["linear"]  # the diverged part is a gap, not 1e300
    assert not spec_row(v, "saturation")["linear"]["ok"]


def test_open_loop_ramp_error_needs_km_equal_km0(srv):
    _, v = post(srv, "/api/update", {"mode": "open-loop"})
    assert not spec_row(v, "ramp")["linear"]["ok"]
    assert "without bound" in spec_row(v, "ramp")["linear"]["text"]
    assert not spec_row(v, "ramp")["robot"]["ok"]  # the robot is not the model: it drifts
    _, v = post(srv, "/api/update", {"mode": "open-loop", "km": 6.95, "tm_s": 0.095})
    e = spec_row(v, "ramp")["linear"]["value"]
    # G = G0: ThDotRef (2 To + Ts/2), the roll-off's lag plus the hold's half sample
    assert e == pytest.approx(210.0 * (2 * 0.02 + 0.005 / 2), rel=1e-6)
    assert "tol_mag_db" in v["bode"]


def test_open_loop_ramp_error_by_final_value_theorem_matches_a_long_simulation():
    # the studio's linear view is the library's SampledLoop: FVT against a 20 s ramp
    c = parse_controls({"mode": "open-loop", "km": 6.95, "tm_s": 0.12})
    loop = linear_loop(c)
    t = np.arange(4000) * c.ts_s
    _, y = loop.respond(210.0 * t)
    assert loop.dc_gain == pytest.approx(1.0)
    assert loop.ramp_error_deg(210.0) == pytest.approx(210.0 * t[-1] - y[-1], rel=1e-6)
    off = SampledLoop(loop.controller, 6.95 * 1.01, 0.12, c.ts_s)
    assert math.isinf(off.ramp_error_deg(210.0))


# --- bad input ----------------------------------------------------------------------------------


def test_control_ranges_are_their_settings_plausible_ranges():
    # the page judges a value as a parameter file is judged (model/params.PLAUSIBLE_RANGES),
    # narrower only where NARROWER says why, and every slider lies inside its range
    from ev3drive.apps.studio.controls import CONTROL_SPECS, NARROWER, OWNERS
    from ev3drive.model.params import PLAUSIBLE_RANGES

    assert set(OWNERS) == {sp.name for sp in CONTROL_SPECS} - {"step_deg"}
    for sp in CONTROL_SPECS:
        assert sp.lo <= sp.slider_lo < sp.slider_hi <= sp.hi, sp.name
        if sp.name not in OWNERS:
            continue
        owner = PLAUSIBLE_RANGES[OWNERS[sp.name]]
        want = NARROWER[sp.name][:2] if sp.name in NARROWER else (owner.lo, owner.hi)
        assert (sp.lo, sp.hi) == want, sp.name
        assert owner.lo <= sp.lo <= sp.hi <= owner.hi
    assert {k: v[:2] for k, v in NARROWER.items()} == {"sq_wave_freq_hz": (0.05, 10.0)}
    # Km in rad/(s %) (6.95 deg = 0.121 rad) is refused by the page as by the schema
    with pytest.raises(ParameterError, match=r"Km = 0\.121: must be in \[1, 100\]"):
        parse_controls({"km": 0.121})
    with pytest.raises(ParameterError, match=r"Km min = 0\.5: must be in \[1, 100\]"):
        parse_controls({"km_min": 0.5})
    # a Ts the command line accepts (up to 0.1 s) the page accepts too
    assert parse_controls({"ts_s": 0.08, "sq_wave_freq_hz": 0.25}).ts_s == 0.08



@pytest.mark.parametrize(("body", "needle", "field"), [
    ({"kc": "abc"}, "Kc = 'abc': is not a number", "kc"),
    ({"kc": -1}, "Kc = -1: must be in [0.01, 1000]", "kc"),
    ({"kc": "nan"}, "Kc", "kc"),
    ({"kc": 1e9}, "Kc = 1000000000.0", "kc"),
    ({"kc": True}, "Kc = True: must be a number", "kc"),
    ({"kc": None}, "must be a number", "kc"),
    ({"kc": [4]}, "must be a number", "kc"),
    ({"kc": ""}, "is empty", "kc"),
    ({"tm_s": "__import__('os')"}, "Tm", "tm_s"),
    ({"mode": "identify"}, "mode = 'identify'", "mode"),
    ({"disturbance": "yes"}, "disturbance (SW5) = 'yes'", "disturbance"),
    ({"colour": 1}, "unknown control", None),
    ({"mode": "open-loop", "ts_s": 0.03}, "Ts = 0.03: must be smaller than To = 0.02", "ts_s"),
    ({"km_min": 8, "km_max": 7}, "Km min = 8.0: must be <= Km max", "km_min"),
    ({"battery_v": 50}, "Battery = 50", "battery_v"),
    ({"kc": "9^999"}, "Kc = '9^999': is not a number", "kc"),
    # MATLAB's ^ is left-associative: ((((2^2)^2)^2)^2)^2 = 2^32, out of the control's range
    ({"kc": "2^2^2^2^2^2"}, "Kc = '2^2^2^2^2^2': must be in [0.01, 1000] %/deg", "kc"),
])
def test_bad_controls_are_named_and_the_server_keeps_serving(srv, body, needle, field):
    for path in ("/api/update", "/api/save", "/api/export", "/api/interval", "/api/identify"):
        status, hdr, data = request(srv, "POST", path, body)
        assert status == 400, (path, data)
        err = json.loads(data)
        assert needle in err["error"]
        assert err.get("field") == field
        assert b"Traceback" not in data and b'File "' not in data
    assert post(srv, "/api/update", {"kc": 4})[0] == 200


@pytest.mark.parametrize(("raw", "headers", "status", "needle"), [
    (b"{not json", {}, 400, "not JSON"),
    (b'{"kc": NaN}', {}, 400, "not JSON"),
    (b"\xff\xfe", {}, 400, "not JSON"),
    (b"[1, 2]", {}, 400, "must be a JSON object"),
    (b"{}", {"Content-Length": "abc"}, 400, "not a valid HTTP/1.1 request"),
    (b"{}", {"Content-Length": str(server_mod.MAX_BODY_BYTES + 1)}, 413, "refused"),
    (b"[" * 200_000, {}, 400, "nested more than 16 levels"),
    (b'{"kc": ' + b"[" * 20 + b"]" * 20 + b"}", {}, 400, "nested more than 16 levels"),
    (b"1" * 5000, {}, 400, "not JSON"),
])
def test_malformed_requests_get_clear_answers(srv, raw, headers, status, needle):
    got, _, data = request(srv, "POST", "/api/update", raw=raw, headers=headers)
    assert got == status
    err = json.loads(data)
    assert needle in err["error"] and err["status"] == status
    assert post(srv, "/api/update", {})[0] == 200


def test_a_chunked_body_over_the_limit_is_refused_while_streaming(srv):
    host, port = srv.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=30)
    chunk = b"x" * 100_000
    conn.request("POST", "/api/update", body=iter([chunk] * 11),
                 headers={"Content-Type": "application/json"}, encode_chunked=True)
    r = conn.getresponse()
    assert r.status == 413
    assert json.loads(r.read()) == {"error": "request body over 1000000 bytes refused",
                                    "status": 413}
    conn.close()


def test_an_empty_body_is_refused(srv):
    host, port = srv.server_address[:2]
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall(b"POST /api/update HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: "
                  b"application/json\r\nConnection: close\r\n\r\n")
        reply = b""
        while chunk := s.recv(65536):  # headers and body may arrive in separate segments
            reply += chunk
    text = reply.decode()
    assert text.startswith("HTTP/1.1 400") and "the request body is empty" in text


def test_an_older_request_of_the_same_page_is_superseded(srv, monkeypatch):
    calls: list[float] = []
    monkeypatch.setattr(api_mod, "update_views", lambda c, *_: calls.append(c.kc) or {"kc": c.kc})
    hdr = {"X-Studio-Client": "page-1"}
    status, h, body = request(srv, "POST", "/api/update", {"kc": 5},
                              headers={**hdr, "X-Studio-Seq": "7"})
    assert status == 200 and h["x-studio-seq"] == "7" and json.loads(body) == {"kc": 5.0}
    status, _, body = request(srv, "POST", "/api/update", {"kc": 3},
                              headers={**hdr, "X-Studio-Seq": "6"})
    assert status == 409
    assert json.loads(body) == {"error": "superseded by a newer request of the same page",
                                "status": 409}
    # another page has its own sequence
    status, _, _ = request(srv, "POST", "/api/update", {"kc": 3},
                           headers={"X-Studio-Client": "page-2", "X-Studio-Seq": "1"})
    assert status == 200 and calls == [5.0, 3.0]
    status, _, body = request(srv, "POST", "/api/update", {},
                              headers={**hdr, "X-Studio-Seq": "x1"})
    assert status == 400 and "X-Studio-Seq" in json.loads(body)["error"]


def test_heavy_jobs_are_capped_and_time_limited(srv, monkeypatch):
    import threading

    release = threading.Event()
    started = threading.Event()

    def slow(_c):
        started.set()
        release.wait(20)
        return {"done": True}

    monkeypatch.setattr(api_mod, "identify_view", slow)
    monkeypatch.setattr(jobs_mod, "HEAVY_QUEUE_S", 0.3)
    monkeypatch.setattr(jobs_mod, "HEAVY_TIMEOUT_S", 0.5)
    with ThreadPoolExecutor(1) as ex:
        first = ex.submit(request, srv, "POST", "/api/identify", {})
        assert started.wait(10)
        # the one heavy slot is taken: a second heavy job waits 0.3 s, then is told so
        status, hdr, body = request(srv, "POST", "/api/interval", {})
        assert status == 503 and hdr["retry-after"] == "2"
        assert json.loads(body)["error"].startswith("busy: 1 heavy job(s) already running")
        # light requests are not held up by it
        assert post(srv, "/api/update", {})[0] == 200
        status, _, body = first.result(30)
        assert status == 503  # it ran past HEAVY_QUEUE_S + HEAVY_TIMEOUT_S
        assert "ran longer than 0.5 s and was abandoned" in json.loads(body)["error"]
        release.set()


def test_an_internal_error_is_a_short_message_not_a_traceback(srv, monkeypatch):
    def boom(_c, *_):
        raise RuntimeError("secret detail")

    monkeypatch.setattr(api_mod, "update_views", boom)
    status, _, data = request(srv, "POST", "/api/update", {})
    assert status == 500
    assert json.loads(data)["error"] == "internal error (RuntimeError); the server keeps running"
    assert b"secret" not in data and b"Traceback" not in data
    monkeypatch.undo()
    assert post(srv, "/api/update", {})[0] == 200


def test_a_stalled_client_does_not_block_the_others(srv):
    host, port = srv.server_address[:2]
    with socket.create_connection((host, port), timeout=10) as s:
        s.sendall(b"POST /api/update HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 100\r\n"
                  b"\r\n{\"kc\"")  # and then nothing
        assert post(srv, "/api/update", {"kc": 3})[0] == 200


def test_concurrent_updates_all_succeed(srv):
    bodies = [{"kc": 2 + i % 4} for i in range(8)]
    with ThreadPoolExecutor(4) as ex:
        results = list(ex.map(lambda b: post(srv, "/api/update", b), bodies))
    assert all(s == 200 for s, _ in results)
    assert results[0][1]["specs"] == results[4][1]["specs"]  # same Kc, same answer


# --- interval, identification, save/load, export -------------------------------------------------


def test_interval_matches_the_certification_and_is_cached(srv):
    status, iv = post(srv, "/api/interval", {"km_min": 6.6, "km_max": 7.4})
    assert status == 200
    ref = feasible_kc_interval(ModelRanges(7.0, 0.1, 6.6, 7.4, 0.08, 0.12), FeedbackSpecs())
    assert iv["kc_min"] == pytest.approx(ref.kc_min, rel=1e-5)
    assert iv["kc_max"] == pytest.approx(ref.kc_max, rel=1e-5)
    assert iv["upper"]["where"] == ref.upper.where
    _, v = post(srv, "/api/update", {"km_min": 6.6, "km_max": 7.4})
    assert v["interval"] == iv and v["interval_key"] == iv["key"]
    _, other = post(srv, "/api/update", {"km_min": 6.6, "km_max": 7.45})
    assert other["interval"] is None  # not computed yet: the page fetches it separately


def test_identify_fits_both_wheels(srv):
    from ev3drive.ident.fit import identify
    from ev3drive.ident.logs import IdentData
    from ev3drive.ident.response import fit_percent, simulate_model
    from ev3drive.sim.run import simulate

    status, r = post(srv, "/api/identify", {"vm_pct": 40})
    assert status == 200
    c = parse_controls({"vm_pct": 40})
    res = simulate(c.sim_config(mode="identify"))
    want = identify(IdentData.from_sim(res)).shared
    assert r["ident"]["km"] == pytest.approx(want.km, rel=1e-5)
    assert r["ident"]["tm_s"] == pytest.approx(want.tm_s, rel=1e-5)
    assert set(r["wheels"]) == {"left", "right"} and r["wheels"]["left"]["km_ci95"][0] > 0

    def scope_fits(km: float, tm: float) -> list[float]:  # the green block, as the view shows
        return [fit_percent(res.angle_deg[:, i], simulate_model(res.time_s, res.command_pct[:, i],
                                                                km, tm)) for i in range(2)]

    got = scope_fits(r["km"], r["tm_s"])
    assert got == pytest.approx(list(r["fit_pct"].values()), abs=0.01)
    assert got[0] == pytest.approx(got[1], abs=0.01)  # both wheels matched equally well
    for km, tm in ((want.km, want.tm_s), (7.0, 0.1), (r["km"] * 1.02, r["tm_s"]),
                   (r["km"], r["tm_s"] * 1.03)):
        assert min(got) >= min(scope_fits(km, tm)) - 1e-3  # the worse wheel cannot do better


DESIGN = {"mode": "open-loop", "disturbance": True, "kc": "3.5", "km": 7.2, "tm_s": 0.09,
          "km0": 7.1, "tm0_s": 0.1, "to_s": 0.03, "ts_s": 0.004, "thdot_ref_deg_s": 180,
          "sq_wave_freq_hz": "1/4", "battery_v": 7.0, "mass_kg": 1.2, "vm_pct": 45,
          "step_deg": 30, "km_min": 6.2, "km_max": 7.9, "tm_min_s": 0.07, "tm_max_s": 0.13}


def test_save_load_round_trip_through_the_cli_reader(srv, tmp_path: Path):
    status, saved = post(srv, "/api/save", DESIGN)
    assert status == 200 and saved["filename"].endswith(".toml")
    path = tmp_path / saved["filename"]
    path.write_text(saved["toml"])
    pf = load_param_file(path)
    cfg = SimConfig.from_dict(pf.data)
    want = parse_controls(DESIGN)
    ref = want.sim_config()
    assert cfg.lab == ref.lab and cfg.robot == ref.robot
    assert (cfg.mode, cfg.disturbance, cfg.duration_s) == ("open-loop", True, ref.duration_s)
    status, loaded = post(srv, "/api/load", {"text": saved["toml"], "name": path.name})
    assert status == 200 and loaded["notes"] == []
    assert loaded["controls"] == want.to_dict()
    out = runner.invoke(app, ["simulate", "--params", str(path), "--no-figures", "--json",
                              "--out", str(tmp_path / "run")])
    assert out.exit_code == 0, out.output
    run = json.loads(out.stdout)["config"]
    assert run["lab"]["kc"] == 3.5 and run["lab"]["sq_wave_freq_hz"] == 0.25
    assert run["robot"]["body"]["mass_kg"] == 1.2 and run["sim"]["mode"] == "open-loop"


def test_load_reports_what_it_cannot_show_and_refuses_bad_files(srv):
    text = "[lab]\nKc = 3.0\n[robot.left]\nresistance_ohm = 6.0\n[sim]\ndelay_samples = 1\n"
    status, r = post(srv, "/api/load", {"text": text, "name": "x.toml"})
    assert status == 200 and r["controls"]["kc"] == 3.0
    assert any("robot.left.resistance_ohm" in n for n in r["notes"])
    assert any("delay_samples" in n for n in r["notes"])
    status, r = post(srv, "/api/load", {"text": "Kc = 2.5; Ts = 0.005;\nKm0 = 6.9\n",
                                        "name": "Robot_model_param.m"})
    assert status == 200 and r["controls"]["kc"] == 2.5 and r["controls"]["km0"] == 6.9
    for body, needle in (({"text": "[lab\nKc=1", "name": "a.toml"}, "malformed TOML"),
                         ({"text": "[colour]\nx = 1\n"}, "unknown section"),
                         ({"text": "[lab]\nKc = 5000\n"}, "Kc = 5000: must be in"),
                         ({"text": "{", "name": "a.json"}, "malformed JSON"),
                         ({"name": "a.toml"}, "send {"),
                         ({"text": "[lab]\nKc = 3\n", "name": 5}, "must be a file name"),
                         ({"text": "Kc = 9^999;\n", "name": "p.m"},
                          "p.m:1 = 'Kc = 9^999': Kc cannot be evaluated: 9^999 overflows"),
                         ({"text": "[robot]\nbattery = 1\n", "name": "a.toml"},
                          "robot.battery = 1: must be a table of settings"),
                         ({"text": "[[lab]]\n", "name": "a.toml"},
                          "lab = [{}]: must be a table of settings"),
                         ({"text": '{"lab": 5}', "name": "a.json"},
                          "lab = 5: must be a table of settings")):
        status, r = post(srv, "/api/load", body)
        assert status == 400 and needle in r["error"], r


def test_export_gives_the_lab_controller_coefficients(srv):
    status, r = post(srv, "/api/export", DESIGN)
    assert status == 200
    c = parse_controls(DESIGN)
    ol = open_loop_inverse(c.km0, c.tm0_s, c.to_s, c.ts_s)
    assert r["open_loop"]["num_z"] == list(ol.num) and r["open_loop"]["den_z"] == list(ol.den)
    ref = design_open_loop(c.km0, c.tm0_s, c.to_s, c.ts_s)  # MATLAB's c2d(COL, Ts, 'tustin')
    assert np.allclose(r["open_loop"]["num_z"], ref.num_z, rtol=1e-9)
    assert np.allclose(r["open_loop"]["den_z"], ref.den_z, rtol=1e-9)
    assert r["feedback"] == {**r["feedback"], "num_z": [3.5], "den_z": [1.0]}
    assert "COLnum = [" in r["matlab"]
    status, err = post(srv, "/api/export", {"ts_s": 0.03})  # closed loop accepts it; C_OL not
    assert status == 400 and "To" in err["error"]


# --- the command ----------------------------------------------------------------------------------


def test_studio_command_help_and_bad_ports():
    res = runner.invoke(app, ["studio", "--help"])
    assert res.exit_code == 0
    for word in ("--port", "--host", "--open", "%/deg", "deg/s", "Hz", "127.0.0.1"):
        assert word in res.output
    bad = runner.invoke(app, ["studio", "--port", "70000"])
    assert bad.exit_code == 2 and "--port" in bad.output
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = runner.invoke(app, ["studio", "--port", str(s.getsockname()[1])])
    assert busy.exit_code == 2 and "cannot serve" in busy.output


def test_shutdown_returns_once_the_serve_loop_has_ended_with_a_connection_kept_alive():
    # uvicorn never resets its own ``started``: a shutdown that waited on it always ran to its
    # 5 s bound, whether or not the server had stopped
    s, th = start_background("127.0.0.1", 0, warm=False)
    never = server_mod.make_server("127.0.0.1", 0)
    try:
        host, port = s.server_address[:2]
        conn = http.client.HTTPConnection(host, port, timeout=30)
        conn.request("GET", "/")
        assert conn.getresponse().read()  # the connection stays open (keep-alive)
        assert not s.stopped
        s.shutdown()
        assert s.stopped and not th.is_alive()
        conn.close()
        never.shutdown()  # a server that never served returns at once and is not "stopped"
        assert not never.stopped
    finally:
        s.server_close()
        never.server_close()
    with pytest.raises(ConnectionRefusedError), socket.create_connection((host, port), 5):
        pass


@pytest.mark.parametrize("target", ["pybricks", "ev3dev", "c"])
def test_programs_are_the_files_the_export_command_writes(srv, target, tmp_path: Path):
    status, r = post(srv, "/api/programs", {"controls": {"kc": 3.5}, "target": target})
    assert status == 200 and r["target"] == target
    out = runner.invoke(app, ["export", "--target", target, "--kc", "3.5", "--out",
                              str(tmp_path / "x")])
    assert out.exit_code == 0, out.output
    written = {p.name: p.read_text() for p in (tmp_path / "x").iterdir() if p.name != ".ev3drive"}
    manifest = json.loads(r["files"].pop("export.json"))
    want = json.loads(written.pop("export.json"))
    assert manifest["files"] == want["files"] and manifest["design"] == want["design"]
    assert r["files"] == written
    for name, text in r["files"].items():
        if name.endswith(".py"):
            compile(text, name, "exec")  # parses
    status, err = post(srv, "/api/programs", {"controls": {}, "target": "arduino"})
    assert status == 400
    assert err["error"] == "target = 'arduino': must be one of ['pybricks', 'ev3dev', 'c']"


def test_locus_kc_maps_a_dragged_pole_to_the_library_gain(srv):
    from ev3drive.analysis.locus import kc_for_pole
    from ev3drive.apps.studio.controls import Controls

    c = Controls()  # the page's defaults: Km, Tm, Ts of the locus
    _, v = post(srv, "/api/update", {"kc": 10})
    re_s, im_s = max(v["root_locus"]["poles_sampled"], key=lambda p: p[1])
    _, r = post(srv, "/api/locus_kc", {"controls": {"kc": 4}, "point": [re_s, im_s],
                                       "plane": "s"})
    assert r["kc"] == kc_for_pole(c.km, c.tm_s, c.ts_s, complex(re_s, im_s), plane="s")
    assert round(r["kc"], 3) == 10.0  # the pole's coordinates are sent to 6 digits
    re_z, im_z = max(v["root_locus"]["poles_sampled_z"], key=lambda p: p[1])
    _, r = post(srv, "/api/locus_kc", {"controls": {}, "point": [re_z, im_z], "plane": "z"})
    assert round(r["kc"], 3) == 10.0


@pytest.mark.parametrize(("body", "needle"), [
    ({"point": [1, "x"]}, "point = \"[1, 'x']\": must be [re, im], two numbers"),
    ({"point": [1]}, "must be [re, im], two numbers"),
    ({"point": [0, 1], "plane": "w"}, "plane = 'w': must be \"s\" or \"z\""),
    ({"point": [0, 1], "extra": 1}, 'send {"controls": {...}, "point": [re, im]'),
    ({"point": [0, 1], "controls": {"kc": -1}}, "Kc = -1: must be in [0.01, 1000]"),
])
def test_locus_kc_bad_input_is_400(srv, body, needle):
    status, _, data = request(srv, "POST", "/api/locus_kc", body)
    assert status == 400
    err = json.loads(data)
    assert err["status"] == 400 and needle in err["error"], err


def test_update_resends_the_identification_view_only_when_it_changed(srv):
    from ev3drive.apps.studio import views

    _, a = post(srv, "/api/update", {"controls": {"kc": 4}, "have": {}})
    key = a["ident"]["key"]
    assert len(key) == 16 and a["ident"]["fit_pct"]["left"] is not None
    _, b = post(srv, "/api/update", {"controls": {"kc": 9}, "have": {"ident": key}})
    assert b["ident"] == {"key": key, "same": True}
    # the cache is sound: the open-loop test computed afresh at another Kc is the same view
    views._ident_view.cache_clear()
    _, c = post(srv, "/api/update", {"kc": 9})
    assert c["ident"] == a["ident"]
    # a change the test does see (Vm) gives a new key and the whole view
    _, d = post(srv, "/api/update", {"controls": {"kc": 9, "vm_pct": 40}, "have": {"ident": key}})
    assert d["ident"]["key"] != key and d["ident"]["vm_pct"] == 40


@pytest.mark.parametrize(("have", "message"), [
    ([], 'have = []: must be {"ident": KEY}'),
    ({"ident": 3}, 'have.ident = 3: must be {"ident": KEY}'),
    ({"bode": "x"}, 'have.bode = \'x\': unknown field: send {"ident": KEY}'),
    ({"ident": "k" * 65}, f'have.ident = \'{"k" * 40}...\': must be {{"ident": KEY}}')])
def test_update_bad_have_is_400(srv, have, message):
    status, _, data = request(srv, "POST", "/api/update", {"controls": {}, "have": have})
    assert status == 400
    assert json.loads(data) == {"error": message, "status": 400}


def test_ts_slider_steps_only_through_periods_the_robot_runs_accept(srv):
    schema = json.loads(request(srv, "GET", "/api/schema")[2])
    ts = next(c for c in schema["controls"] if c["name"] == "ts_s")
    snap = ts["snap"]
    assert snap[0] == 0.001 and snap[-1] == 0.05 and len(snap) == 29
    assert 0.005 in snap and 0.0051 not in snap and 0.0096 in snap
    for v in (0.0048, 0.0096, 0.0375):  # each one answers, the 6 s ramp a whole of samples
        status, _, data = request(srv, "POST", "/api/update", {"ts_s": v})
        assert status == 200, (v, data[:200])
    status, _, data = request(srv, "POST", "/api/update", {"ts_s": 0.0051})
    assert status == 400 and b"must be a whole number (>= 1) of Ts = 0.0051 s" in data
    assert not any("snap" in c for c in schema["controls"] if c["name"] != "ts_s")


# --- the on-brick timing check  ---------------------------------------------

JITTER = {"kind": "jitter", "mean_ms": 6, "sd_ms": 1, "gap_prob": 0.01, "gap_ms": 150,
          "seed": 0, "delay": 0}


def test_timing_check_is_verify_under_the_schedule_beside_fixed_ts(srv):
    from ev3drive.sim.timing import Timing
    from ev3drive.specs.judge import worst_by_spec
    from ev3drive.validate.verify import verify_controller

    status, fixed = post(srv, "/api/timing", {"controls": {}, "timing": {"kind": "fixed"}})
    assert status == 200
    status, jit = post(srv, "/api/timing", {"controls": {}, "timing": JITTER})
    assert status == 200
    # fixed Ts: both columns are the same run, the update's robot column
    assert fixed["fixed"]["specs"] == fixed["timed"]["specs"]
    _, views = post(srv, "/api/update", {})
    assert [r["robot"] for r in fixed["fixed"]["specs"]] == [r["robot"] for r in views["specs"]]
    # jitter: the library's verify under the same schedule (what `verify --timing` runs)
    c = Controls()
    cfg = c.sim_config()
    ver = verify_controller(c.mode, robot=cfg.robot, lab=cfg.lab, controller=cfg.controllers()[0],
                            timing=Timing("jitter", 6.0, 1.0, 0.01, 150.0, seed=0))
    worst = worst_by_spec(list(ver.checks))
    got = {r["key"]: r["robot"]["value"] for r in jit["timed"]["specs"]}
    assert got["ramp"] == pytest.approx(worst["ramp_error"].measured, rel=1e-5)
    assert got["saturation"] == pytest.approx(worst["no_saturation"].measured, rel=1e-5)
    # and the jittered numbers differ from the fixed-Ts ones
    fixed_vals = {r["key"]: r["robot"]["value"] for r in jit["fixed"]["specs"]}
    assert got["ramp"] != fixed_vals["ramp"] and got["saturation"] != fixed_vals["saturation"]
    sch = jit["schedule"]
    assert sch["describe"] == "jitter:6,1,0.01,150 (seed 0)"
    # the same statistics `ev3drive verify --timing jitter:6,1,0.01,150 --seed 0` prints
    # (passes of 6 ms at Ts = 5 ms: the program runs every other sample)
    assert (sch["n_intervals"], sch["median_interval_ms"], sch["max_interval_ms"]) == (
        1375, 10.0, 150.0)
    assert len(jit["timed"]["triangle"]["t"]) == len(jit["timed"]["triangle"]["robot_left"])
    assert jit["timed"]["triangle"]["t"][1] != jit["fixed"]["triangle"]["t"][1]


def test_timing_check_with_one_sample_of_delay_is_verify_with_delay(srv):
    from ev3drive.validate.verify import verify_controller

    _, r = post(srv, "/api/timing", {"controls": {}, "timing": {"kind": "fixed", "delay": 1}})
    c = Controls()
    cfg = c.sim_config()
    ver = verify_controller(c.mode, robot=cfg.robot, lab=cfg.lab, controller=cfg.controllers()[0],
                            delay_samples=1)
    assert r["delay"] == 1 and r["fixed"]["passed"] is ver.passed


@pytest.mark.parametrize(("timing", "field", "needle"), [
    ({**JITTER, "gap_prob": 1.5}, "timing_gap_prob", "timing.gap_prob = 1.5: must be in [0, 1)"),
    ({**JITTER, "mean_ms": "abc"}, "timing_mean_ms", "timing.mean_ms = 'abc': is not a number"),
    ({**JITTER, "mean_ms": 0.1}, "timing_mean_ms", "timing.mean_ms = 0.1: must be >= 0.5 ms"),
    ({**JITTER, "sd_ms": -1}, "timing_sd_ms", "timing.sd_ms = -1.0"),
    ({**JITTER, "seed": 1.5}, "timing_seed", "timing.seed = 1.5: must be a whole number >= 0"),
    ({**JITTER, "delay": 2}, "timing_delay", "timing.delay = 2: must be 0 or 1 sample"),
    ({"kind": "replay"}, "timing_kind", "timing.kind = 'replay': must be one of"),
    ({"kind": "fixed", "mean_ms": 6}, "timing_mean_ms", "is not a setting of fixed timing"),
    ({k: v for k, v in JITTER.items() if k != "gap_ms"}, "timing_gap_ms", "is missing"),
])
def test_timing_check_bad_values_are_400_naming_the_field(srv, timing, field, needle):
    status, err = post(srv, "/api/timing", {"controls": {}, "timing": timing})
    assert status == 400 and err["status"] == 400
    assert needle in err["error"] and err["field"] == field
    assert post(srv, "/api/timing", {"controls": {}, "timing": JITTER})[0] == 200


def test_timing_check_without_a_timing_is_400(srv):
    status, err = post(srv, "/api/timing", {"controls": {}})
    assert status == 400 and "timing" in err["error"]


# --- a precomputed map  -------------------------------------------------------


@pytest.fixture(scope="module")
def small_map():
    """A map the way `ev3drive map` makes it, small: 3 gains x 2 periods x 2 delays, 4 robots."""
    from ev3drive.encoding import dumps
    from ev3drive.validate.passmap import pass_rate_map

    # seed 9: robots whose Kc 3 column fails half of them in every cell (a grey cell, not only
    # the ends of the colour map); the robots are Philox draws of (seed, robot index)
    m = pass_rate_map([3.0, 4.0, 5.0], [0.005, 0.01], [0, 1], robots=4, seed=9)
    return m, dumps({**m.to_dict(), "versions": {"ev3drive": "test"}})


def test_a_loaded_map_is_the_library_map_on_its_cells(srv, small_map):
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    from ev3drive.plots.certmap import feasible_outline

    m, text = small_map
    status, v = post(srv, "/api/map", {"text": text, "name": "map.json"})
    assert status == 200
    assert (v["kc"], v["ts_ms"], v["delays"], v["robots"]) == ([3.0, 4.0, 5.0], [5.0, 10.0],
                                                                [0, 1], 4)
    # the cells of map.png: midpoints between centres, half a step beyond the ends
    assert v["kc_edges"] == [2.5, 3.5, 4.5, 5.5] and v["ts_edges_ms"] == [2.5, 7.5, 12.5]
    for d, panel in enumerate(v["panels"]):
        assert panel["pass_rate"] == m.pass_rate[d].tolist()
        assert panel["n_feasible"] == int(m.feasible[d].sum()) and panel["cells"] == 6
        assert panel["color"][0][0] == to_hex(colormaps["viridis"](float(m.pass_rate[d, 0, 0])))
        assert len(panel["outline"]) == len(feasible_outline(m.feasible[d]))
    # at this seed: Kc 3 fails 2 of 4 robots (ramp) everywhere, Kc 4 passes all at 5 ms
    assert m.failed[:, :, 0].tolist() == [[2, 2], [2, 2]] and m.failed[0, 0, 1] == 0
    key = v["key"]
    status, cell = post(srv, "/api/map_cell", {"key": key, "controls": {}, "delay": 0})
    assert status == 200
    assert cell["cell"] == {"kc": 4.0, "ts_s": 0.005, "pass_rate": 1.0, "failed": 0,
                            "robots": 4, "feasible": True}
    _, cell = post(srv, "/api/map_cell", {"key": key, "controls": {"kc": 3.2, "ts_s": 0.01},
                                          "delay": 1})
    assert cell["cell"] == {"kc": 3.0, "ts_s": 0.01, "pass_rate": 0.5, "failed": 2,
                            "robots": 4, "feasible": False}
    _, cell = post(srv, "/api/map_cell", {"key": key, "controls": {"kc": 10}, "delay": 0})
    assert cell["cell"] is None
    assert cell["reason"] == ("Kc = 10, Ts = 5 ms is outside the map's grid (Kc 3 to 5, "
                              "Ts 5 to 10 ms)")


def test_a_map_of_one_delay_has_no_cell_for_the_other(srv, small_map):
    m, text = small_map
    doc = json.loads(text)
    doc.update(delays=[0], failed=doc["failed"][:1], pass_rate=doc["pass_rate"][:1],
               feasible=doc["feasible"][:1], worst={k: w[:1] for k, w in doc["worst"].items()})
    _, v = post(srv, "/api/map", {"text": json.dumps(doc), "name": "d0.json"})
    assert len(v["panels"]) == 1
    _, cell = post(srv, "/api/map_cell", {"key": v["key"], "controls": {}, "delay": 1})
    assert cell["cell"] is None
    assert cell["reason"] == "the map has no panel for delay 1 (it has [0])"


@pytest.mark.parametrize(("make", "needle"), [
    (lambda d: json.dumps({**d, "kind": "ev3drive.verify"}),
     "map 'x.json' kind = 'ev3drive.verify': is not 'ev3drive.map': not a map written by "
     "`ev3drive map --out DIR`"),
    (lambda d: json.dumps(d)[:-5], "map 'x.json' = 'text': is not JSON:"),
    (lambda d: "[1, 2]", "map 'x.json' = 'list': must be a JSON object (map.json)"),
    (lambda d: json.dumps({**d, "failed": [[[0]]]}), "map 'x.json' failed = '[[[0]]]': must be "
                                                     "an array [delay][ts][kc] of shape (2, 2, 3)"),
    (lambda d: json.dumps({**d, "kc": [5.0, 4.0, 3.0]}),
     "map 'x.json' kc = '[5.0, 4.0, 3.0]': must increase"),
    (lambda d: json.dumps({k: v for k, v in d.items() if k != "population"}),
     "map 'x.json' population = None: is missing"),
])
def test_a_bad_map_file_is_400_with_a_clear_message(srv, small_map, make, needle):
    doc = json.loads(small_map[1])
    status, err = post(srv, "/api/map", {"text": make(doc), "name": "x.json"})
    assert status == 400 and err["status"] == 400
    assert needle in err["error"], err["error"]


@pytest.mark.parametrize(("body", "needle"), [
    ({"key": "0123456789abcdef", "controls": {}, "delay": 0},
     "map key = '0123456789abcdef': no such map loaded: load map.json again"),
    ({"key": "k", "controls": {}, "delay": 2}, "timing.delay = 2: must be 0 or 1 sample"),
    ({"text": "{}"}, 'text = \'{}\': unknown field: send {"key": KEY, "controls": {...}, '
                     '"delay": 0 | 1}'),
])
def test_map_cell_bad_requests_are_400(srv, body, needle):
    status, err = post(srv, "/api/map_cell", body)
    assert status == 400 and needle in err["error"], err


# --- controller families  ---------------------------------------------------


def test_a_family_is_its_rule_over_the_box_certified_by_the_library(srv):
    from ev3drive.design.certify import certify_box
    from ev3drive.design.families import family_from_box
    from ev3drive.model.signals import step

    c = Controls()
    status, v = post(srv, "/api/family", {"controls": {}, "family": {"name": "lead"}})
    assert status == 200
    d = family_from_box("lead", c.ranges(), c.specs())
    assert v["parameters"] == d.parameters()
    assert v["design"]["num_z"] == list(d.controller().num)
    summ = certify_box(d, c.ranges(), c.specs()).summary()
    rows = {r["key"]: r for r in v["certificate"]["rows"]}
    assert v["certificate"]["passed"] is False and v["certificate"]["binding"] == "saturation"
    assert rows["headroom_saturation"]["value"] == pytest.approx(
        100 * summ["headroom_saturation"], rel=1e-4)
    assert rows["headroom_saturation"]["ok"] is False and rows["headroom_ramp"]["ok"] is True
    assert rows["tracking_rms_deg"]["value"] == pytest.approx(summ["tracking_rms_deg"], rel=1e-4)
    assert rows["tracking_rms_deg"]["where"] == summ["tracking_rms_deg_where"]
    # the step of the linear loop at the model point
    t = np.arange(round(4.5 / c.ts_s) + 1) * c.ts_s
    _, y = SampledLoop(d.controller(), c.km, c.tm_s, c.ts_s).respond(step(c.step_deg, 0.1)(t))
    assert v["step"]["linear"] == pytest.approx(np.round(y, 4).tolist(), abs=1e-9)


def test_family_parameters_given_override_the_rule(srv):
    status, v = post(srv, "/api/family", {"controls": {"ts_s": 0.01}, "family": {
        "name": "pi", "method": "zoh", "params": {"kp": "2.5", "ti_s": 0.5}}})
    assert status == 200
    assert (v["parameters"]["kp"], v["parameters"]["ti_s"]) == (2.5, 0.5)
    assert v["design"]["method"] == "zoh" and v["design"]["ts_s"] == 0.01
    _, two = post(srv, "/api/family", {"controls": {}, "family": {"name": "2dof"}})
    assert two["certificate"]["passed"] is True and two["parameters"]["fb.kc"] == 0.5


@pytest.mark.parametrize(("family", "field", "needle"), [
    ({"name": "pd"}, "family_name", "family.name = 'pd': must be one of ['p', 'lead', 'lag', "
                                    "'pi', 'pid', '2dof']"),
    ({"name": "lead", "method": "euler"}, "family_method", "family.method = 'euler': must be"),
    ({"name": "lead", "params": {"k": "abc"}}, "family_k", "family.k = 'abc': is not a number"),
    ({"name": "lead", "params": {"zero_rad_s": -1}}, "family_zero_rad_s",
     "family.zero_rad_s = -1.0: must be > 0"),
    ({"name": "2dof", "params": {"fb.kc": 0}}, "family_fb_kc", "family.fb.kc = 0.0: must be > 0"),
    ({"name": "pid", "params": {"kc": 1}}, "family_kc", "family.kc = 1: is not a parameter of "
                                                        "pid (it takes kp, ti_s, td_s, n_filter, "
                                                        "aw_beta)"),
])
def test_family_bad_values_are_400_naming_the_field(srv, family, field, needle):
    status, err = post(srv, "/api/family", {"controls": {}, "family": family})
    assert status == 400 and err["field"] == field and needle in err["error"], err


# --- no input gives a 500 -----------------------------------------------------------------------


@pytest.mark.parametrize("family", [
    {"name": "p", "params": {"kc": 60}}, {"name": "pi", "params": {"kp": 50}},
    {"name": "pi", "params": {"ti_s": 0.01}}, {"name": "lead", "params": {"k": 60}},
    {"name": "2dof", "params": {"fb.kc": 100}},
])
def test_a_family_unstable_over_the_box_is_a_verdict_not_an_error(srv, family):
    from ev3drive.apps.studio.controls import parse_family
    from ev3drive.design.certify import certify_box

    status, v = post(srv, "/api/family", {"controls": {}, "family": family})
    assert status == 200, v
    cert = v["certificate"]
    c = Controls()
    lib = certify_box(parse_family(family, c), c.ranges(), c.specs())
    assert lib.unstable and not lib.passed  # the library's verdict, which the page shows
    assert cert["unstable"] is True and cert["passed"] is False
    assert cert["min_headroom_pct"] is None and cert["min_headroom_text"] == "unstable"
    rows = {r["key"]: r for r in cert["rows"]}
    assert rows["headroom_stability"]["ok"] is False
    assert rows["headroom_stability"]["text"] == lib.headroom_text("stability")
    assert rows["headroom_stability"]["text"].startswith("unstable at ")


def test_the_lag_family_is_called_lag(srv):
    status, v = post(srv, "/api/family", {"controls": {}, "family": {"name": "lag"}})
    assert status == 200 and v["family"] == "lag" and v["design"]["family"] == "lag"
    assert v["parameters"]["pole_rad_s"] < v["parameters"]["zero_rad_s"]


BIG = 10 ** 400
JITTER_BIG = {**JITTER, "mean_ms": BIG}


@pytest.mark.parametrize(("path", "body", "field", "needle"), [
    ("/api/update", {"kc": BIG}, "kc", "is too large to be a number"),
    ("/api/update", {"ts_s": -BIG}, "ts_s", "is too large to be a number"),
    ("/api/update", {"kc": "1e400"}, "kc", "Kc = '1e400': is not a number"),
    ("/api/locus_kc", {"point": [BIG, 0]}, None, "must be [re, im], two numbers"),
    ("/api/locus_kc", {"point": [0, 1e300]}, None, "must be [re, im], two numbers"),
    ("/api/timing", {"timing": JITTER_BIG}, "timing_mean_ms", "is too large to be a number"),
    ("/api/timing", {"timing": {**JITTER, "sd_ms": 1e300}}, "timing_sd_ms", "too large"),
    ("/api/timing", {"timing": {**JITTER, "mean_ms": 1e5}}, "timing_mean_ms",
     "timing.mean_ms = 100000.0: must be <= 1000 ms"),
    ("/api/family", {"family": {"name": "lead", "params": {"k": BIG}}}, "family_k",
     "is too large to be a number"),
    ("/api/load", {"text": "[" * 5000 + "]" * 5000, "name": "a.json"}, None,
     "a.json:1 = '5000 levels': nested more than 16 levels deep"),
    ("/api/load", {"text": "a = " + "[" * 5000 + "]" * 5000, "name": "a.toml"}, None,
     "a.toml:1 = '5000 levels': nested more than 16 levels deep"),
    ("/api/load", {"text": "x = " + "{a = " * 3000 + "}" * 3000, "name": "d.toml"}, None,
     "nested more than 16 levels deep"),
])
def test_huge_deep_and_unbounded_values_are_400_naming_the_field(srv, path, body, field, needle):
    status, err = post(srv, path, body)
    assert status == 400 and err["status"] == 400 and needle in err["error"], err
    assert err.get("field") == field
    assert post(srv, "/api/update", {})[0] == 200


@pytest.mark.parametrize("seq", ["\u00b2", "\u00b9\u00b2", "1\u00bd", "-1", "1.0", "1 2"])
def test_a_sequence_number_that_is_not_ascii_digits_is_400(srv, seq):
    status, _, data = request(srv, "POST", "/api/update", {},
                              headers={"X-Studio-Client": "p", "X-Studio-Seq": seq})
    assert status == 400 and "X-Studio-Seq a whole number" in json.loads(data)["error"]


@pytest.mark.parametrize("host", ["[::1]evil.com", "[::1]:80evil", "127.0.0.1:80:80",
                                  "127.0.0.1 evil", "127.0.0.1@evil.com", "[::1", "",
                                  "127.0.0.1.evil.com", "localhost:http"])
def test_a_host_that_is_not_loopback_when_parsed_is_refused(srv, host):
    status, _, body = request(srv, "GET", "/", headers={"Host": host})
    assert status == 403 and "refused" in json.loads(body)["error"]


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.1:8050", "localhost:1", "[::1]:8050",
                                  "LOCALHOST"])
def test_loopback_hosts_are_served(srv, host):
    assert request(srv, "GET", "/api/schema", headers={"Host": host})[0] == 200


# Values a page (or anyone on the machine) could send: huge and tiny numbers, non-finite ones,
# text of every script, the lab's expressions, wrong types and nested structures.
_LEAF = st.one_of(
    st.floats(min_value=1e-3, max_value=200.0), st.integers(min_value=0, max_value=200),
    st.integers(min_value=-(10 ** 400), max_value=10 ** 400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["1/6", "9^999", "1e400", "-0", " 4 ", "\u0663", "\u00b2", "2^2^2^2^2",
                     "0x10", "1_0", "nan", "inf", "__import__('os')", "4" * 300]),
    st.booleans(), st.none())
_VALUE = st.recursive(_LEAF, lambda kids: st.lists(kids, max_size=3)
                      | st.dictionaries(st.text(max_size=4), kids, max_size=3), max_leaves=6)
_NAMES = [f.name for f in dataclasses.fields(Controls)]
_CONTROLS = st.dictionaries(st.sampled_from([*_NAMES, "bogus"]), _VALUE, min_size=1,
                            max_size=3) | st.fixed_dictionaries({}, optional={
    # designs the controls accept, unstable ones among them (Kc 60), so the fuzz reaches the
    # computations too
    "kc": st.floats(min_value=0.2, max_value=80.0) | st.sampled_from(["60", "1/3"]),
    "sq_wave_freq_hz": st.sampled_from(["1/6", "1/4", 0.2]),
    "ts_s": st.sampled_from([0.005, "0.01", "1/200"]),
    "mode": st.sampled_from(["closed-loop", "open-loop"])})
_TIMING = st.dictionaries(st.sampled_from(["kind", *JITTER, "replay"]), _VALUE, max_size=4) | \
    st.builds(lambda k, v: {**JITTER, k: v}, st.sampled_from(list(JITTER)), _VALUE)
_FAMILY_PARAMS = {"p": ["kc"], "lead": ["k", "zero_rad_s", "pole_rad_s"],
                  "lag": ["k", "zero_rad_s", "pole_rad_s"], "pi": ["kp", "ti_s", "aw_beta"],
                  "pid": ["kp", "ti_s", "td_s", "n_filter", "aw_beta"],
                  "2dof": ["fb.kc", "km0", "tm0_s", "to_s"]}
_FAMILY = st.fixed_dictionaries(
    {"name": st.sampled_from(list(_FAMILY_PARAMS)) | _LEAF},
    optional={"method": st.sampled_from(["tustin", "zoh", "matched"]) | _LEAF,
              "params": _VALUE}) | st.sampled_from(list(_FAMILY_PARAMS)).flatmap(
    # a family with its own parameters at values over a wide range: unstable designs included
    lambda name: st.fixed_dictionaries({"name": st.just(name), "params": st.dictionaries(
        st.sampled_from(_FAMILY_PARAMS[name]), st.floats(min_value=1e-3, max_value=200.0)
        | _LEAF, max_size=2)}))
_TEXT = st.one_of(st.text(max_size=40), st.sampled_from([
    "[lab]\nKc = 1e400\n", "[lab]\nKc = 99999999999999999999999999999999999999\n",
    "[lab]\nSqWaveFreq = 0\n", "[sim]\nmode = 1\n", "Kc = 1/0;\n", "Ts = 9^9^9;\n",
    '{"lab": {"Kc": 1e999}}', "[lab]\nKc = nan\n", "[lab]\nTs = inf\n"]))
_ENDPOINTS: dict[str, Any] = {
    "/api/update": _CONTROLS | st.fixed_dictionaries({"controls": _CONTROLS, "have": _VALUE}),
    "/api/save": _CONTROLS,
    "/api/export": _CONTROLS,
    "/api/locus_kc": st.fixed_dictionaries({"point": _VALUE | st.lists(_LEAF, min_size=2,
                                                                       max_size=2)},
                                           optional={"controls": _CONTROLS,
                                                     "plane": st.sampled_from(["s", "z"]) | _LEAF}),
    "/api/timing": st.fixed_dictionaries({"timing": _TIMING}, optional={"controls": _CONTROLS}),
    "/api/family": st.fixed_dictionaries({"family": _FAMILY}, optional={"controls": _CONTROLS}),
    "/api/load": st.fixed_dictionaries({"text": _TEXT}, optional={"name": st.sampled_from(
        ["a.toml", "a.json", "p.m", "x", ""]) | _LEAF}),
    "/api/map": st.fixed_dictionaries({"text": _TEXT}, optional={"name": _LEAF}),
    "/api/map_cell": st.fixed_dictionaries({"key": _LEAF, "delay": _LEAF},
                                           optional={"controls": _CONTROLS}),
    "/api/programs": st.fixed_dictionaries({"target": st.sampled_from(["pybricks", "c"]) | _LEAF},
                                           optional={"controls": _CONTROLS}),
    "/api/interval": _CONTROLS,
    "/api/identify": _CONTROLS,
}
_HEAVY_FUZZ = {"/api/identify": 6, "/api/interval": 12, "/api/programs": 12, "/api/family": 40}


def _answered_without_a_bug(srv, path: str, body: Any) -> int:
    status, hdr, data = request(srv, "POST", path, raw=json.dumps(body).encode())
    assert status < 500, (path, body, data[:300])
    assert hdr["content-type"] == "application/json"
    if status >= 400:
        err = json.loads(data)
        assert err["status"] == status and err["error"] and b"Traceback" not in data
    return status


@pytest.mark.parametrize("path", sorted(_ENDPOINTS))
def test_fuzzing_every_endpoint_finds_no_5xx_and_the_server_keeps_answering(srv, path):
    @settings(max_examples=_HEAVY_FUZZ.get(path, 60), deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(body=_ENDPOINTS[path] | _VALUE)
    def fuzz(body: Any) -> None:
        seen.append(_answered_without_a_bug(srv, path, body))

    seen: list[int] = []
    fuzz()
    assert post(srv, "/api/update", {"kc": 4})[0] == 200
    # the fuzz reached the computations, not only the refusals (a map needs a map file; the
    # identification's few examples may all be refused)
    assert 200 in seen or path in ("/api/identify", "/api/map", "/api/map_cell"), seen


@settings(max_examples=60, deadline=None, derandomize=True)
@given(client=st.text(st.characters(min_codepoint=0x20, max_codepoint=0xFF), max_size=70),
       seq=st.text(st.characters(min_codepoint=0x20, max_codepoint=0xFF), max_size=18),
       host=st.text(st.characters(min_codepoint=0x21, max_codepoint=0xFF), max_size=30))
def test_fuzzing_the_headers_finds_no_5xx(srv, client, seq, host):
    for headers in ({"X-Studio-Client": client, "X-Studio-Seq": seq}, {"Host": host},
                    {"Origin": host}):
        status, _, data = request(srv, "POST", "/api/save", {}, headers=headers)
        assert status in (200, 400, 403), (headers, data)


# --- slow and idle connections ----------------------------------------------------------------


def _until_closed(sock: socket.socket) -> bytes:
    """Everything the server sends until it closes the connection (the socket's timeout bounds
    the wait; nothing here sleeps)."""
    got = b""
    while chunk := sock.recv(65536):
        got += chunk
    return got


def test_slow_silent_and_idle_connections_are_closed_and_others_still_served():
    srv, _ = start_background("127.0.0.1", 0, warm=False, read_timeout_s=1.0,
                              idle_timeout_s=1.0)
    host, port = srv.server_address[:2]
    partial = [b"POST /api/update HTTP/1.1\r\nHost: 127.0.0.1\r\n",  # the head, cut
               b"POST /api/update HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: "
               b"application/json\r\nContent-Length: 100\r\n\r\n{\"kc\""]  # the body, cut
    socks = []
    try:
        for i in range(12):  # a bounded number of slow clients, all held at once
            s = socket.create_connection((host, port), timeout=60)
            if i % 3 < 2:
                s.sendall(partial[i % 3])
            socks.append(s)  # every third sends nothing at all
        # a well-behaved client is answered while they hang
        assert request(srv, "GET", "/api/schema")[0] == 200
        for i, s in enumerate(socks):
            reply = _until_closed(s)  # returns once the server closed it
            if i % 3 == 2:
                assert reply == b""  # a silent connection is just closed
            else:
                head, _, body = reply.partition(b"\r\n\r\n")
                assert head.startswith(b"HTTP/1.1 408"), reply[:200]
                assert json.loads(body) == {"error": "request not received within 1 s; "
                                                     "connection closed", "status": 408}
        # an idle keep-alive connection is closed after its answer
        with socket.create_connection((host, port), timeout=60) as s:
            s.sendall(b"GET /api/schema HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            reply = _until_closed(s)
            assert reply.startswith(b"HTTP/1.1 200") and b'"controls"' in reply
        assert request(srv, "GET", "/api/schema")[0] == 200
    finally:
        for s in socks:
            s.close()
        srv.shutdown()
        srv.server_close()


@settings(max_examples=20, deadline=None, derandomize=True)
@given(design=st.sampled_from(list(_FAMILY_PARAMS)).flatmap(lambda name: st.fixed_dictionaries({
    "name": st.just(name), "method": st.sampled_from(["tustin", "zoh", "matched"]),
    "params": st.dictionaries(st.sampled_from(_FAMILY_PARAMS[name]),
                              st.floats(min_value=1e-3, max_value=200.0), max_size=3)})),
       kc=st.floats(min_value=0.5, max_value=80.0))
def test_any_family_design_is_a_result_or_a_refusal_of_its_own_field(srv, design, kc):
    """Whatever the family's parameters, stable or not: a certificate (200), or a 400 naming
    the parameter the family refuses (a zero above its pole...)."""
    status, v = post(srv, "/api/family", {"controls": {"kc": kc}, "family": design})
    if status == 400:
        assert v["field"].startswith("family_"), v
        return
    assert status == 200, v
    cert = v["certificate"]
    assert not (cert["passed"] and cert["unstable"])
    assert (cert["min_headroom_pct"] is None) == cert["unstable"]
    assert all(r["ok"] is False for r in cert["rows"] if r["unit"] == "%" and r["value"] is None)


def test_a_drag_follows_the_locus_from_the_gain_shown(srv):
    """The nearest pole over the whole Kc range can be far along the locus from where the drag
    started; from ``near_kc`` the gain moves at most a factor 1.5 per answer, and ``at_edge``
    says to ask again from there."""
    from ev3drive.analysis.locus import kc_for_pole

    c = Controls()
    _, v = post(srv, "/api/update", {"kc": 4})
    re_s, im_s = max(v["root_locus"]["poles_sampled"], key=lambda p: p[1])
    above = [re_s, im_s + 30.0]  # 30 1/s up the branch (60 px in the old +/-150 view)
    assert kc_for_pole(c.km, c.tm_s, c.ts_s, complex(*above), plane="s") > 20
    _, r = post(srv, "/api/locus_kc", {"controls": {"kc": 4}, "point": above, "near_kc": 4})
    assert r == {"kc": pytest.approx(6.0, rel=1e-9), "at_edge": True}
    # on the z-plane's real axis near 1 (the branch before it breaks away): the whole range
    # answers a gain near the floor, the drag one step down
    assert kc_for_pole(c.km, c.tm_s, c.ts_s, 0.99 + 0j, plane="z") < 0.3
    _, r = post(srv, "/api/locus_kc", {"point": [0.99, 0], "plane": "z", "near_kc": 4})
    assert r == {"kc": pytest.approx(4 / 1.5, rel=1e-9), "at_edge": True}
    # a point on the branch within the window: its own gain, not at the edge
    z = max(SampledLoop.proportional(5.0, c.km, c.tm_s, c.ts_s).poles, key=lambda p: p.imag)
    s = np.log(z) / c.ts_s
    _, r = post(srv, "/api/locus_kc", {"point": [s.real, s.imag], "near_kc": 4})
    assert r["kc"] == pytest.approx(5.0, rel=1e-5) and r["at_edge"] is False
    # one further along: the answer stops at the edge, and asking again from there reaches it
    z = max(SampledLoop.proportional(12.0, c.km, c.tm_s, c.ts_s).poles, key=lambda p: p.imag)
    s, near, steps = np.log(z) / c.ts_s, 4.0, 0
    while True:
        _, r = post(srv, "/api/locus_kc", {"point": [s.real, s.imag], "near_kc": near})
        steps += 1
        if not r["at_edge"]:
            break
        assert r["kc"] == pytest.approx(near * 1.5, rel=1e-6)
        near = r["kc"]
    # 4 -> 6 -> 9, and from 9 the window holds 12
    assert r["kc"] == pytest.approx(12.0, rel=1e-5) and steps == 3
    status, err = post(srv, "/api/locus_kc", {"point": [0, 1], "near_kc": 0})
    assert status == 400 and "near_kc = 0.0: must be in [0.01, 1000]" in err["error"]


# --- validation by the routes' schemas, margin targets, the ramp bound on |L| --------------------


def test_every_route_has_its_schema():
    from ev3drive.apps.studio.schemas import SCHEMAS

    assert set(SCHEMAS) == set(api_mod.POST_JOBS)


@pytest.mark.parametrize("kc", [1.0, 3.0, 4.0, 20.0, 60.0])
def test_margin_targets_are_judged_on_the_sampled_loops_margins(srv, kc):
    from ev3drive.specs.judge import judge_margin_targets

    status, v = post(srv, "/api/update", {"controls": {"kc": kc}, "targets": {
        "gain_margin_db": "6", "phase_margin_deg": 45}})
    assert status == 200
    loop = SampledLoop.proportional(kc, Controls.km, Controls.tm_s, Controls.ts_s)
    want = [ch.to_dict() for ch in judge_margin_targets(
        loop.margins(), loop.stable, gain_margin_db=6.0, phase_margin_deg=45.0)]
    assert v["bode"]["targets"] == json.loads(json.dumps(want).replace("NaN", "null"))
    m = v["bode"]["margins"]
    gm, pm = v["bode"]["targets"]
    if loop.stable:
        assert gm["measured"] == pytest.approx(m["gain_margin_db"], rel=1e-5)
        assert gm["passed"] is (m["gain_margin_db"] >= 6.0)
        assert pm["passed"] is (m["phase_margin_deg"] >= 45.0)
    else:  # past the stability limit: no margin to judge, and nothing passes
        assert gm["status"] == pm["status"] == "not meaningful"
    # no targets: none judged
    _, bare = post(srv, "/api/update", {"controls": {"kc": kc}})
    assert bare["bode"]["targets"] == []


@pytest.mark.parametrize(("targets", "field", "message"), [
    ({"gain_margin_db": 100}, "target_gain_margin_db",
     "targets.gain_margin_db = 100: must be in [0, 40] dB"),
    ({"phase_margin_deg": "x"}, "target_phase_margin_deg",
     "targets.phase_margin_deg = 'x': is not a number"),
    ({"phase_margin_deg": True}, "target_phase_margin_deg",
     "targets.phase_margin_deg = True: must be a number"),
    ({"delay_margin": 1}, None,
     "targets.delay_margin = 1: unknown field: send {\"gain_margin_db\": DB, "
     "\"phase_margin_deg\": DEG}"),
])
def test_a_refused_margin_target_names_its_box(srv, targets, field, message):
    status, err = post(srv, "/api/update", {"controls": {}, "targets": targets})
    assert status == 400
    assert err == {"error": message, "status": 400, **({"field": field} if field else {})}


@pytest.mark.parametrize("kc", [0.5, 1.0, 2.0, 2.9, 3.0, 4.0, 10.0])
def test_the_ramp_bound_on_l_agrees_with_the_ramp_spec(srv, kc):
    """The bound's verdict is the linear ramp spec's (for a stable loop), and the line is
    (v / limit) / w in dB below 0 dB, where |L(s)|'s low-frequency asymptote Kc Km / w must
    lie above it."""
    _, v = post(srv, "/api/update", {"controls": {"kc": kc}})
    rb, specs = v["bode"]["ramp_bound"], FeedbackSpecs()
    kv_min = specs.speed_deg_s / specs.ramp_error_limit_deg
    assert rb["kv_min"] == pytest.approx(kv_min, rel=1e-6)
    assert rb["kv"] == pytest.approx(kc * Controls.km, rel=1e-6)
    ramp = spec_row(v, "ramp")["linear"]
    if ramp["status"] != "not meaningful":
        assert rb["met"] is ramp["ok"]
    w, db = np.array(rb["w"]), np.array(rb["db"])
    assert w.size > 10 and w.max() < kv_min
    np.testing.assert_allclose(db, 20 * np.log10(kv_min / w), atol=2e-3)
    # at the lowest frequency |L(s)| is on its asymptote: above the bound iff the spec holds
    lc0 = v["bode"]["lc_mag_db"][0]
    assert bool(lc0 > db[0]) is rb["met"]


@pytest.mark.parametrize(("name", "index", "point", "param"), [
    ("lead", 0, [-12.5, 3.0], "zero_rad_s"), ("lead", 1, [-41.0, 0.0], "pole_rad_s"),
    ("lag", 0, [-0.8, 0.0], "zero_rad_s"), ("pi", 0, [-2.5, -1.0], "ti_s"),
    ("pid", 0, [-3.0, 0.0], "ti_s"), ("pid", 1, [-20.0, 15.0], "td_s"),
    ("pid", 2, [-300.0, 0.0], "n_filter")])
def test_a_dragged_family_zero_or_pole_moves_its_parameters(srv, name, index, point, param):
    """The answer is the library's design with that singularity moved, and the design's
    singularity is where it was dragged (on the real axis for a real one)."""
    from ev3drive.apps.studio.controls import parse_family

    c = parse_controls({})
    base = parse_family({"name": name}, c)
    status, r = post(srv, "/api/family", {"controls": {}, "family": {"name": name},
                                          "drag": {"index": index, "point": point}})
    assert status == 200, r
    moved = base.with_singularity_at(index, complex(*point))
    assert r["parameters"] == pytest.approx(moved.parameters(), rel=1e-12)
    assert r["parameters"][param] != pytest.approx(base.parameters()[param])
    where = [complex(*sg["s"]) for sg in r["singularities"]]
    want = complex(point[0], point[1] if name == "pid" and index < 2 else 0.0)
    assert min(abs(w - want) for w in where) <= 1e-6 * abs(want)


@pytest.mark.parametrize(("body", "field", "message"), [
    ({"family": {"name": "p"}, "drag": {"index": 0, "point": [-1, 0]}}, None,
     "drag.index = 0: p has no draggable zero or pole"),
    ({"family": {"name": "pi"}, "drag": {"index": 0, "point": [2, 0]}}, "family_ti_s",
     "family.ti_s = 'Re s = 2': must be in the left half-plane (Re s < 0)"),
    ({"family": {"name": "lead"}, "drag": {"index": 5, "point": [-1, 0]}}, None,
     "drag.index = 5: must be in [0, 1]: lead has 2 draggable zeros and poles"),
    ({"family": {"name": "lead"}, "drag": {"index": 0, "point": [-1]}}, None,
     "drag.point = '[-1]': must be [re, im], two numbers"),
])
def test_a_refused_drag_names_what_was_dragged(srv, body, field, message):
    status, err = post(srv, "/api/family", {"controls": {}, **body})
    assert status == 400
    assert err == {"error": message, "status": 400, **({"field": field} if field else {})}


@pytest.mark.parametrize(("name", "index", "point"), [
    ("lead", 0, [-12.5, 0.0]), ("pid", 1, [-20.0, 15.0]), ("2dof", 0, [-8.0, 0.0]),
    ("2dof", 1, [-30.0, 0.0])])
def test_a_family_singularity_dragged_on_the_z_plane_is_the_s_plane_drag(srv, name, index,
                                                                          point):
    """A z-plane point stands for s = ln(z) / Ts: the same design as the s-plane drag, and
    each singularity's z is exp(s Ts); 2-DOF's feedforward zero and pole move Tm0 and To."""
    ts = parse_controls({}).ts_s
    z = cmath.exp(complex(*point) * ts)
    body = {"controls": {}, "family": {"name": name}}
    _, by_s = post(srv, "/api/family", {**body, "drag": {"index": index, "point": point}})
    status, by_z = post(srv, "/api/family", {**body, "drag": {"index": index, "plane": "z",
                                                              "point": [z.real, z.imag]}})
    assert status == 200, by_z
    assert by_z["parameters"] == pytest.approx(by_s["parameters"], rel=1e-9)
    for sg in by_z["singularities"]:
        want = cmath.exp(complex(*sg["s"]) * ts)
        assert complex(*sg["z"]) == pytest.approx(want, rel=1e-12, abs=1e-15)
    if name == "2dof":
        sg = by_z["singularities"][index]
        assert (sg["part"], sg["params"]) == ("feedforward", [("tm0_s", "to_s")[index]])
        assert by_z["parameters"][sg["params"][0]] == pytest.approx(-1.0 / point[0], rel=1e-9)
    status, err = post(srv, "/api/family", {**body, "drag": {"index": index, "plane": "z",
                                                             "point": [0, 0]}})
    assert (status, err["error"]) == (400, "drag.point = 'z = 0+0j': must be a finite point "
                                           "other than z = 0 (ln z / Ts)")
