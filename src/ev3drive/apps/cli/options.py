"""Option parsing shared by every command: numbers, whole numbers, output folders, and the
options that name the same quantity in several commands.

Every numeric option goes through :func:`number` (or :func:`whole`), so ``1/6`` works wherever a
number is asked for and ``10^400``, ``1e400`` or ``nan`` is refused with exit 2 naming the option
and the value, before anything runs. A quantity that several commands take is declared here once
(:func:`battery_opt`, :func:`mass_opt`, :func:`thdot_ref_opt`, ...), so it has the same names
everywhere: the unit-suffixed long form first (``--battery-v``), then the short form and the
lab's name as aliases.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from ev3drive.apps.cli.common import parse_number
from ev3drive.errors import Ev3DriveError, ParameterError

__all__ = ["number", "number_list", "whole", "battery_opt", "mass_opt", "thdot_ref_opt",
           "allow_implausible_opt", "preset_name", "MAX_NUMBER_CHARS", "MAX_ROBOTS",
           "PresetName", "PresetOpt", "LabOpt", "MaxFileMbOpt", "MaxStepsOpt"]

#: Longer option values are refused unread: no number needs them, and they are how a fuzzer
#: reaches the evaluator's recursion limit.
MAX_NUMBER_CHARS = 100

#: Upper bound of ``--robots``: more is a slip of the keyboard, not a study (the run time grows
#: with the number of robots).
MAX_ROBOTS = 100_000


def _shown(value: Any) -> str:
    return repr(value) if isinstance(value, str) else f"{value:g}"


def number(value: Any) -> float:
    """Parse an option value into a finite float; fractions and products such as ``1/6``,
    ``2*pi`` are evaluated (:func:`ev3drive.io.paramfile.safe_eval`, nothing executed).

    Parameters
    ----------
    value : str or float
        What the user typed (or an option's default).

    Returns
    -------
    float

    Raises
    ------
    typer.BadParameter
        Not a number, too large, or not finite; typer adds the option's name.
    """
    if isinstance(value, bool):
        raise typer.BadParameter(f"{value!r} is not a number")
    if isinstance(value, int | float):
        v = float(value)
    else:
        text = str(value)
        if len(text) > MAX_NUMBER_CHARS:
            raise typer.BadParameter(f"{text[:20]!r}... is {len(text)} characters long, not a "
                                     f"number (at most {MAX_NUMBER_CHARS})")
        try:
            v = parse_number("value", text)  # type: ignore[assignment]
        except ParameterError as exc:
            raise typer.BadParameter(f"{text!r} is {exc.reason}") from None
        except (OverflowError, ArithmeticError):
            raise typer.BadParameter(f"{text!r} is too large to be a number") from None
        except RecursionError:
            raise typer.BadParameter(f"{text!r} is nested too deeply to be a number") from None
        except Ev3DriveError as exc:  # a stricter evaluator's own refusal
            raise typer.BadParameter(f"{text!r}: {exc}") from None
    if not isinstance(v, float) or not math.isfinite(v):
        raise typer.BadParameter(f"{_shown(value)} is not a finite number")
    return v


def number_list(option: str, text: str | None, what: str = "value") -> list[float] | None:
    """Parse a list of numbers separated by commas or spaces (``"1/12,1/6,1"``, ``"27.7 -54"``).

    Parameters
    ----------
    option : str
        The option, for the message (``--sweep-vm``).
    text : str or None
        What the user typed; None (option not given) gives None.
    what : str
        What one element is, for the message when there is none (``"coefficient"``).

    Returns
    -------
    list of float or None

    Raises
    ------
    ParameterError
        Naming ``option`` and the element that is not a finite number, or an empty list.
    """
    if text is None:
        return None
    from ev3drive.sim.bounds import MAX_LIST_ENTRIES

    if "," in text and any(not p.strip() for p in text.split(",")):
        # "10,,20" or "10,": an entry left out is a slip, not a list of two
        raise ParameterError(option, text, f"has an empty {what} between commas")
    parts = text.replace(",", " ").split()
    if not parts:
        raise ParameterError(option, text, f"needs at least one {what}")
    if len(parts) > MAX_LIST_ENTRIES:
        raise ParameterError(option, f"{len(parts)} entries", f"holds at most "
                             f"{MAX_LIST_ENTRIES:,} entries")
    out = []
    for part in parts:
        try:
            out.append(number(part))
        except typer.BadParameter as exc:
            raise ParameterError(option, text, exc.message) from None
    return out


#: Dask's schemes a scheduler can be reached by from another process.
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_ADDRESS = re.compile(r"(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+)"
                      r":(?P<port>[0-9]{1,5})")


def scheduler_address(value: Any) -> str:
    """Parse a Dask scheduler's address, ``[SCHEME://]HOST:PORT``, before anything runs.

    Only its form is checked here (the connection is made when the run starts): a word
    without a port, an unknown scheme or a port outside 1..65535 is refused while the command
    line is read, not after the robots have been simulated.

    Parameters
    ----------
    value : str
        What the user typed.

    Returns
    -------
    str
        The address as given.

    Raises
    ------
    typer.BadParameter
        Not of that form; typer adds the option's name.
    """
    text = str(value).strip()
    m = _ADDRESS.fullmatch(text)
    if m is None:
        raise typer.BadParameter(f"{_shown(value)} is not a scheduler address: give "
                                 "[SCHEME://]HOST:PORT, e.g. tcp://127.0.0.1:8786")
    if m["scheme"] is not None and m["scheme"] not in SCHEDULER_SCHEMES:
        raise typer.BadParameter(f"{_shown(value)}: unknown scheme {m['scheme']!r} (one of "
                                 f"{', '.join(SCHEDULER_SCHEMES)})")
    if not 1 <= int(m["port"]) <= 65535:
        raise typer.BadParameter(f"{_shown(value)}: port {int(m['port'])} is outside 1..65535")
    return text


def whole(lo: int | None = None, hi: int | None = None) -> Callable[[Any], int]:
    """Return a parser of whole numbers in ``[lo, hi]`` (either end open when None).

    ``4``, ``8/2`` and ``1e3`` are whole; ``2.5`` is not. Digits are read exactly (a 30-digit
    seed stays exact).

    Parameters
    ----------
    lo, hi : int, optional
        The accepted range.

    Returns
    -------
    callable
        ``parse(value) -> int``, raising :class:`typer.BadParameter`.
    """
    def parse(value: Any) -> int:
        text = str(value).strip()
        if text.lstrip("+-").isdigit() and len(text) <= MAX_NUMBER_CHARS:
            n = int(text)
        else:
            v = number(value)
            if not v.is_integer():
                raise typer.BadParameter(f"{_shown(value)} is not a whole number")
            n = int(v)
        if lo is not None and n < lo:
            raise typer.BadParameter(f"{_shown(value)} is below the minimum {lo}")
        if hi is not None and n > hi:
            raise typer.BadParameter(f"{_shown(value)} is above the maximum {hi}")
        return n

    return parse


def battery_opt(default_help: str) -> Any:
    """``--battery-v`` (alias ``--battery``): the battery's open-circuit voltage, V."""
    return typer.Option("--battery-v", "--battery", parser=number,
                        help="Battery open-circuit voltage, V (battery level; alias --battery). "
                             + default_help)


def mass_opt(default_help: str) -> Any:
    """``--mass-kg`` (alias ``--mass``): the robot's mass, kg."""
    return typer.Option("--mass-kg", "--mass", parser=number,
                        help="Robot mass, kg (scales yaw inertia and rolling load; alias "
                             "--mass). " + default_help)


def thdot_ref_opt(help_text: str, *legacy: str) -> Any:
    """``--thdot-ref`` (alias ``--ThDotRef``, plus the name a command used before, ``legacy``):
    the reference speed, deg/s (the triangle's slope, or the ramp's)."""
    return typer.Option("--thdot-ref", "--ThDotRef", *legacy, parser=number, help=help_text)


def allow_implausible_opt() -> Any:
    """``--allow-implausible``: accept physical values outside the plausible ranges."""
    return typer.Option("--allow-implausible", help="Accept physical values outside their "
                        "plausible ranges (for research).")


class PresetName(StrEnum):
    """The named robots of :data:`ev3drive.model.presets.PRESETS` (kept equal by a test;
    spelled out here so that ``--help`` imports no model code)."""

    lab = "lab"
    bench = "bench"


#: ``--preset`` of every command that builds a robot (simulate, verify, identify, map,
#: workshop, compare-designs, grade): the named robot the parameter file and the other
#: options modify; for ``bench`` also the population its random robots are drawn from.
PresetOpt = Annotated[PresetName | None, typer.Option(
    "--preset", help="Named robot: lab (the lab's protected model, today's default) or bench "
    "(public bench logs of free EV3 Large Motors: stiction, asymmetry, faster time constant, "
    "and +/-30 % motor speed spread in its random robots); the file's robot entries and "
    "--battery-v/--mass-kg modify it.")]


def preset_name(preset: PresetName | None) -> str | None:
    """The name ``--preset`` gave, or None when it was not given."""
    return preset.value if preset is not None else None


# --- the controller a command runs (verify, export): declared once, the same in both -----------

#: ``--kc`` of a command that runs a controller.
KcOpt = Annotated[float | None, typer.Option(
    "--kc", "--Kc", parser=number, help="Proportional gain Kc, %/deg (closed-loop). (default: "
    "the lab's chosen Kc, else the lab script's 4)")]
#: ``--num``/``--den``: any discrete controller in powers of z^-1.
NumOpt = Annotated[str | None, typer.Option(
    "--num", help="Discrete controller numerator in powers of z^-1, e.g. '27.7 -54.0 26.3' "
    "(with --den).")]
DenOpt = Annotated[str | None, typer.Option(
    "--den", help="Discrete controller denominator in powers of z^-1, den[0] != 0 (with --num).")]
#: C_OL's nominal plant and roll-off.
Km0Opt = Annotated[float | None, typer.Option(
    "--km0", "--Km0", parser=number, help="Km0 of C_OL, deg/(s %).")]
Tm0Opt = Annotated[float | None, typer.Option(
    "--tm0", "--Tm0", parser=number, help="Tm0 of C_OL, s.")]
ToOpt = Annotated[float | None, typer.Option(
    "--to", "--To", parser=number, help="To of C_OL, s.")]


#: The real log that ``calibrate`` and ``fidelity`` read (``identify --log`` takes the same file).
LogFileOpt = Annotated[Path, typer.Option(
    "--log", help="A real EV3 log (as identify --log reads it): time, command in %, encoder "
    "angle in deg.")]
#: Column names of a log without a header line.
LogColumnsOpt = Annotated[str | None, typer.Option(
    "--columns", help="Column names of a log without a header line, comma list (e.g. "
    "time_ms,command,angle).")]
#: The command of a log without a command column.
LogCommandOpt = Annotated[float | None, typer.Option(
    "--command", parser=number, help="Command of a log without a command column, % (held from "
    "the first sample).")]


#: ``--lab DIR`` of every command: the lab it reads (default: the current folder when it holds
#: a lab.toml).
LabOpt = Annotated[Path | None, typer.Option(
    "--lab", help="The lab folder (its lab.toml: the identified model, the chosen controller, "
    "the robot). (default: the current folder when it holds a lab.toml)")]


def _max_file_mb(value: float | None) -> float | None:
    """Set the size limit of the files this command reads (None: the default source)."""
    from ev3drive.io.files import MAX_FILE_MB, set_max_file_mb

    if value is not None and not 0 < value <= MAX_FILE_MB:
        raise typer.BadParameter(f"{value:g}".join("''") + f" is not a size in MB, > 0 and at "
                                 f"most {MAX_FILE_MB:.0f}")
    set_max_file_mb(value)
    return value


#: ``--max-file-mb`` of every command that reads a user file: the size limit of every file it
#: reads, MiB (default: ``EV3DRIVE_MAX_FILE_MB``, else each kind's own limit).
MaxFileMbOpt = Annotated[float | None, typer.Option(
    "--max-file-mb", parser=number, callback=_max_file_mb, help="Read files up to this size, "
    "MB, whatever their kind (a log over 256 MB, a parameter file over 1 MB). (default: "
    "environment EV3DRIVE_MAX_FILE_MB, else each kind's limit)")]


def _max_steps(value: int | None) -> int | None:
    """Set the most RK4 steps one simulation of this command runs (None: the default)."""
    from ev3drive.sim.bounds import set_max_steps

    set_max_steps(value)
    return value


#: ``--max-steps``: the most RK4 steps (samples x sub-steps) one simulation runs.
MaxStepsOpt = Annotated[int | None, typer.Option(
    "--max-steps", parser=whole(1, 10**15), callback=_max_steps, help="Most RK4 steps (samples "
    "x sub-steps) one run may take, also with --allow-implausible. (default 500000000, about "
    "a minute)")]
