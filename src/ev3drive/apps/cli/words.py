"""The user's words in a refusal: which option of the command gives an internal field.

The library validates its inputs where they are used and names them by their field
(``vm_pct``, ``tm0_s``, ``sq_wave_freq_hz``); a user typed an option (``--sweep-vm``,
``--tm0``, ``--freq``). :func:`in_users_words` is the one mapping from the first to the
second: every :class:`~ev3drive.errors.ParameterError` that leaves a command with a bare field
name is renamed, before it is printed, to the option of *that* command that sets the field,
showing what the user typed. File entries are named by their readers (``p.toml:3: lab.Km``)
and options already named by the command are left as they are.

How a field finds its option, in order: an explicit alias (:data:`FIELD_ALIASES`, for the
fields whose option has another name), the field itself, the field without its unit suffix
(``tm0_s`` -> ``--tm0``), and the same with a prefix (``vm_pct`` -> ``--sweep-vm`` in
``identify --sweep``). Among the options that match, the one the user gave wins.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

from ev3drive.errors import ParameterError

__all__ = ["FIELD_ALIASES", "REASON_SYMBOLS", "UNIT_SUFFIXES", "in_users_words", "option_for_field"]

#: Fields whose option is not the field's own name (parameter names of the commands).
FIELD_ALIASES: dict[str, tuple[str, ...]] = {
    "speed_deg_s": ("thdot",), "thdot_ref_deg_s": ("thdot",),
    "sq_wave_freq_hz": ("freq",), "freq_hz": ("freq", "sweep_freq"),
    "vm_pct": ("vm", "sweep_vm"), "battery_v": ("battery_v", "sweep_battery"),
    "open_circuit_v": ("battery_v",), "mass_kg": ("mass_kg", "sweep_mass"),
    "delay_samples": ("delay",), "n_robots": ("robots",), "robots": ("robots",),
    "min_fit_pct": ("min_fit",), "n": ("robots",), "num_s": ("num",), "den_s": ("den",),
    "num_z": ("num",), "den_z": ("den",), "km_range": ("km_range",),
    "tm_range": ("tm_range",), "log": ("log",),
}
#: Quantities a reason may name by their lab symbol (``a whole number of Ts``): the option the
#: user gave for it is named beside the refusal, since it may be the value to change.
REASON_SYMBOLS: dict[str, str] = {"Ts": "ts", "Vm": "vm", "Kc": "kc", "Km": "km", "Tm": "tm",
                                  "To": "to"}
#: Unit suffixes a field carries and its option does not (longest first).
UNIT_SUFFIXES = ("_deg_s", "_rad_s", "_n_m", "_pct", "_deg", "_hz", "_kg", "_ms", "_s", "_v")

_FIELD = re.compile(r"^([a-z][a-z0-9_]*)(\[[^\]]*\])?$")


def _candidates(field: str) -> list[str]:
    out = list(FIELD_ALIASES.get(field, ()))
    out.append(field)
    for suffix in UNIT_SUFFIXES:
        if field.endswith(suffix) and len(field) > len(suffix):
            out.append(field[: -len(suffix)])
            break
    return out


def _given(params: Sequence[Any], argv: Sequence[str]) -> dict[str, str]:
    """The text the user typed after each option of ``params`` (parameter name -> text)."""
    by_opt = {o: p for p in params if getattr(p, "param_type_name", "") == "option"
              for o in (*p.opts, *p.secondary_opts)}
    given: dict[str, str] = {}
    i = 0
    while i < len(argv):
        word = argv[i]
        name, eq, value = word.partition("=")
        p = by_opt.get(name)
        i += 1
        if p is None:
            continue
        if p.is_flag or p.count:
            given.setdefault(p.name, name)
            continue
        if not eq:
            value = " ".join(argv[i:i + max(1, p.nargs)])
            i += max(1, p.nargs)
        given.setdefault(p.name, value)
    return given


def option_for_field(field: str, params: Sequence[Any], argv: Sequence[str] = ()
                     ) -> tuple[str, str | None] | None:
    """The option of a command that sets ``field``, and the text the user gave it.

    Parameters
    ----------
    field : str
        The internal name (``vm_pct``, ``den[0]``).
    params : sequence of click parameters
        The command's.
    argv : sequence of str
        The command line after the command's name.

    Returns
    -------
    (option, text) or None
        ``text`` is None when the user did not give the option.
    """
    m = _FIELD.match(field)
    if m is None:
        return None
    base = m.group(1)
    options = {p.name: p for p in params if getattr(p, "param_type_name", "") == "option"
               and p.opts and p.opts[0].startswith("--")}
    given = _given(params, argv)
    found: list[str] = []
    for cand in _candidates(base):
        for pname in options:
            if (pname == cand or pname.endswith("_" + cand)) and pname not in found:
                found.append(pname)
    if not found:
        return None
    chosen = next((n for n in found if n in given), found[0])
    return options[chosen].opts[0], given.get(chosen)


def _show(value: Any) -> str:
    if isinstance(value, tuple | list) and len(value) == 1:
        value = value[0]
    if isinstance(value, float) and math.isfinite(value):
        return f"{value:g}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def in_users_words(exc: ParameterError, params: Sequence[Any], argv: Sequence[str]
                   ) -> ParameterError:
    """``exc`` named by the command's option when it names an internal field, else ``exc``.

    ``--sweep-vm 10,200`` refused as ``vm_pct = 200.0: must be in [1e-09, 100.0]`` becomes
    ``--sweep-vm 10,200: 200 must be in [1e-09, 100.0]``; a field the user did not set on the
    command line is named by its option with the value used.
    """
    hit = option_for_field(str(exc.name), params, argv)
    if hit is None:
        return exc
    option, text = hit
    shown = _show(exc.value)
    if text is None:
        line = f"{option} = {shown} (the value used; {option} was not given): {exc.reason}"
        given = _given(params, argv)
        opts = {p.name: p.opts[0] for p in params if getattr(p, "param_type_name", "") ==
                "option" and p.opts}
        also = [f"{opts[n]} {given[n]}" for sym, n in REASON_SYMBOLS.items()
                if n in given and n in opts and re.search(rf"\b{sym}\b", exc.reason)]
        if also:
            line += f" (you gave {', '.join(also)})"
    elif _same_number(text, exc.value):
        line = f"{option} = {text}: {exc.reason}"
    else:
        line = f"{option} {text}: {shown} {exc.reason}"
    new = ParameterError(option, exc.value, exc.reason)
    new.args = (line,)
    return new


def _same_number(text: str, value: Any) -> bool:
    if isinstance(value, tuple | list) and len(value) == 1:
        value = value[0]
    try:
        return isinstance(value, int | float) and float(text) == float(value)
    except ValueError:
        return False
