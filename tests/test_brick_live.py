"""Live tuning against the stand-in brick, on its virtual clock (:mod:`ev3drive.brick.live`).

The stand-in is ``paced``: the program's clock moves one sleep per line the host sends (one
heartbeat per row it received), so the brick never runs ahead of what the host has answered
and a change the host sends after row N is in the brick's input before its clock passes the
samples that follow. Every assertion is a sample index or a time of the brick's clock, never a
wall time. The rows are checked against the controller's own arithmetic: the proportional
controller's output is ``Kc (ref - angle)``, so the row where the gain changes is in the log.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("ev3dev2")
pytest.importorskip("asyncssh")

from ev3drive.brick.link import Credentials, HostKeyPolicy, LinkOptions, Target  # noqa: E402
from ev3drive.brick.live import LiveSession, check_change, live_change  # noqa: E402
from ev3drive.brick.standin import Faults, StandinBrick  # noqa: E402
from ev3drive.errors import ParameterError  # noqa: E402
from ev3drive.export.python_targets import ev3dev_live_program  # noqa: E402
from ev3drive.export.spec import build_spec  # noqa: E402

TS = 0.01
KC_RANGE = (0.5, 2.0)
TIMEOUT_S = 0.25


@pytest.fixture(autouse=True)
def _no_user_ssh(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("SSH_AUTH_SOCK", raising=False)


def _program(tmp_path: Path, duration_s: float = 2.0) -> Path:
    from ev3drive.model.params import LabParams

    spec = build_spec(kc=1.0, lab=LabParams(ts_s=TS), duration_s=duration_s,
                      start_delay_s=0.0, min_battery_v=0.0)
    p = tmp_path / "live_loop.py"
    p.write_text(ev3dev_live_program(spec, KC_RANGE, TIMEOUT_S))
    return p


def _session(brick: StandinBrick, tmp_path: Path, program: Path) -> LiveSession:
    opts = LinkOptions(Target("robot", "127.0.0.1", brick.port),
                       HostKeyPolicy(tmp_path / "known_hosts", accept=brick.fingerprint()),
                       Credentials((brick.client_key,)), ssh_config=())
    return LiveSession(opts, program, tmp_path / "live.csv", remote_dir="/home/robot/live",
                       kc_range=KC_RANGE).start()


def _log(path: Path) -> tuple[list[dict[str, float]], str]:
    """The rows of a live log as dicts, and its end line."""
    lines = path.read_text().splitlines()
    cols = lines[0].split(",")
    rows = [dict(zip(cols, map(float, ln.split(",")), strict=True)) for ln in lines[1:]
            if ln[:1].isdigit()]  # not the warnings on the brick-side copy
    return rows, next(ln for ln in lines if ln.startswith("# end: "))


def _kc_of(row: dict[str, float]) -> float | None:
    """The gain a row of the proportional loop was computed with (None: zero error)."""
    e = row["ref_left_deg"] - row["angle_left_deg"]
    return None if e == 0 else row["controller_left_pct"] / e


def _gains(rows: list[dict[str, float]]) -> dict[int, float]:
    return {int(r["sample"]): round(k, 12) for r in rows if (k := _kc_of(r)) is not None}


def test_a_gain_change_lands_at_the_next_sample_boundary(tmp_path) -> None:
    with StandinBrick(tmp_path / "brick", paced=True) as brick:
        s = _session(brick, tmp_path, _program(tmp_path))
        assert s.wait_rows(20) >= 20
        first = s.wait_ack(s.request(*live_change(kc=1.5)))
        # refused on the host: nothing is sent
        with pytest.raises(ParameterError) as exc:
            s.request(*live_change(kc=3.0))
        assert str(exc.value) == ("kc = 3.0: is outside the certified range 0.5 to 2 %/deg: "
                                  "give override to run it anyway")
        # refused on the brick too (a host that did not check): the last good values stay
        from ev3drive.brick.live import set_line
        from ev3drive.model.controllers import proportional

        s.send_raw(set_line(99, proportional(3.0), 3.0))
        refused = s.wait_ack(99)
        over = s.wait_ack(s.request(*live_change(kc=2.5), override=True))
        assert over is not None
        s.wait_rows(over.sample + 5)
        s.stop()
        st = s.wait()
        run = brick.wait_for_run()
    assert first is not None and first.applied and refused is not None and not refused.applied
    # the brick read each change at the first sample boundary after it arrived: `after` is
    # the last row the host had answered when the line was written, and the brick (paced by
    # those answers) cannot sleep past sample after + 1 before the line is in its input
    for ack in (first, over):
        assert ack.after + 1 <= ack.sample <= ack.after + 2, ack
    assert "outside the certified range 0.5 to 2.0" in refused.text
    rows, end = _log(tmp_path / "live.csv")
    gains = _gains(rows)
    # every sample before the change ran on the old gain, every one from it on the new one
    assert {g for k, g in gains.items() if k < first.sample} == {1.0}
    assert {g for k, g in gains.items() if first.sample <= k < over.sample} == {1.5}
    assert {g for k, g in gains.items() if k >= over.sample} == {2.5}
    # the stop button: the run ends at a sample boundary, the motors stopped
    assert st.status == "ended" and st.exit_status == 1, st
    assert end.startswith("# end: aborted: stopped from the host at sample ")
    stopped_at = int(end.rsplit(" ", 1)[1])
    assert rows[-1]["sample"] == stopped_at - 1
    rec = json.loads(Path(run["record"]).read_text())
    assert all(m["command"] == "stop" and m["duty"] == 0 for m in rec["motors"].values())
    # `brick verify` of this run: two controllers ran after the first, so it is refused,
    # naming the samples each took over at (never judged as if one gain ran)
    from ev3drive.brick.runs import refuse_live_verdict, write_run

    d = tmp_path / "runs" / "4"
    d.mkdir(parents=True)
    (d / "live_loop.py").write_text("")
    (d / "live.csv").write_bytes((tmp_path / "live.csv").read_bytes())
    write_run(d, index=4, what="live", brick={}, program=d / "live_loop.py",
              log=d / "live.csv", rows=st.rows, end=st.end, exit_status=st.exit_status,
              said=list(st.said), resolution=None)
    with pytest.raises(ParameterError) as exc:
        refuse_live_verdict(d)
    assert str(exc.value) == (
        f"--run = 4: is a live run whose controller changed 2 times (from sample "
        f"{first.sample} Kc 1.5; from sample {over.sample} Kc 2.5): a verdict judges one "
        "controller on the reference from rest, and no segment after a change is that run. "
        "Run the gain you settled on with `ev3drive brick run` and verify that run")


def test_a_silent_link_keeps_the_last_good_gain_then_stops_after_the_timeout(tmp_path
                                                                              ) -> None:
    with StandinBrick(tmp_path / "brick", paced=True,
                      faults=Faults(silent_drop_after_lines=40)) as brick:
        s = _session(brick, tmp_path, _program(tmp_path))
        s.wait_rows(10)
        ack = s.wait_ack(s.request(*live_change(kc=1.5)))
        st = s.wait()
        run = brick.wait_for_run()
    assert ack is not None and ack.applied
    assert st.status == "lost" and st.rows <= 40, st
    assert run["fault"] == "silent"
    # what the brick wrote, kept brick-side: it ran on after the link went, on the last good
    # gain, and stopped itself once the host had been silent for the timeout
    rows, end = _log(Path(run["work"]) / "_stderr.txt")
    assert len(rows) > st.rows + 10
    assert {g for k, g in _gains(rows).items() if k >= ack.sample} == {1.5}
    head = "# end: aborted: link lost: nothing from the host since t = "
    assert end.startswith(head)
    heard = float(end[len(head):].split(" ", 1)[0])
    at = int(end.rsplit(" ", 1)[1])
    # the first sample boundary past the timeout, on the brick's (virtual) clock
    assert at * TS - heard > TIMEOUT_S >= (at - 1) * TS - heard - 1e-9
    rec = json.loads(Path(run["record"]).read_text())
    stops = [t for t, _port, what, v in rec["log"] if what == "command" and v == "stop"]
    assert TIMEOUT_S < min(stops) - heard <= TIMEOUT_S + 2 * TS
    assert all(m["command"] == "stop" and m["duty"] == 0 for m in rec["motors"].values())


def test_a_brick_key_stops_the_run(tmp_path) -> None:
    with StandinBrick(tmp_path / "brick", paced=True,
                      events=[{"t": 0.305, "kind": "key"}]) as brick:
        st = _session(brick, tmp_path, _program(tmp_path)).wait()
        run = brick.wait_for_run()
    assert st.end == "aborted: stopped by a brick key at sample 31", st
    assert any("brick keys stop the run" in w for w in st.said)
    rec = json.loads(Path(run["record"]).read_text())
    assert all(m["command"] == "stop" and m["duty"] == 0 for m in rec["motors"].values())


def test_what_a_live_change_is_and_what_is_refused(tmp_path) -> None:
    from ev3drive.brick.live import set_line
    from ev3drive.model.controllers import proportional

    ctrl, kc = live_change(kc=1.25)
    assert kc == 1.25 and ctrl.num == (1.25,) and ctrl.den == (1.0,)
    assert set_line(3, ctrl, kc) == "set 3 kc=0x1.4000000000000p+0 num=0x1.4000000000000p+0 " \
        "den=0x1.0000000000000p+0\n"
    assert set_line(4, proportional(9.0), 9.0, True).endswith(" override\n")
    check_change(9.0, KC_RANGE, True)  # beyond the range with the override: allowed
    for bad, why in ((float("nan"), "must be a finite gain > 0"), (-1.0, "must be a finite "
                     "gain > 0"), (0.25, "is outside the certified range 0.5 to 2 %/deg: give "
                     "override to run it anyway")):
        with pytest.raises(ParameterError) as exc:
            check_change(bad, KC_RANGE, False)
        assert str(exc.value) == f"kc = {bad!r}: {why}"
    with pytest.raises(ParameterError, match="give either Kc or a family design"):
        live_change()
    spec = build_spec(controller="open-loop", duration_s=1.0)
    with pytest.raises(ParameterError, match="live tuning changes a feedback controller"):
        ev3dev_live_program(spec, KC_RANGE, 1.0)
    with pytest.raises(ParameterError, match="must be a finite range of positive gains"):
        ev3dev_live_program(build_spec(kc=1.0), (2.0, 1.0), 1.0)


def test_a_family_change_brings_its_coefficients_and_the_histories_grow(tmp_path) -> None:
    """From Kc to a PI (two taps where the gain had one): from the sample the brick applied it
    at, every output is the PI's difference equation on the logged errors, bit for bit."""
    from ev3drive.design.families import PIDesign

    pi = PIDesign(TS, kp=1.5, ti_s=0.5, aw_beta=0.0)
    ctrl, kc = live_change(family=pi)
    assert kc == 1.5 and len(ctrl.num) == 2 and len(ctrl.den) == 2
    with StandinBrick(tmp_path / "brick", paced=True) as brick:
        s = _session(brick, tmp_path, _program(tmp_path, duration_s=0.6))
        s.wait_rows(15)
        ack = s.wait_ack(s.request(ctrl, kc))
        st = s.wait()
    assert ack is not None and ack.applied and st.status == "ended", (ack, st)
    assert ack.after + 1 <= ack.sample <= ack.after + 2
    rows, end = _log(tmp_path / "live.csv")
    assert end.startswith("# end: completed")
    (n0, n1), (d0, d1) = ctrl.num, ctrl.den
    by = {int(r["sample"]): r for r in rows}
    checked = 0
    for k in range(ack.sample, int(rows[-1]["sample"]) + 1):
        r, q = by[k], by[k - 1]
        acc = 0.0
        acc += n0 * (r["ref_left_deg"] - r["angle_left_deg"])
        acc += n1 * (q["ref_left_deg"] - q["angle_left_deg"])
        acc -= d1 * q["controller_left_pct"]
        assert acc / d0 == r["controller_left_pct"], k
        checked += 1
    assert checked > 20
    assert _kc_of(by[ack.sample - 1]) == 1.0


def test_a_line_longer_than_the_brick_keeps_is_dropped_and_the_next_change_lands(tmp_path
                                                                                 ) -> None:
    """The brick's input buffer is bounded: a line over LIVE_MAX_LINE bytes (12 kB here, read
    4 kB at a time) is refused once and skipped to its end; the change after it applies."""
    from ev3drive.export.python_targets import LIVE_MAX_LINE

    with StandinBrick(tmp_path / "brick", paced=True) as brick:
        s = _session(brick, tmp_path, _program(tmp_path, duration_s=0.6))
        s.wait_rows(5)
        s.send_raw("set 7 " + "kc=0x1p+0 " * (3 * LIVE_MAX_LINE // 10))
        ack = s.wait_ack(s.request(*live_change(kc=1.5)))
        st = s.wait()
    assert ack is not None and ack.applied and st.status == "ended", (ack, st)
    assert [w for w in st.said if "refused a line" in w] == [
        f"live: refused a line of more than {LIVE_MAX_LINE} bytes; dropped up to its end"]
    assert [a.seq for a in st.acks] == [ack.seq]
