"""The README's tour runs as written, in an empty folder of its own, from an activated shell.

The block between ``<!-- tour`` and ``<!-- /tour -->`` is run by bash, line after line, in a
temporary folder, with the environment of a shell where the venv is activated: its ``bin`` first
on ``PATH``, ``VIRTUAL_ENV`` set, and none of the variables the Makefile used to set
(``NUMBA_CACHE_DIR``, ``EV3DRIVE_CACHE_DIR``, ``MPLBACKEND``). The commands must then use the
compiled simulator's cache that ``make demo`` fills (the same folder, asked of the Makefile).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pypdf import PdfReader

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
_MAKE_VARS = ("NUMBA_CACHE_DIR", "EV3DRIVE_CACHE_DIR", "MPLBACKEND")
_WHERE = ("from ev3drive._jitcache import cache_dir\n"
          "from ev3drive.report.math import default_cache_dir\n"
          "print(cache_dir()); print(default_cache_dir())\n")


def tour() -> str:
    """The README's marked ```sh block, as written."""
    text = README.read_text()
    m = re.search(r"<!-- tour\b[^>]*-->\n```sh\n(.*?)```\n<!-- /tour -->", text, re.S)
    assert m, "README.md has no <!-- tour --> ```sh block <!-- /tour -->"
    return m.group(1)


def _activated_env() -> dict[str, str]:
    """A shell after ``. .venv/bin/activate``: none of the Makefile's variables."""
    env = {k: v for k, v in os.environ.items() if k not in _MAKE_VARS}
    env.pop("EV3DRIVE_COMPILING", None)
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    env["VIRTUAL_ENV"] = sys.prefix
    return env


def _make_env() -> dict[str, str]:
    """The environment `make demo`'s recipe runs in, asked of the Makefile itself."""
    out = subprocess.run(["make", "-s", "-C", str(ROOT), "--eval", "_ev3drive_env: ; @env -0",
                          "_ev3drive_env"], capture_output=True, text=True, timeout=60,
                         env={k: v for k, v in _activated_env().items()
                              if k not in ("VIRTUAL_ENV",)}, check=True).stdout
    return dict(item.split("=", 1) for item in out.split("\0") if "=" in item)


def _where(env: dict[str, str]) -> list[str]:
    return subprocess.run([sys.executable, "-c", _WHERE], capture_output=True, text=True,
                          env=env, check=True, timeout=120).stdout.splitlines()


def test_the_tour_is_a_lab_from_an_empty_folder() -> None:
    lines = [ln.split("#")[0].strip() for ln in tour().splitlines()]
    cmds = [ln for ln in lines if ln]
    assert cmds[0].startswith("ev3drive lab init mylab") and cmds[1] == "cd mylab"
    # no file of the checkout is named: the tour runs anywhere
    assert not any(part in ln for ln in cmds for part in ("examples/", "out/", "../"))
    assert all(c.startswith("ev3drive ") for c in cmds[2:])


@pytest.mark.skipif(shutil.which("make") is None or shutil.which("bash") is None,
                    reason="runs the Makefile and bash")
def test_an_activated_shell_uses_the_caches_make_demo_fills() -> None:
    make = _make_env()
    assert not set(_MAKE_VARS[:2]) & set(make), "the Makefile moves a cache the shell cannot see"
    # the same Python in both: the folders follow from the environment alone
    assert _where(_activated_env()) == _where(make)


@pytest.mark.skipif(shutil.which("bash") is None, reason="runs the tour with bash")
def test_the_readme_tour_runs_as_written(tmp_path: Path) -> None:
    env = _activated_env()
    proc = subprocess.run(["bash", "-euo", "pipefail", "-c", tour()], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    lab = tmp_path / "mylab"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mylab"]  # nothing written beside it
    # the student's Kc was recorded, validated by the workshop and printed in its report
    assert "kc = 3.5" in (lab / "lab.toml").read_text()
    assert "feedback Kc = 3.5 (your choice)" in proc.stdout
    assert (lab / "report" / "report.pdf").read_bytes()[:5] == b"%PDF-"
    text = " ".join(page.extract_text() for page in PdfReader(lab / "report" / "report.pdf").pages)
    assert "A. Student" in text and "Tue-3" in text
    # the student's templates are in the lab, for the last command's rebuild
    assert (lab / "report" / "templates" / "5-conclusions.md.j2").is_file()
