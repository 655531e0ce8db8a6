"""The families' exports in the loop: 2DOF (feedforward) and PI with anti-windup.

For each design: simulate the lab's triangle run, feed the simulated angles to the generated
pybricks / ev3dev programs and to the C core, compare their commands with the run's at every
sample; then the saturating test vectors of :func:`ev3drive.export.vectors.controller_vectors`.
Prints one line per design (the README's export table quotes them).

Usage: ``PYTHONPATH=src python benchmarks/sil_families.py``
"""

from __future__ import annotations

import tempfile

import numpy as np

from ev3drive.design.families import PIDesign, ProportionalDesign, TwoDOFDesign
from ev3drive.export import build_spec, write_programs
from ev3drive.export.sil import run_c_core, run_python_program
from ev3drive.export.vectors import controller_vectors
from ev3drive.sim.config import SimConfig
from ev3drive.sim.run import simulate

CASES = {
    "2DOF": TwoDOFDesign(0.005, feedback=ProportionalDesign(0.005, kc=1.484), to_s=0.0277),
    "PI aw Kp=12": PIDesign(0.005, kp=12.0, ti_s=0.3, aw_beta=1.0),
}


def main() -> None:
    """Print the comparison for every case."""
    for name, design in CASES.items():
        spec = build_spec(family=design)
        res = simulate(SimConfig(mode="closed-loop", lab=spec.lab,
                                 controller_left=spec.controller,
                                 controller_right=spec.controller))
        d = tempfile.mkdtemp()
        line = [f"{name:12s} samples={res.time_s.size} "
                f"max|u|={np.abs(res.controller_pct).max():7.2f} "
                f"max|cmd|={np.abs(res.command_pct).max():5.1f}"]
        for t in ("pybricks", "ev3dev", "c"):
            write_programs(spec, t, f"{d}/{t}")
            if t == "c":
                cm = run_c_core(f"{d}/{t}", res.angle_deg)["command"]
            else:
                cm = run_python_program(f"{d}/{t}/control_loop.py", res.angle_deg,
                                        f"{d}/run-{t}").commands
            bad = np.flatnonzero((cm != res.command_pct).any(axis=1))
            line.append(f"{t}: " + ("equal" if bad.size == 0 else f"MISMATCH at {bad[0]}"))
        v = controller_vectors(spec)
        line.append(f"vectors: {v.u_pct.size} samples, {v.saturated_samples} saturated, "
                    f"max|u| {np.abs(v.u_pct).max():.1f}")
        print("; ".join(line))


if __name__ == "__main__":
    main()
