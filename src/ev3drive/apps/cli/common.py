"""Option parsing shared by commands that run the simulator (simulate, verify, workshop)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ev3drive.errors import ParameterError
from ev3drive.io.paramfile import load_param_file, safe_eval
from ev3drive.model.params import LAB_ALIASES
from ev3drive.sim.config import SimConfig, mode_from_switches

__all__ = ["parse_number", "build_config", "merge"]


def parse_number(option: str, text: str | float | None) -> float | None:
    """Parse an option value that may be a fraction such as ``1/6``."""
    if text is None or isinstance(text, int | float):
        return text
    try:
        return safe_eval(str(text))
    except ValueError as exc:
        raise ParameterError(option, text, f"not a number ({exc})") from None


def merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``extra`` into a copy of ``base`` (``extra`` wins)."""
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def build_config(params: Path | None, *, mode: str | None = None,
                 switches: tuple[str | None, ...] = (None,) * 5,
                 lab: dict[str, float | None] | None = None,
                 sim: dict[str, Any] | None = None,
                 battery_v: float | None = None, mass_kg: float | None = None,
                 allow_implausible: bool = False,
                 ) -> tuple[SimConfig, tuple[str, ...]]:
    """Build a :class:`SimConfig` from a parameter file and command-line overrides.

    Options given on the command line win over the file; ``None`` means "not given".
    ``allow_implausible`` is accepted for the parameter schema's plausibility ranges (the CLI's
    ``--allow-implausible``); this version has no such ranges, so it changes nothing yet.

    Returns
    -------
    config : SimConfig
    notes : tuple of str
        Notes from reading the parameter file (skipped MATLAB lines).
    """
    data: dict[str, Any] = {}
    notes: tuple[str, ...] = ()
    if params is not None:
        pf = load_param_file(params)
        data, notes = dict(pf.data), pf.notes
        # the file may use the lab's names (Km) where the options use fields (km)
        data["lab"] = {LAB_ALIASES.get(k, k): v for k, v in data.get("lab", {}).items()}
    sw = tuple(switches)
    if any(s is not None for s in sw[:4]):
        missing = [f"--sw{i}" for i, s in enumerate(sw[:4], 1) if s is None]
        if missing:
            raise ParameterError("switches", " ".join(missing), "give all of SW1..SW4 or none")
        sw_mode, dist = mode_from_switches(*sw[:4], sw[4] or "down")
        if mode is not None and mode != sw_mode:
            raise ParameterError("--mode", mode, f"conflicts with the switches ({sw_mode})")
        mode = sw_mode
        sim = {**(sim or {}), "disturbance": dist}
    elif sw[4] is not None:
        sim = {**(sim or {}), "disturbance": mode_from_switches(
            "down", "up", "down", "up", sw[4])[1]}
    over: dict[str, Any] = {"lab": {k: v for k, v in (lab or {}).items() if v is not None},
                            "sim": {k: v for k, v in (sim or {}).items() if v is not None}}
    if mode is not None:
        over["sim"]["mode"] = mode
    robot: dict[str, Any] = {}
    if battery_v is not None:
        robot["battery"] = {"open_circuit_v": battery_v}
    data = merge(data, {**over, "robot": robot} if robot else over)
    config = SimConfig.from_dict(data)
    if mass_kg is not None:
        config = config.replace(robot=config.robot.with_mass(mass_kg))
    return config, notes
