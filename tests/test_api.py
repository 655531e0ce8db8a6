"""The curated public API: every exported name resolves, and importing stays light."""

from __future__ import annotations

import subprocess
import sys

import ev3drive


def test_every_public_name_resolves():
    missing = [n for n in ev3drive.__all__ if getattr(ev3drive, n, None) is None]
    assert not missing
    from ev3drive.validate.verify import verify_controller

    assert ev3drive.verify_controller is verify_controller


def test_import_does_not_pull_the_heavy_libraries():
    code = ("import sys, ev3drive, ev3drive.apps.cli; "
            "print(','.join(m for m in ('sympy', 'matplotlib', 'control') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
