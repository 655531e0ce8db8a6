"""Draw the user guide's figures with the commands the guide shows: ``make docs-figures``.

Each figure in ``docs/figures/`` is a command's own output (the file named in the table below),
scaled down to 760 pixels wide for the web. Run it after a change that alters a figure; the
pages say which command draws each one.

Usage, from the repository root::

    .venv/bin/python docs/make_figures.py [--out docs/figures]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The commands, run in order in a scratch folder (later ones read earlier ones' files).
COMMANDS: list[list[str]] = [
    ["simulate", "--mode", "identify", "--vm", "30", "--out", "out/simulate"],
    ["identify", "--out", "out/identify"],
    ["identify", "--sweep", "--sweep-vm", "20,30,40,50,60", "--sweep-freq", "1/12,1/6,1/3",
     "--out", "out/identify"],
    ["analyze", "open-loop", "--out", "out/analysis"],
    ["simulate", "--mode", "open-loop", "--disturbance", "--out", "out/simulate"],
    ["design", "--ranges", "out/identify/ranges.json", "--out", "out/design"],
    ["simulate", "--mode", "closed-loop", "--kc", "3.5", "--disturbance", "--out",
     "out/simulate"],
]

#: Figure in docs/figures -> the file a command above wrote.
FIGURES: dict[str, str] = {
    "identify_angles.png": "out/simulate/identify_angles.png",
    "fit.png": "out/identify/fit.png",
    "sweep.png": "out/identify/sweep.png",
    "ol_step_family.png": "out/analysis/ol_step_family.png",
    "open-loop-disturbance_xy.png": "out/simulate/open-loop-disturbance_xy.png",
    "feasible_kc.png": "out/design/feasible_kc.png",
    "root_locus.png": "out/design/root_locus.png",
    "closed-loop-disturbance_angles.png": "out/simulate/closed-loop-disturbance_angles.png",
    "closed-loop-disturbance_xy.png": "out/simulate/closed-loop-disturbance_xy.png",
}

WIDTH_PX = 760


def main(argv: list[str] | None = None) -> int:
    """Run the commands and write the scaled figures; return the exit status."""
    from PIL import Image

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for cmd in COMMANDS:
            print("ev3drive", " ".join(cmd), file=sys.stderr)
            subprocess.run([sys.executable, "-m", "ev3drive", *cmd], cwd=tmp, check=True,
                           stdout=subprocess.DEVNULL)
        for name, src in FIGURES.items():
            with Image.open(Path(tmp) / src) as im:
                im = im.convert("RGB")
                h = round(im.height * WIDTH_PX / im.width)
                small = im.resize((WIDTH_PX, h), Image.LANCZOS).quantize(colors=128)
                small.save(args.out / name, optimize=True)
            print(f"wrote {args.out / name}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
