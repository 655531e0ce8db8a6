"""The simulator's configuration from a parameter file and the options, and the option each
setting came from (messages name what the user typed)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ev3drive.errors import ParameterError

if TYPE_CHECKING:
    from ev3drive.io.paramfile import ParamFile
    from ev3drive.sim.config import SimConfig

__all__ = ["OPTION_NAMES", "build_config", "file_doubts", "merge"]


#: The command-line option of each setting, with all its spellings, for messages that name
#: what the user typed (``--tm/--Tm = -0.1: must be > 0 s``, not ``tm_s = -0.1``). The one
#: place to update when an option is renamed.
OPTION_NAMES: dict[str, str] = {
    "lab.vm_pct": "--vm/--Vm",
    "lab.sq_wave_freq_hz": "--freq/--SqWaveFreq",
    "lab.km": "--km/--Km",
    "lab.tm_s": "--tm/--Tm",
    "lab.kc": "--kc/--Kc",
    "lab.km0": "--km0/--Km0",
    "lab.tm0_s": "--tm0/--Tm0",
    "lab.to_s": "--to/--To",
    "lab.thdot_ref_deg_s": "--thdot/--ThDotRef",
    "lab.ts_s": "--ts/--Ts",
    "sim.mode": "--mode",
    "sim.disturbance": "--disturbance/--no-disturbance",
    "sim.duration_s": "--duration",
    "sim.substeps": "--substeps",
    "sim.delay_samples": "--delay",
    "robot.battery.open_circuit_v": "--battery-v",
    "robot.body.mass_kg": "--mass-kg",
    "robot.preset": "--preset",
}


def merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """Deep-merge ``extra`` into a copy of ``base`` (``extra`` wins)."""
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def _check_sw5(sim: dict[str, Any] | None, dist: bool) -> None:
    # SW5 and --[no-]disturbance say the same thing: two answers are a mistake, not a choice
    given = (sim or {}).get("disturbance")
    if given is not None and bool(given) != dist:
        raise ParameterError("--sw5", "up" if dist else "down",
                             f"conflicts with {'--disturbance' if given else '--no-disturbance'}")


def build_config(params: Path | ParamFile | None, *, mode: str | None = None,
                 switches: tuple[str | None, ...] = (None,) * 5,
                 lab: dict[str, float | None] | None = None,
                 sim: dict[str, Any] | None = None,
                 battery_v: float | None = None, mass_kg: float | None = None,
                 allow_implausible: bool = False, preset: str | None = None,
                 base: Mapping[str, Any] | None = None,
                 ) -> tuple[SimConfig, tuple[str, ...]]:
    """Build a :class:`SimConfig` from a parameter file and command-line overrides.

    Options given on the command line win over the file; ``None`` means "not given". Both go
    through the one schema (:mod:`ev3drive.io.schema`): a bad value is refused naming the file,
    line and key as written, or the option (:data:`OPTION_NAMES`).

    Parameters
    ----------
    params : Path or ParamFile, optional
        A ``.toml``, ``.json`` or ``.m`` parameter file (or one already read).
    mode, switches, lab, sim, battery_v, mass_kg
        The overrides: ``lab`` and ``sim`` keyed by field names (``tm_s``, ``duration_s``).
    allow_implausible : bool
        Accept values outside their plausible physical ranges (``--allow-implausible``); the
        hard limits still hold.
    preset : str, optional
        ``--preset``: the named robot (:mod:`ev3drive.model.presets`) that the file's robot
        entries and the options modify; it replaces the file's ``robot.preset``.
    base : mapping, optional
        Sections below the file (the lab's: its robot's parameter file, its conditions).

    Returns
    -------
    config : SimConfig
    notes : tuple of str
        Notes from reading the parameter file (skipped MATLAB lines).

    Raises
    ------
    ParameterError
        Any refused value, named as the user wrote it.
    """
    # the schema (pydantic) and the simulator's config load here, not with the module: the
    # options parser imports this module, and `design` or `--help` need neither
    from ev3drive.io.paramfile import ParamFile, load_param_file
    from ev3drive.io.schema import Origins, validate_sections
    from ev3drive.sim.config import SimConfig, mode_from_switches

    data: dict[str, Any] = dict(base or {})
    notes: tuple[str, ...] = ()
    origins = Origins()
    if params is not None:
        pf = params if isinstance(params, ParamFile) else load_param_file(
            params, allow_implausible=allow_implausible)
        data, notes, origins = merge(data, dict(pf.data)), pf.notes, pf.origins
    given: dict[str, str] = {}
    sw = tuple(switches)
    if any(s is not None for s in sw[:4]):
        missing = [f"--sw{i}" for i, s in enumerate(sw[:4], 1) if s is None]
        if missing:
            raise ParameterError("switches", " ".join(missing), "give all of SW1..SW4 or none")
        sw_mode, dist = mode_from_switches(*sw[:4], sw[4] or "down")
        if mode is not None and mode != sw_mode:
            raise ParameterError("--mode", mode, f"conflicts with the switches ({sw_mode})")
        mode = sw_mode
        _check_sw5(sim, dist)
        sim = {**(sim or {}), "disturbance": dist}
        given.update({"sim.mode": "--sw1..--sw4", "sim.disturbance": "--sw5"})
    elif sw[4] is not None:
        dist = mode_from_switches("down", "up", "down", "up", sw[4])[1]
        _check_sw5(sim, dist)
        sim = {**(sim or {}), "disturbance": dist}
        given["sim.disturbance"] = "--sw5"
    over: dict[str, Any] = {"lab": {k: v for k, v in (lab or {}).items() if v is not None},
                            "sim": {k: v for k, v in (sim or {}).items() if v is not None}}
    if mode is not None:
        over["sim"]["mode"] = mode
    if battery_v is not None:
        over["robot"] = {"battery": {"open_circuit_v": battery_v}}
    if preset is not None:
        over.setdefault("robot", {})["preset"] = preset
        given["robot.preset"] = OPTION_NAMES["robot.preset"]
    for section in ("lab", "sim"):
        for k in over[section]:
            given.setdefault(f"{section}.{k}", OPTION_NAMES.get(f"{section}.{k}", k))
    if battery_v is not None:
        given["robot.battery.open_circuit_v"] = OPTION_NAMES["robot.battery.open_circuit_v"]
    if mass_kg is not None:
        # with_mass scales the yaw inertia and rolling load too, so the mass is applied after
        # the config is built; it is checked here like every other value
        given["robot.body.mass_kg"] = OPTION_NAMES["robot.body.mass_kg"]
        validate_sections({"robot": {"body": {"mass_kg": mass_kg}}},
                          origins=Origins({"robot.body.mass_kg": given["robot.body.mass_kg"]}),
                          allow_implausible=allow_implausible)
    origins = origins.merged(Origins(given))
    config = SimConfig.from_dict(merge(data, over), allow_implausible=allow_implausible,
                                 origins=origins)
    if mass_kg is not None:
        try:
            config = config.replace(robot=config.robot.with_mass(mass_kg))
        except ParameterError as exc:
            raise origins.rename(exc) from None
    if params is not None:
        notes = (*notes, *file_doubts(pf, config))
    return config, notes


def _leaves(obj: Any, path: str = "") -> list[str]:
    if isinstance(obj, dict):
        return [leaf for k, v in obj.items() for leaf in _leaves(v, f"{path}.{k}" if path else k)]
    return [path]


def file_doubts(pf: Any, config: Any) -> list[str]:
    """Notes where a parameter file is probably not what the user meant.

    It sets nothing (or, a script of another lab, almost nothing) this run uses; it sets
    pushes that SW5 leaves off; or its controller reads a signal that is zero in this mode.

    Parameters
    ----------
    pf : ParamFile
        The file as read.
    config : SimConfig
        The run it configures.

    Returns
    -------
    list of str
        ``FILE: ...`` notes, none when the file looks like what the run needs.
    """
    name = pf.path.name
    data = dict(pf.data)
    settings = [k for k in _leaves(data) if not k.startswith(("versions", "provenance"))]
    ignored = sum(1 for n in pf.notes if "ignored" in n)
    out = []
    if not settings:
        out.append(f"{name}: sets nothing this run uses (no setting ev3drive recognises); "
                   "the run uses the defaults")
    elif len(settings) <= 2 and ignored >= 3 * len(settings):
        out.append(f"{name}: only {', '.join(settings)} recognised, {ignored} statements "
                   "ignored: is it this lab's script? Everything else is the default")
    pushes = ((data.get("robot") or {}).get("disturbance") or {}).get("pushes")
    if pushes and not config.disturbance:
        out.append(f"{name}: sets {len(pushes)} push(es) (robot.disturbance) but SW5 is off: "
                   "none is applied (give --sw5 up, or disturbance = true in [sim])")
    if config.mode == "identify":
        for wheel, c in (data.get("controllers") or {}).items():
            reads = c.get("input", "error") if isinstance(c, dict) else None
            if reads in ("reference", "error"):
                then = ("its output stays zero" if reads == "reference"
                        else "it sees only the wheel's angle")
                out.append(f"{name}: controllers.{wheel} reads the {reads}, but the reference "
                           f"is zero in identify mode: {then} (is --mode what you meant?)")
    return out
