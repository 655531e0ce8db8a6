"""export's on-brick timing check: verify under the brick's loop timing, and a suggestion.

The verdicts are :func:`ev3drive.validate.verify.verify`'s under
:data:`ev3drive.sim.timing.ON_BRICK_TIMING` (the workshop's check); the suggestion is checked
by running verify again at the suggested setting.
"""

from __future__ import annotations

import dataclasses

from typer.testing import CliRunner

from ev3drive.apps.cli.app import app
from ev3drive.export import build_spec
from ev3drive.export.timing_check import on_brick_check
from ev3drive.model.params import LabParams
from ev3drive.sim.timing import ON_BRICK_TIMING, Timing
from ev3drive.validate.verify import make_controller, verify_controller

runner = CliRunner()
ON_BRICK = Timing("jitter", seed=0, **ON_BRICK_TIMING)


def test_the_lab_gain_fails_on_brick_timing_and_a_longer_ts_passes() -> None:
    chk = on_brick_check(build_spec(kc=4.0))
    v = verify_controller("closed-loop",
                          controller=make_controller("closed-loop", LabParams(), kc=4.0),
                          timing=ON_BRICK)
    assert chk.passed is v.passed is False
    assert chk.failed == ("3 no saturation, left", "3 no saturation, right")
    assert chk.ts_s == 0.010  # 6 ms passes fit in 10 ms: only the gaps remain
    assert verify_controller("closed-loop", lab=dataclasses.replace(LabParams(), ts_s=0.010),
                             timing=ON_BRICK).passed
    assert "--Ts 0.01 passes at the same gain" in chk.text()


def test_export_notes_the_failed_check_on_stderr_and_still_writes(tmp_path) -> None:
    res = runner.invoke(app, ["export", "--target", "ev3dev", "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "on-brick timing check fails" in res.stderr and "--Ts 0.01" in res.stderr
    assert "on-brick" not in res.stdout
    assert (tmp_path / "o" / "control_loop.py").exists()
    quiet = runner.invoke(app, ["export", "--target", "ev3dev", "--no-timing-check", "--out",
                                str(tmp_path / "q")])
    assert quiet.exit_code == 0 and "on-brick" not in quiet.stderr


def test_a_passing_setting_gives_no_note(tmp_path) -> None:
    res = runner.invoke(app, ["export", "--target", "ev3dev", "--kc", "3", "--Ts", "0.01",
                              "--out", str(tmp_path / "o")])
    assert res.exit_code == 0 and "on-brick" not in res.stderr
    assert on_brick_check(build_spec(kc=3.0, lab=LabParams(ts_s=0.01))).passed
