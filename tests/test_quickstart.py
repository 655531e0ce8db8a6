"""The user guide's "Quick start in Python" runs as written, and prints what the guide shows;
``examples/Robot_model_param.m`` holds the handout's values and the loaders read it."""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ev3drive.io.paramfile import load_param_file

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "guide" / "python.md"
EXAMPLE = ROOT / "examples" / "Robot_model_param.m"


def quickstart_blocks() -> list[tuple[str, str | None]]:
    """The section's ```python blocks, each with the ```text block right after it (or None)."""
    text = GUIDE.read_text()
    start = text.index("\n## Quick start in Python\n")
    end = text.index("\n## ", start + 1)
    fences = re.findall(r"```(\w+)\n(.*?)```", text[start:end], re.S)
    out = []
    for i, (lang, body) in enumerate(fences):
        if lang == "python":
            nxt = fences[i + 1] if i + 1 < len(fences) else None
            out.append((body, nxt[1] if nxt is not None and nxt[0] == "text" else None))
    return out


def test_the_guides_quickstart_prints_what_it_shows(tmp_path, monkeypatch) -> None:
    blocks = quickstart_blocks()
    assert len(blocks) == 2 and all(expected for _, expected in blocks)
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__quickstart__"}
    for code, expected in blocks:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(code, str(GUIDE), "exec"), namespace)  # the guide's own code
        assert out.getvalue() == expected
    assert (tmp_path / "feasible_kc.png").read_bytes()[:4] == b"\x89PNG"


def test_the_example_script_holds_the_handouts_values() -> None:
    pf = load_param_file(EXAMPLE)
    # read under the field names (the schema maps the lab's names, Ts -> ts_s)
    assert pf.data == {"lab": {"ts_s": 0.005, "sq_wave_freq_hz": 1 / 6, "vm_pct": 30.0,
                               "km": 7.0, "tm_s": 0.4, "km0": 6.95, "tm0_s": 0.095,
                               "to_s": 0.02, "thdot_ref_deg_s": 210.0, "kc": 4.0}}
    # the three controller lines are recognised as computed by ev3drive, nothing else is noted
    assert [n.split(":")[1] for n in pf.notes] == ["23", "24", "25"]
    assert all("is computed by ev3drive itself" in n for n in pf.notes)


def test_the_cli_runs_the_example_script(tmp_path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "ev3drive.apps.cli", "simulate", "--params", str(EXAMPLE),
         "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in out.iterdir() if p.name != ".ev3drive") == [
        "identify.csv", "identify.params.json", "identify_angles.png", "identify_voltages.png",
        "identify_xy.png"]


@pytest.mark.parametrize("name", ["Tm", "Kc"])
def test_the_scripts_values_reach_the_run(name: str, tmp_path) -> None:
    # a changed line of the script changes the configuration (the file is not decorative)
    from ev3drive import SimConfig

    text = EXAMPLE.read_text().replace(f"\n{name} = ", f"\n{name} = 2 * ")
    f = tmp_path / "Robot_model_param.m"
    f.write_text(text)
    lab = SimConfig.lab_run(**load_param_file(f).data["lab"]).lab
    assert {"Tm": lab.tm_s, "Kc": lab.kc}[name] == {"Tm": 0.8, "Kc": 8.0}[name]
