"""The studio in a lab: its controls start from what the lab holds, and Save records the design.

``ev3drive studio --lab DIR`` (or in a folder holding ``lab.toml``) asks the one resolution
(:func:`ev3drive.lab.resolve`) once, at start: the page's starting values (``/api/schema``'s
``defaults``) are the lab's identified model (G(s) at its nominal Km0, Tm0, and its box for the
feasible-Kc interval), its chosen Kc and C_OL, its conditions and its robot's battery and mass;
``/api/schema``'s ``lab`` says which model that is and where each value came from, the lines
``ev3drive lab show`` prints. ``/api/save`` then also records the design of the page's mode
in the lab (:func:`ev3drive.lab.state.record_choice`): the gain Kc in closed loop, C_OL's
Km0, Tm0 and To in open loop, on the lab's model, and the page's margin targets (``[targets]``;
none set: the table goes); nothing else in the lab changes. A lab's saved targets are the
page's starting targets (``/api/schema``'s ``lab.targets``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ev3drive.apps.studio.controls import Controls, parse_controls
from ev3drive.errors import ParameterError
from ev3drive.lab import LabState, Resolution, resolve
from ev3drive.lab.state import TARGET_KEYS

__all__ = ["StudioLab", "studio_lab", "lab_schema", "lab_save"]


@dataclass(frozen=True)
class StudioLab:
    """The lab a studio serves: its resolution and the page's starting controls.

    Attributes
    ----------
    state : LabState
        The lab.
    resolution : Resolution
        What the lab resolves to (model, controllers, conditions, robot, with sources).
    controls : Controls
        The page's starting values.
    notes : tuple of str
        What the studio cannot show of the lab (a family design, a calibrated motor).
    targets : dict
        The margin targets saved in the lab (``gain_margin_db``, ``phase_margin_deg``: a
        number, or ``None`` when not set), checked as the page's are.
    """

    state: LabState
    resolution: Resolution
    controls: Controls
    notes: tuple[str, ...] = ()
    targets: dict[str, float | None] = field(
        default_factory=lambda: dict.fromkeys(TARGET_KEYS))

    def lines(self) -> list[str]:
        """Which model and controllers the studio shows, each with its source."""
        r = self.resolution
        return [f"lab: {self.state.root}", *r.lines(controllers="both", robot=True),
                *(f"note: {n}" for n in self.notes)]


def studio_lab(state: LabState) -> StudioLab:
    """The studio's view of lab ``state``: its controls, checked as the page's are.

    Raises
    ------
    ParameterError
        A value of the lab the studio's controls refuse, naming the lab and the control.
    """
    r = resolve(lab=state, config={})
    m, ol, fb = r.model.value, r.open_loop.value, r.feedback.value
    cond = r.conditions.value
    robot = r.config.robot  # type: ignore[union-attr]
    values: dict[str, Any] = {
        "km": m.km0, "tm_s": m.tm0_s, "km_min": m.km_min, "km_max": m.km_max,
        "tm_min_s": m.tm_min_s, "tm_max_s": m.tm_max_s, "ts_s": cond["ts_s"],
        "thdot_ref_deg_s": cond["thdot_ref_deg_s"], "sq_wave_freq_hz": cond["sq_wave_freq_hz"],
        "vm_pct": cond["vm_pct"], "battery_v": robot.battery.open_circuit_v,
        "mass_kg": robot.body.mass_kg}
    notes = []
    if ol.form == "col":
        values |= {"km0": ol.km0, "tm0_s": ol.tm0_s, "to_s": ol.to_s}
    if fb is not None and fb.form == "p":
        values["kc"] = fb.kc
    elif fb is not None:
        notes.append(f"the lab's feedback is a {fb.describe()}: the studio shows a gain Kc "
                     f"(the studio's {Controls().kc:g}); load the design in the family panel")
    if r.robot.level == "lab" and r.robot.value.startswith(("from ", "calibrated")):
        notes.append(f"the studio simulates the built-in robot at the lab's battery and mass, "
                     f"not all of the robot {r.robot.value}")
    try:
        controls = parse_controls(values)
    except ParameterError as exc:
        raise ParameterError(f"{state.file}: {exc.name}", exc.value,
                             f"{exc.reason} (a studio control)") from None
    from pydantic import ValidationError

    from ev3drive.apps.studio.schemas import MarginTargets

    saved = {k: v for k, v in state.table("targets").items() if k in TARGET_KEYS}
    try:
        targets = MarginTargets.model_validate(saved).model_dump()
    except ValidationError as exc:
        cause = (exc.errors(include_url=False)[0].get("ctx") or {}).get("error")
        if not isinstance(cause, ParameterError):  # pragma: no cover - the validator raises it
            raise
        raise ParameterError(f"{state.file}: {cause.name}", cause.value, cause.reason) from None
    return StudioLab(state, r, controls, tuple(notes), targets)


def lab_schema(schema: dict[str, Any], lab: StudioLab) -> dict[str, Any]:
    """``/api/schema`` in a lab: the lab's controls as the defaults, and which model they
    are (``lab``: its folder, the resolution's lines and sources, the notes)."""
    return {**schema, "defaults": lab.controls.to_dict(),
            "lab": {"root": str(lab.state.root), "lines": lab.lines(),
                    "sources": lab.resolution.to_dict(), "notes": list(lab.notes),
                    "targets": dict(lab.targets)}}


def lab_save(save: Callable[[Any], dict[str, Any]], controls_of: Callable[[Any], Controls],
             lab: StudioLab) -> Callable[[Any], dict[str, Any]]:
    """``/api/save`` in a lab: the file as before, and the design of the page's mode recorded
    in ``lab.toml`` (``lab`` in the answer says what was recorded; the identification mode has
    no design to record)."""
    from ev3drive.lab.state import load_lab, record_choice
    from ev3drive.model.params import LAB_MODEL_BOX

    def job(body: Any) -> dict[str, Any]:
        answer = save(body)
        c = controls_of(body)
        targets = body.targets.model_dump() if body.targets is not None else None
        if c.mode == "open-loop":
            choice = {"open_loop": {"km0": c.km0, "tm0_s": c.tm0_s, "to_s": c.to_s}}
            what = f"C_OL Km0 = {c.km0:.4g}, Tm0 = {c.tm0_s:.4g} s, To = {c.to_s:.4g} s"
        elif c.mode == "closed-loop":
            choice = {"controller": {"kc": c.kc}}
            what = f"Kc = {c.kc:.4g}"
        else:
            return {**answer, "lab": {"file": str(lab.state.file), "saved": None}}
        # on the model the lab holds now (identify may have run since the studio started)
        model = load_lab(lab.state.root).model or LAB_MODEL_BOX
        record_choice(lab.state.root, choice, set_by="studio save", model=model, targets=targets)
        for k, words in (("gain_margin_db", "gain margin at least {:.4g} dB"),
                         ("phase_margin_deg", "phase margin at least {:.4g} deg")):
            if targets is not None and targets[k] is not None:
                what += ", " + words.format(targets[k])
        return {**answer, "lab": {"file": str(lab.state.file), "saved": what}}

    return job
