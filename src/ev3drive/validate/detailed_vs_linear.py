"""The detailed robot next to the simplified model G(s), and the robot's path, for a controller.

:func:`compare_with_model` runs a controller on the triangle reference on both the detailed
robot and the linear sampled-data model G(s) = Km0/(s(Tm0 s+1)) (ZOH at Ts), and attributes the
difference to its causes by ablation: the detailed robot is run again with one effect removed at
a time (dead zone from friction and the PWM offset, backlash, quantisation, battery sag,
left/right spread) in one compiled batch; the share of the difference each removal takes away is
that effect's contribution. Saturation is reported from the run itself.

:func:`path_study` runs the open-loop and feedback controllers with and without the disturbance
and measures heading drift, how far the pushes move the wheels and whether they recover.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ev3drive.display import Item, PlotMixin, Summary, num, pair
from ev3drive.model.controllers import DiscreteController
from ev3drive.model.layout import PARAM_NAMES
from ev3drive.model.loop import SampledLoop
from ev3drive.model.params import LabParams, RobotParams
from ev3drive.model.presets import effects_on
from ev3drive.model.signals import triangle_wave
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import pack_params
from ev3drive.sim.results import SimResult
from ev3drive.sim.run import simulate, simulate_batch

__all__ = ["Effect", "ModelComparison", "PathStudy", "compare_with_model", "path_study",
           "linear_response"]

WHEELS = ("left", "right")
_TINY = 1e-9  # "removed" for parameters that must stay positive


def linear_response(controller: DiscreteController, km: float, tm_s: float, ts_s: float,
                    ref_deg: np.ndarray, delay_samples: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Angle (deg) and command (%) of the controller on G(s) sampled by ZOH, from rest.

    The linear loop is :class:`ev3drive.model.loop.SampledLoop` (open loop for a controller on
    the reference, feedback for one on the error).
    """
    u, theta = SampledLoop(controller, km, tm_s, ts_s, delay_samples).respond(ref_deg)
    return theta, u


@dataclass(frozen=True)
class Effect:
    """One cause of the difference between the detailed robot and G(s)."""

    name: str
    rms_without_deg: float  # RMS angle difference to G(s) with the effect removed
    share_pct: float  # share of the full difference this removal takes away
    explanation: str


@dataclass(frozen=True, eq=False, repr=False)
class ModelComparison(Summary, PlotMixin):
    """Detailed robot vs G(s) for one controller on the triangle reference.

    ``repr`` gives the RMS difference, the peaks and the largest effect; ``.plot()`` the
    difference, the commands and the effects' shares.
    """

    controller: str
    km0: float
    tm0_s: float
    detailed: SimResult
    linear_angle_deg: np.ndarray
    linear_command_pct: np.ndarray
    rms_diff_deg: tuple[float, float]
    peak_command_pct: tuple[float, float]
    linear_peak_command_pct: float
    saturation_s: tuple[float | None, float | None]
    effects: tuple[Effect, ...]

    def _summary_items(self) -> list[Item]:
        items = [Item("controller", f"{self.controller} vs G(s) with Km0 {self.km0:.4g}, Tm0 "
                                    f"{self.tm0_s:.4g} s", False),
                 Item("RMS difference", f"{pair(self.rms_diff_deg)} deg"),
                 Item("peak controller output", f"{pair(self.peak_command_pct)} % (G(s) "
                                                f"{num(self.linear_peak_command_pct)} %)")]
        if self.effects:
            top = max(self.effects, key=lambda e: e.share_pct)
            items.append(Item("largest effect", f"{top.name} {top.share_pct:.0f} %"))
        return items

    def _detail_items(self) -> list[Item]:
        return [Item(e.name, f"{e.share_pct:.0f} % of the difference; {e.explanation}")
                for e in sorted(self.effects, key=lambda e: -e.share_pct)]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary."""
        return {
            "controller": self.controller, "km0": self.km0, "tm0_s": self.tm0_s,
            "rms_diff_deg": dict(zip(WHEELS, self.rms_diff_deg, strict=True)),
            "peak_command_pct": dict(zip(WHEELS, self.peak_command_pct, strict=True)),
            "linear_peak_command_pct": self.linear_peak_command_pct,
            "saturation_s": dict(zip(WHEELS, self.saturation_s, strict=True)),
            "effects": [e.__dict__ for e in self.effects],
        }

    def text(self) -> str:
        """The computed account, one line per effect, largest first."""
        lines = [f"{self.controller}: the detailed robot differs from G(s) (Km0={self.km0:.3g}, "
                 f"Tm0={self.tm0_s:.3g} s) by {self.rms_diff_deg[0]:.1f} / "
                 f"{self.rms_diff_deg[1]:.1f} deg RMS (left / right)."]
        for e in sorted(self.effects, key=lambda e: -e.share_pct):
            lines.append(f"- {e.name}: {e.share_pct:.0f} % of it; {e.explanation}")
        rest = max(0.0, 100.0 - sum(e.share_pct for e in self.effects))
        lines.append(f"- the rest ({rest:.0f} %): one pair (Km0, Tm0) for a motor whose gain "
                     "and time constant change with the operating point (back-EMF, gear "
                     "efficiency, inductance), and the effects' interactions")
        sat = [f"{w} at {t:.2f} s" for w, t in zip(WHEELS, self.saturation_s, strict=True)
               if t is not None]
        lines.append("- saturation: " + (", ".join(sat) if sat else "none (|command| <= 100 %)"))
        return "\n".join(lines)


def _ablations(robot: RobotParams) -> list[tuple[str, dict[str, float], str]]:
    left = robot.left
    out = [
        ("dead zone (friction and PWM offset)",
         {"robot.left.coulomb_n_m": _TINY, "robot.right.coulomb_n_m": _TINY,
          "robot.body.rolling_load_n_m": 0.0, "robot.firmware.pwm_offset_pct": 0.0},
         "Coulomb friction and rolling load need a few % of command before the wheel moves; "
         "the firmware's 5 % offset partly cancels it"),
        ("backlash", {"robot.left.backlash_deg": 1e-3, "robot.right.backlash_deg": 1e-3},
         "at every reversal the motor crosses its gear play before the wheel follows"),
        ("quantisation", {"robot.sensors.quantise": 0.0, "robot.firmware.integer_command": 0.0},
         "integer-degree encoders and integer-percent commands"),
        ("battery sag", {"robot.battery.internal_resistance_ohm": 0.0},
         "the battery voltage drops under load, so a percent gives fewer volts"),
        ("left/right spread",
         {f"robot.right.{f}": getattr(left, f) for f in
          ("resistance_ohm", "ke_v_s_rad", "inertia_kg_m2", "coulomb_n_m")},
         "the two motors differ by a few %, one model cannot fit both"),
    ]
    if robot.left.static_friction_n_m > 0 or robot.right.static_friction_n_m > 0:
        # without friction means without its static part too (Ts >= Tc otherwise)
        out[0][1].update({"robot.left.static_friction_n_m": 0.0,
                          "robot.right.static_friction_n_m": 0.0})
    return out + effects_on(robot)  # the real-motor effects that are on, each off in turn


def compare_with_model(config: SimConfig, km0: float, tm0_s: float) -> ModelComparison:
    """Compare ``config`` (a triangle-reference run) on the detailed robot with G(s).

    Parameters
    ----------
    config : SimConfig
        The detailed run (mode, controllers, reference, robot).
    km0, tm0_s : float
        The simplified model the controller was designed on.
    """
    ablations = _ablations(config.robot)
    base = simulate(config)
    rows = 1 + len(ablations)
    keys = sorted({k for _, v, _ in ablations for k in v})
    p0 = pack_params(config)
    idx = {n: i for i, n in enumerate(PARAM_NAMES)}
    variations = {k: np.full(rows, p0[idx[k]]) for k in keys}
    for r, (_, change, _) in enumerate(ablations, start=1):
        for k, v in change.items():
            variations[k][r] = v
    batch = simulate_batch(config, variations)
    ctrl = config.controllers()[0]
    lin_th, lin_u = linear_response(ctrl, km0, tm0_s, config.lab.ts_s, base.ref_deg[:, 0],
                                    config.delay_samples)
    win = base.time_s >= config.error_window_start_s

    def rms(angles: np.ndarray) -> np.ndarray:
        d = angles[win] - lin_th[win, None]
        return np.sqrt(np.mean(d * d, axis=0))

    full = rms(base.angle_deg)
    total = float(np.mean(full))
    effects = []
    for r, (name, _, why) in enumerate(ablations, start=1):
        without = float(np.mean(rms(batch.angle_deg[r])))
        share = 100.0 * (total - without) / total if total > 0 else 0.0
        effects.append(Effect(name, without, max(share, 0.0), why))
    sat = tuple(None if math.isnan(base.summary[f"first_saturation_{w}_s"])
                else base.summary[f"first_saturation_{w}_s"] for w in WHEELS)
    return ModelComparison(
        config.mode, km0, tm0_s, base, lin_th, lin_u, (float(full[0]), float(full[1])),
        tuple(base.summary[f"max_abs_controller_{w}_pct"] for w in WHEELS),
        float(np.max(np.abs(lin_u))), sat, tuple(effects))


@dataclass(frozen=True, eq=False, repr=False)
class PathStudy(Summary, PlotMixin):
    """Open loop vs feedback on the same reference, without and with the disturbance.

    ``repr`` gives each run's final heading; ``.plot()`` the XY paths.
    """

    runs: dict[str, SimResult]  # keys "open-loop", "closed-loop", "...-disturbance"

    def _summary_items(self) -> list[Item]:
        return [Item(name, f"heading {r.summary['final_heading_deg']:.1f} deg")
                for name, r in self.runs.items()]

    def _detail_items(self) -> list[Item]:
        return [Item(f"{name} final position", f"x {r.summary['final_x_m']:.3f} m, y "
                                               f"{r.summary['final_y_m']:.3f} m")
                for name, r in self.runs.items()]

    def metrics(self) -> dict[str, dict[str, float | bool]]:
        """Heading drift, lateral offset, and the disturbance's lasting effect, per run."""
        out: dict[str, dict[str, float | bool]] = {}
        for name, r in self.runs.items():
            m: dict[str, float | bool] = {
                "final_heading_deg": float(r.heading_deg[-1]),
                "max_abs_heading_deg": float(np.max(np.abs(r.heading_deg))),
                "final_y_cm": float(r.y_m[-1] * 100),
                "wheel_travel_diff_pct": float(
                    100 * (np.sum(np.abs(np.diff(r.angle_deg[:, 1])))
                           / max(np.sum(np.abs(np.diff(r.angle_deg[:, 0]))), 1e-9) - 1)),
            }
            base = name.removesuffix("-disturbance")
            if name != base:
                calm = self.runs[base]
                offset = r.angle_deg[-1] - calm.angle_deg[-1]
                m["push_offset_left_deg"] = float(offset[0])
                m["push_offset_right_deg"] = float(offset[1])
                m["push_heading_change_deg"] = float(r.heading_deg[-1] - calm.heading_deg[-1])
                m["recovers"] = bool(np.all(np.abs(offset) <= 3.0))
            out[name] = m
        return out

    def text(self) -> str:
        """Why each controller drifts and whether it recovers, from the numbers."""
        m = self.metrics()
        ol, cl = m["open-loop"], m["closed-loop"]
        lines = [
            f"Open loop turns the robot by up to {ol['max_abs_heading_deg']:.1f} deg: the right "
            f"wheel travels {ol['wheel_travel_diff_pct']:+.1f} % more than the left, because the "
            "same command drives two motors whose Km differ and nothing corrects it.",
            f"Feedback turns it by at most {cl['max_abs_heading_deg']:.1f} deg (wheel travel "
            f"differs by {cl['wheel_travel_diff_pct']:+.1f} %): each wheel follows the same "
            "angle reference.",
        ]
        for k, who in (("open-loop-disturbance", "With the pushes, open loop"),
                       ("closed-loop-disturbance", "With the pushes, feedback")):
            if k in m:
                d = m[k]
                left, right = d["push_offset_left_deg"], d["push_offset_right_deg"]
                if max(abs(left), abs(right)) < 0.5:
                    lines.append(f"{who} returns each wheel to its reference (no lasting "
                                 "offset): it recovers.")
                else:
                    lines.append(
                        f"{who} leaves the wheels {left:+.0f} / {right:+.0f} deg behind and "
                        f"the heading {d['push_heading_change_deg']:+.1f} deg off: it does not "
                        "recover.")
        return "\n".join(lines)


def path_study(ol: DiscreteController, cl: DiscreteController, *, robot: RobotParams,
               lab: LabParams, periods: int = 2) -> PathStudy:
    """Run both controllers on the triangle reference with and without the disturbance."""
    n = round(periods / lab.sq_wave_freq_hz / lab.ts_s)
    ref = triangle_wave(lab.thdot_ref_deg_s, lab.sq_wave_freq_hz)
    runs = {}
    for mode, c in (("open-loop", ol), ("closed-loop", cl)):
        for dist in (False, True):
            cfg = SimConfig(mode=mode, robot=robot, lab=lab, disturbance=dist,
                            duration_s=n * lab.ts_s, reference=ref, controller_left=c,
                            controller_right=c)
            runs[mode + ("-disturbance" if dist else "")] = simulate(cfg)
    return PathStudy(runs)
