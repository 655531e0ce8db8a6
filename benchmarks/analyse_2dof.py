"""Why the compare-designs 2DOF (P feedback Kc 1.484, C_OL with To 0.0277 s) fails robots at 5 ms.

Prints, for the 207 robots of ``verify_robustness(n_robots=200, seed=0)``:

1. which spec fails and how (the judge's detail of the first failing robots);
2. the failing share by mass and by battery voltage;
3. the hold phase of the 1.3 kg robot under the 2DOF and under P with the same Kc (error and
   command range, reversals over the last 2 s);
4. a scan of the feedback gain and the roll-off: box headroom, worst tracking RMS and robots
   failing at Ts 5 ms and at 10 ms with one sample of delay.

Usage: ``PYTHONPATH=src python benchmarks/analyse_2dof.py`` (about a minute).
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np

from ev3drive.design.certify import certify_box
from ev3drive.design.families import ProportionalDesign, TwoDOFDesign
from ev3drive.model.controllers import proportional
from ev3drive.model.params import LAB_MODEL_BOX, FeedbackSpecs, LabParams, RobotParams
from ev3drive.sim.run import simulate_batch
from ev3drive.validate.verify import _configs, verify_robustness

CONDS = (FeedbackSpecs(ts_s=0.005), FeedbackSpecs(ts_s=0.010, delay_samples=1))


def two_dof(kc: float, to_s: float) -> TwoDOFDesign:
    """The 2DOF with P feedback ``kc`` and roll-off ``to_s`` at 5 ms."""
    return TwoDOFDesign(0.005, feedback=ProportionalDesign(0.005, kc=kc), to_s=to_s)


def main() -> None:
    """Print the four parts of the module docstring."""
    lab = LabParams()
    c = two_dof(1.484, 0.0277).controller()
    r = verify_robustness("closed-loop", n_robots=200, seed=0, lab=lab, controller=c)
    fail = np.array([not all(ch.passed for ch in cs) for cs in r.checks])
    first = collections.Counter()
    for cs in r.checks:
        bad = [ch for ch in cs if not ch.passed]
        if bad:
            first[bad[0].spec] += 1
    print(f"1. {int(fail.sum())} of {len(r.variants)} robots fail; first failing spec: "
          f"{dict(first)}")
    shown = 0
    for cs, v in zip(r.checks, r.variants, strict=True):
        bad = [ch for ch in cs if not ch.passed]
        if bad and shown < 3:
            shown += 1
            print(f"   {v.label}: " + " | ".join(f"{b.spec} {b.wheel}: {b.detail[:90]}"
                                                 for b in bad[:2]))
    mass = np.array([v.values.get("mass_kg", 0.9) for v in r.variants])
    bat = np.array([v.values.get("battery_v", 7.4) for v in r.variants])
    print("2. failing by mass: " + ", ".join(
        f"[{lo:g}, {hi:g}) kg {int(fail[(mass >= lo) & (mass < hi)].sum())} of "
        f"{int(((mass >= lo) & (mass < hi)).sum())}"
        for lo, hi in ((0.7, 0.85), (0.85, 1.0), (1.0, 1.15), (1.15, 1.31))))
    print("   failing by battery: " + ", ".join(
        f"[{lo:g}, {hi:g}) V {int(fail[(bat >= lo) & (bat < hi)].sum())} of "
        f"{int(((bat >= lo) & (bat < hi)).sum())}"
        for lo, hi in ((7.0, 7.4), (7.4, 7.8), (7.8, 8.21))))
    for name, ctrl in (("2dof", c), ("P Kc 1.484", proportional(1.484))):
        tri, _ = _configs("closed-loop", ctrl, RobotParams(), lab, 0, False)
        run = simulate_batch(tri, {"mass_kg": np.array([1.3])}).run(0)
        hold = run.time_s >= run.time_s[-1] - 2.0
        e = run.ref_deg[hold, 0] - run.angle_deg[hold, 0]
        u = run.command_pct[hold, 0]
        print(f"3. {name}, 1.3 kg, last 2 s of the hold: error {e.min():+.0f}..{e.max():+.0f} "
              f"deg, command {u.min():+.0f}..{u.max():+.0f} %, reversals "
              f"{run.summary['settle_reversals_left']:.0f}")
    print("4. scan (headroom over the box, worst tracking RMS, robots failing of 207):")
    for to_s, kc in ((0.0277, 1.0), (0.0277, 1.484), (0.0277, 1.75), (0.0277, 2.0),
                     (0.035, 1.75), (0.035, 2.0), (0.045, 2.0), (0.06, 2.0)):
        d = two_dof(kc, to_s)
        cells = []
        for sp in CONDS:
            cert = certify_box(d.at_ts(sp.ts_s), LAB_MODEL_BOX, sp)
            lab_t = dataclasses.replace(lab, ts_s=sp.ts_s)
            rob = verify_robustness("closed-loop", n_robots=200, seed=0, lab=lab_t,
                                    controller=d.at_ts(sp.ts_s).controller(),
                                    delay_samples=sp.delay_samples)
            cells.append(f"{1e3 * sp.ts_s:g} ms/{sp.delay_samples}: "
                         f"{100 * cert.min_headroom:5.1f} % {cert.binding[:4]}, RMS "
                         f"{cert.worst_metric('tracking_rms_deg')[0]:.2f} deg, "
                         f"{rob.n_failed:3d} fail")
        print(f"   To {to_s:<6g} Kc {kc:<5g} " + "; ".join(cells), flush=True)


if __name__ == "__main__":
    main()
