"""Options that only make sense with another: given without it, they are refused, not ignored.

``identify --sweep-vm 10,20`` without ``--sweep`` used to run the ordinary simulated test and
drop the list without a word. Every such pair is declared here once, for every command, and
checked while the command line is read (before anything runs): the dependent option, given on
the command line, needs its partner given too (or, for a flag that is on by default such as
``--figures``, not turned off). The refusal names both options (exit 2).
"""

from __future__ import annotations

from typing import Any

__all__ = ["REQUIRES", "refuse_orphans"]

_SWEEP = dict.fromkeys(("--sweep-vm", "--sweep-freq", "--sweep-battery", "--sweep-mass"),
                       "--sweep")
_CERTIFICATE = dict.fromkeys(("--delta", "--bound", "--dry-run", "--workers", "--scheduler",
                              "--store", "--chunk-size", "--population"), "--epsilon")

#: Command (its words after ``ev3drive``) -> dependent option -> the option it needs.
REQUIRES: dict[str, dict[str, str]] = {
    "identify": {**_SWEEP, **dict.fromkeys(("--columns", "--command", "--strict"), "--log")},
    "design": {"--min-headroom": "--optimise", "--evals": "--optimise", "--grid": "--region"},
    "simulate": {"--svg": "--figures"},
    "verify": {**_CERTIFICATE, "--export": "--log"},
}


def _path(ctx: Any) -> str:
    words = []
    while ctx is not None and ctx.parent is not None:
        words.append(ctx.info_name or "")
        ctx = ctx.parent
    return " ".join(reversed(words))


def refuse_orphans(cmd: Any, ctx: Any) -> None:
    """Refuse a dependent option of :data:`REQUIRES` given without the option it needs.

    Parameters
    ----------
    cmd : click.Command
        The command whose options ``ctx`` holds, after parsing.
    ctx : click.Context
        Its context.

    Raises
    ------
    Ev3DriveError
        Naming the dependent option and the one it needs.
    """
    from ev3drive.errors import Ev3DriveError

    table = REQUIRES.get(_path(ctx))
    if not table:
        return
    by_opt = {o: p for p in cmd.params for o in getattr(p, "opts", ())}
    for dep, need in table.items():
        p_dep, p_need = by_opt.get(dep), by_opt.get(need)
        if p_dep is None or p_need is None:
            continue
        # by the source's name: typer builds its commands on a click of its own
        source = getattr(ctx.get_parameter_source(p_dep.name), "name", "DEFAULT")
        if source not in ("COMMANDLINE", "ENVIRONMENT"):
            continue
        if ctx.params.get(p_need.name):  # given (or a flag on by default and left on)
            continue
        off = [o for o in getattr(p_need, "secondary_opts", ()) if o]
        turned_off = f" (not {off[0]})" if off else ""
        raise Ev3DriveError(f"{dep} needs {need}{turned_off}: without it {dep} would be "
                            f"ignored; give {need} as well, or leave {dep} out")
