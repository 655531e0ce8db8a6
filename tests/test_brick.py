"""``ev3drive brick`` end to end against the stand-in brick (:mod:`ev3drive.brick.standin`).

The stand-in is an SSH server on loopback whose robot is the fake brick of the exported-program
tests: the real python-ev3dev2 on an ev3dev sysfs tree, motors of gain 7 deg/(s %) and time
constant 0.1 s, on a virtual clock that the program's own sleeps advance. So the identified
model, the loop times in the log and every verdict are numbers of the virtual run, the same
on a busy machine as on an idle one; the faults (a dropped link, a reboot, a slow link) are
counted in lines the program writes, never in seconds.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ev3drive.apps.cli.app import app

pytest.importorskip("ev3dev2")
pytest.importorskip("asyncssh")

from ev3drive.brick.standin import KERNEL_RELEASE, Faults, StandinBrick  # noqa: E402
from ev3drive.lab import file_digest  # noqa: E402

runner = CliRunner()


@pytest.fixture(scope="module")
def brick(tmp_path_factory):
    with StandinBrick(tmp_path_factory.mktemp("standin")) as b:
        yield b


@pytest.fixture(autouse=True)
def _no_user_ssh(tmp_path, monkeypatch):
    # the user's SSH configuration, keys and agent are not the test's
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("SSH_AUTH_SOCK", raising=False)


def _link(brick: StandinBrick, tmp_path: Path, *, key: bool = True, accept: bool = True
          ) -> list[str]:
    args = ["--host", "robot@127.0.0.1", "--port", str(brick.port),
            "--known-hosts", str(tmp_path / "known_hosts")]
    if key:
        args += ["--identity", str(brick.client_key)]
    if accept:
        args += ["--accept-host-key", brick.fingerprint()]
    return args


def _lab(tmp_path: Path) -> Path:
    r = runner.invoke(app, ["lab", "init", str(tmp_path / "lab")])
    assert r.exit_code == 0, r.output
    return tmp_path / "lab"


def _rows(path: Path) -> list[str]:
    return [ln for ln in path.read_text().splitlines()[1:] if not ln.startswith("#")]


# --- check, host keys, log-in ----------------------------------------------------------------


def test_check_reports_the_brick_and_remembers_an_accepted_host_key(brick, tmp_path) -> None:
    r = runner.invoke(app, ["brick", "check", *_link(brick, tmp_path), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["kernel"] == KERNEL_RELEASE and doc["ev3dev"] and doc["python3"]
    assert doc["motors"] == {"B": "lego-ev3-l-motor", "C": "lego-ev3-l-motor"}
    assert doc["battery_v"] == pytest.approx(8.0, abs=1e-9)
    assert doc["host_key"] == f"ssh-ed25519 {brick.fingerprint()}" and doc["passed"]
    assert (tmp_path / "known_hosts").read_text() == brick.known_hosts_line()
    # known now: no fingerprint needed the second time
    again = runner.invoke(app, ["brick", "check", *_link(brick, tmp_path, accept=False)])
    assert again.exit_code == 0, again.output
    assert "check: PASS" in again.stdout


def test_an_unknown_host_key_is_refused_with_its_fingerprint_when_nobody_can_answer(
        brick, tmp_path) -> None:
    r = runner.invoke(app, ["brick", "check", *_link(brick, tmp_path, accept=False)])
    assert r.exit_code == 2
    fp = brick.fingerprint()
    assert r.stderr == (f"error: robot@127.0.0.1:{brick.port}: unknown host key ssh-ed25519 "
                        f"{fp}; check it on the brick (ssh-keygen -lf "
                        f"/etc/ssh/ssh_host_ed25519_key.pub) and give --accept-host-key {fp}\n")
    assert not (tmp_path / "known_hosts").exists()  # never accepted silently


def test_a_wrong_fingerprint_or_a_changed_key_is_refused(brick, tmp_path) -> None:
    wrong = "SHA256:" + "A" * 43
    r = runner.invoke(app, ["brick", "check", *_link(brick, tmp_path, accept=False),
                            "--accept-host-key", wrong])
    assert r.exit_code == 2
    assert f"--accept-host-key {wrong} is not the host key shown" in r.stderr
    import asyncssh

    other = asyncssh.generate_private_key("ssh-ed25519").export_public_key().decode()
    (tmp_path / "known_hosts").write_text(f"[127.0.0.1]:{brick.port} {other}")
    r = runner.invoke(app, ["brick", "check", *_link(brick, tmp_path)])
    assert r.exit_code == 2
    assert "the host key is not the one" in r.stderr and brick.fingerprint() in r.stderr


def test_a_wrong_password_is_exit_2_and_the_right_one_logs_in(brick, tmp_path) -> None:
    link = [*_link(brick, tmp_path, key=False), "--password-stdin"]
    r = runner.invoke(app, ["brick", "check", *link], input="not-the-password\n")
    assert r.exit_code == 2
    assert r.stderr == (f"error: robot@127.0.0.1:{brick.port}: permission denied: the password "
                        "was wrong or no key was accepted (give --identity KEY, or "
                        "--password-stdin)\n")
    ok = runner.invoke(app, ["brick", "check", *link], input=f"{brick.password}\n")
    assert ok.exit_code == 0, ok.output


def test_asked_on_a_terminal_the_user_decides(brick, tmp_path) -> None:
    from ev3drive.brick.link import (
        Credentials,
        HostKeyPolicy,
        HostKeyRefused,
        LinkOptions,
        brick_info,
        parse_target,
    )

    asked: list[str] = []

    def opts(answer: bool) -> LinkOptions:
        def ask(question: str) -> bool:
            asked.append(question)
            return answer

        return LinkOptions(parse_target("127.0.0.1", brick.port),
                           HostKeyPolicy(tmp_path / "kh", None, ask),
                           Credentials((brick.client_key,)), ssh_config=())

    with pytest.raises(HostKeyRefused, match="unknown host key"):
        brick_info(opts(False))
    assert not (tmp_path / "kh").exists()
    assert brick_info(opts(True)).kernel == KERNEL_RELEASE
    assert asked == [f"robot@127.0.0.1:{brick.port}: unknown host key ssh-ed25519 "
                     f"{brick.fingerprint()}. Trust it and add it to {tmp_path / 'kh'}?"] * 2
    assert (tmp_path / "kh").read_text() == brick.known_hosts_line()
    brick_info(opts(False))  # known now: not asked again
    assert len(asked) == 2


def test_check_fails_without_a_drive_motor(tmp_path) -> None:
    with StandinBrick(tmp_path / "one-motor", motors={"B": {}}) as b:
        r = runner.invoke(app, ["brick", "check", *_link(b, tmp_path)])
    assert r.exit_code == 1
    assert r.stdout.rstrip().endswith("check: FAIL no tacho motor on port C"), r.stdout


def test_a_program_that_aborts_on_the_brick_is_exit_1_with_its_log(tmp_path) -> None:
    lab = _lab(tmp_path)
    with StandinBrick(tmp_path / "flat", battery_v=6.2) as b:
        r = runner.invoke(app, ["brick", "run", *_link(b, tmp_path), "--lab", str(lab),
                                "--reference", "ramp", "--duration", "1"])
    assert r.exit_code == 1, r.stderr[-800:]
    assert "brick: aborted: battery 6.20 V below 6.5 V" in r.stderr
    prov = json.loads((lab / "runs" / "1" / "run.json").read_text())
    assert prov["exit_status"] == 1 and prov["log"]["rows"] == 0
    assert prov["log"]["end"].startswith("aborted: battery 6.20 V below 6.5 V")


def test_a_brick_that_does_not_answer_is_exit_1(brick, tmp_path) -> None:
    import socket

    with socket.socket() as s:  # a port nobody listens on: bound, never listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        r = runner.invoke(app, ["brick", "check", "--host", "127.0.0.1", "--port", str(port),
                                "--known-hosts", str(tmp_path / "kh")])
    assert r.exit_code == 1
    assert r.stderr.startswith(f"error: robot@127.0.0.1:{port}: not reachable (")


def test_the_brick_commands_need_a_lab(brick, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["brick", "run", *_link(brick, tmp_path)])
    assert r.exit_code == 2
    assert r.stderr == ("error: --lab = None: the brick commands keep every run in a lab: give "
                        "--lab DIR, or start one (ev3drive lab init DIR)\n")


# --- the sequence: identify, design, run, verify ---------------------------------------------


def test_identify_design_run_verify_on_the_brick(brick, tmp_path) -> None:
    lab = _lab(tmp_path)
    link = _link(brick, tmp_path)
    r = runner.invoke(app, ["brick", "identify", *link, "--lab", str(lab), "--duration", "6"])
    assert r.exit_code == 0, r.output
    run1 = lab / "runs" / "1"
    ident = json.loads((run1 / "identify" / "identify.json").read_text())
    # the stand-in's motors: 7 deg/(s %), 0.1 s (first order, encoder counts of 1 deg)
    for wheel in ("left", "right"):
        assert ident["wheels"][wheel]["km"] == pytest.approx(7.0, rel=2e-3)
        assert ident["wheels"][wheel]["tm_s"] == pytest.approx(0.1, rel=2e-2)
    model = tomllib.loads((lab / "lab.toml").read_text())["model"]
    assert model["method"] == "identify --log" and model["file"] == "runs/1/identify/identify.json"
    assert model["log_sha256"] == hashlib.sha256((run1 / "ident.csv").read_bytes()).hexdigest()
    prov = json.loads((run1 / "run.json").read_text())
    assert prov["what"] == "identify" and prov["log"]["complete"]
    assert prov["log"]["sha256"] == file_digest(run1 / "ident.csv")
    assert prov["program"]["sha256"] == file_digest(run1 / "program" / "ident_test.py")
    assert prov["brick"]["kernel"] == KERNEL_RELEASE and prov["log"]["rows"] == 1201

    # the design's own figures are test_design's; the brick's path needs its saved gain
    r = runner.invoke(app, ["design", "--lab", str(lab), "--save", "--no-figures"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["brick", "run", *link, "--lab", str(lab), "--reference",
                            "triangle-hold", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["run"] == 2 and doc["exit_status"] == 0 and doc["end"].startswith("completed")
    # the loop times measured on the brick's (virtual) clock: every period is Ts
    assert doc["timing"]["skipped"] == 0
    assert doc["timing"]["median_ms"] == pytest.approx(5.0, abs=1e-6)
    run2 = lab / "runs" / "2"
    kc = tomllib.loads((lab / "lab.toml").read_text())["controller"]["kc"]
    manifest = json.loads((run2 / "export.json").read_text())
    assert manifest == json.loads((run2 / "program" / "export.json").read_text())
    assert f"{kc}" in (run2 / "program" / "control_loop.py").read_text()

    r = runner.invoke(app, ["brick", "verify", "--lab", str(lab), "--json"])
    assert r.exit_code == 0, r.output
    verdict = json.loads(r.stdout)
    assert verdict["passed"] and verdict["outcome"] == "completed"
    assert {c["spec"] for c in verdict["checks"]} == {"stable", "ramp_error", "no_saturation"}
    sim = {(c["spec"], c["wheel"]): c for c in verdict["simulation"]["checks"]}
    assert len(sim) == 6  # the simulated run beside, spec by spec
    for c in verdict["checks"]:
        if c["spec"] == "ramp_error":  # a first-order motor of the identified model and the
            # detailed robot follow the ramp alike: within a degree of each other
            assert abs(c["measured"] - sim[(c["spec"], c["wheel"])]["measured"]) < 1.0
    assert (run2 / "verify" / "verify_log.json").is_file()
    assert (run2 / "beside.png").stat().st_size > 10_000


# --- faults ----------------------------------------------------------------------------------


def _short_run(brick, tmp_path, lab: Path, faults: Faults) -> object:
    brick.faults = faults
    try:
        return runner.invoke(app, ["brick", "run", *_link(brick, tmp_path), "--lab", str(lab),
                                   "--reference", "ramp", "--duration", "1"])
    finally:
        brick.faults = Faults()


def test_a_slow_link_brings_back_the_same_log(brick, tmp_path) -> None:
    lab = _lab(tmp_path)
    fast = _short_run(brick, tmp_path, lab, Faults())
    slow = _short_run(brick, tmp_path, lab, Faults(chunk_bytes=7))
    assert fast.exit_code == 0 and slow.exit_code == 0, slow.output
    a = (lab / "runs" / "1" / "control.csv").read_text()
    b = (lab / "runs" / "2" / "control.csv").read_text()
    assert len(_rows(lab / "runs" / "1" / "control.csv")) == 201
    assert a == b  # the link's speed is not in the loop: the brick's clock is


def test_a_dropped_link_keeps_the_partial_log_and_the_motors_stop(brick, tmp_path) -> None:
    lab = _lab(tmp_path)
    full = _short_run(brick, tmp_path, lab, Faults())
    assert full.exit_code == 0, full.output
    r = _short_run(brick, tmp_path, lab, Faults(drop_after_lines=80))
    assert r.exit_code == 1
    partial = lab / "runs" / "2" / "control.partial.csv"
    rows = _rows(partial)
    err = r.stderr.splitlines()[-1]  # after export's notes and the brick's words
    assert err.startswith(f"error: robot@127.0.0.1:{brick.port}: the link was lost during the "
                          "run (")
    assert ("it answered again, same boot: the link dropped, and the program got SIGHUP; the "
            f"{len(rows)} rows that arrived are in {partial}") in err
    assert 0 < len(rows) <= 79  # the header and at most 79 rows came before the cut
    assert rows == _rows(lab / "runs" / "1" / "control.csv")[:len(rows)]
    assert not (lab / "runs" / "2" / "control.csv").exists()
    prov = json.loads((lab / "runs" / "2" / "run.json").read_text())
    assert prov["log"]["file"] == "control.partial.csv" and not prov["log"]["complete"]
    assert "the link was lost" in prov["failure"]
    # on the brick the program got SIGHUP: it stopped the motors and said so in its log
    # (the client saw the link go before the brick's side reaped the program: wait for it)
    ended = brick.wait_for_run(-1)
    rec = json.loads(Path(ended["record"]).read_text())
    assert {p: m["command"] for p, m in rec["motors"].items()} == {"B": "stop", "C": "stop"}
    assert ended["exit_status"] == 143 and ended["fault"] == "drop"
    # verify takes the partial log when asked, and says what it cannot judge from it
    v = runner.invoke(app, ["brick", "verify", "--lab", str(lab), "--run", "2", "--json",
                            "--no-figures"])
    assert v.exit_code == 2
    assert "judging the partial log" in v.stderr
    assert v.stderr.rstrip().endswith("(the run stops at 0.39 s of 1 s)"), v.stderr


def test_a_brick_that_reboots_mid_run_is_named(brick, tmp_path) -> None:
    lab = _lab(tmp_path)
    boots = brick.boots
    r = _short_run(brick, tmp_path, lab, Faults(reboot_after_lines=60))
    assert r.exit_code == 1
    assert brick.boots == boots + 1
    partial = lab / "runs" / "1" / "control.partial.csv"
    assert "it answered again with a new boot id: it rebooted (power, or a crash) during the run"\
        in r.stderr and str(partial) in r.stderr
    rows = _rows(partial)
    assert 0 < len(rows) <= 59
    assert np.all(np.diff([int(ln.split(",")[0]) for ln in rows]) == 1)


def test_the_lab_report_carries_the_verified_brick_run(brick, finished_workshop, tmp_path
                                                       ) -> None:
    import shutil

    from pypdf import PdfReader

    import ev3drive
    from ev3drive.lab.runs import latest_verified_run

    lab = tmp_path / "lab"
    shutil.copytree(finished_workshop, lab, ignore=shutil.ignore_patterns(".lab.lock"))
    assert latest_verified_run(lab) is None
    r = runner.invoke(app, ["brick", "run", *_link(brick, tmp_path), "--lab", str(lab),
                            "--reference", "ramp", "--duration", "6"])
    assert r.exit_code == 0, r.output
    assert latest_verified_run(lab) is None  # run, not yet verified: not in the report
    r = runner.invoke(app, ["brick", "verify", "--lab", str(lab), "--json"])
    assert r.stdout, r.output
    verdict = json.loads(r.stdout)
    assert r.exit_code == (0 if verdict["passed"] else 1), r.output
    entry = latest_verified_run(lab)
    assert entry is not None
    assert (entry["run"], entry["folder"], entry["figure"]) == (1, "runs/1",
                                                                "runs/1/beside-report.png")
    assert (lab / "runs/1/beside.png").is_file()  # the full-size figure stays beside it
    assert entry["passed"] == verdict["passed"]
    assert [c["measured"] for c in entry["checks"]] == [c["measured"] for c in verdict["checks"]]
    run = json.loads((lab / "runs" / "1" / "run.json").read_text())
    prov = entry["provenance"]
    assert prov["log_sha256"] == run["log"]["sha256"] == file_digest(lab / "runs/1/control.csv")
    assert prov["log_intact"] and prov["kernel"] == KERNEL_RELEASE
    assert prov["target"] == f"robot@127.0.0.1:{brick.port}"
    rep = ev3drive.build_lab_report(lab)
    # the real run keeps the reference report within the handout's six pages
    assert rep.pages == len(PdfReader(rep.pdf).pages) <= 6
    assert rep.warnings == ()
    text = " ".join(" ".join(p.extract_text() for p in PdfReader(rep.pdf).pages).split())
    assert (f"On the brick. Run 1 of the lab ran the controller on robot@127.0.0.1:{brick.port} "
            f"({run['log']['rows']} samples, ramp ") in text
    assert f", {KERNEL_RELEASE}): it passes every specification it judges (" in text
    assert f"Kept in runs/1, log {run['log']['sha256']}, verified by ev3drive" in text
    assert "Not judged by this log: no saturation, stability." in text
    fig = re.search(r"and its simulation passes \(Figure (\d+)\)", text)
    assert fig is not None, text
    assert (f"Figure {fig.group(1)}: The controller on the brick (solid) and simulated "
            "(dashed): ramp error, loop times.") in text
    assert 'id="ref-fig_brick"' in rep.html.read_text()
    # a section IV of the student's own (written before the run existed) still gets the run,
    # at its end, and keeps every word the student wrote
    tpl = lab / "report/templates/4-testing.md.j2"
    tpl.write_text("# Implementation and testing\n\nOur own words on the tests.\n")
    rep = ev3drive.build_lab_report(lab)
    text = " ".join(" ".join(p.extract_text() for p in PdfReader(rep.pdf).pages).split())
    assert ("Implementation and testing Our own words on the tests. On the brick. Run 1 of the "
            "lab ran the controller on") in text
    assert 'id="ref-fig_brick"' in rep.html.read_text()
