"""Pages generated from the code itself, so a renamed option or function cannot stay documented.

Used by the MkDocs hook (:mod:`ev3drive_hook`) and by ``tests/test_docs.py``:

* :func:`command_tree` walks the ``ev3drive`` click tree (every command and sub-command, each
  loaded as the console would load it);
* :func:`cli_reference` renders it as Markdown, one section per command with its usage and a
  table of its options;
* :func:`api_reference` lists the public API (``ev3drive.__all__``) by stage, one mkdocstrings
  directive per name, so the API page follows ``__all__``.

The source tree beside this file is imported first, whatever ``ev3drive`` is installed.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT / "src") not in sys.path:
    sys.path.insert(0, str(ROOT / "src"))

#: The stages in the order data flows through them (``tests/test_layers.py``), with a title.
STAGES: dict[str, str] = {
    "errors": "Errors",
    "model": "Model: parameters, signals, controllers, G(s) and the sampled loop",
    "io": "Parameter files",
    "sim": "Simulation",
    "specs": "Specifications and their judge",
    "ident": "Identification",
    "design": "Design",
    "analysis": "Analysis",
    "validate": "Validation on the detailed robot",
    "lab": "The lab",
    "apps": "The workshop pipeline",
}


def _context(cmd: Any, name: str) -> Any:
    """A click context for ``cmd`` (typer's click, whichever copy of click typer uses)."""
    import typer

    return typer.Context(cmd, info_name=name)


def _is_option(p: Any) -> bool:
    return getattr(p, "param_type_name", "") == "option"


def _is_group(cmd: Any) -> bool:
    return hasattr(cmd, "list_commands")


def root_command() -> Any:
    """The ``ev3drive`` click group, as the console command builds it."""
    import typer

    from ev3drive.apps.cli.app import app

    return typer.main.get_command(app)


def command_tree() -> dict[str, Any]:
    """Every command by its full name (``"simulate"``, ``"lab init"``): the click command.

    Lazily listed commands are loaded the way the console loads them, so the tree holds the
    options the user can really type.
    """
    root = root_command()
    out: dict[str, Any] = {}

    def walk(group: Any, prefix: str) -> None:
        ctx = _context(group, prefix or "ev3drive")
        for name in group.list_commands(ctx):
            cmd = group.load(name) if hasattr(group, "load") else group.get_command(ctx, name)
            if cmd is None:
                continue
            full = f"{prefix} {name}".strip()
            out[full] = cmd
            if _is_group(cmd):
                walk(cmd, full)

    walk(root, "")
    return out


def option_names(cmd: Any) -> set[str]:
    """Every option spelling a command accepts (``--kc``, ``--Kc``, ``--no-disturbance``)."""
    names = {"--help"}
    for p in cmd.params:
        if _is_option(p):
            names.update(p.opts)
            names.update(p.secondary_opts)
    return names


def _cell(text: str) -> str:
    """``text`` fit for one Markdown table cell."""
    text = " ".join(str(text).replace("\b", " ").split())
    return text.replace("|", "\\|").replace("<", "&lt;").replace("*", "\\*")


def _default(p: Any) -> str:
    if p.required:
        return "required"
    d = p.default
    if callable(d) or d is None or (_is_option(p) and p.is_flag and not d
                                    and not p.secondary_opts):
        return ""
    if isinstance(d, list | tuple):
        if not d:
            return ""
        d = " ".join(str(v) for v in d)
    if _is_option(p) and p.is_flag and p.secondary_opts:
        return p.opts[0] if d else p.secondary_opts[0]
    return str(d)


def _usage(cmd: Any, full: str) -> str:
    ctx = _context(cmd, f"ev3drive {full}")
    return " ".join(cmd.collect_usage_pieces(ctx)).join((f"ev3drive {full} ", ""))


def _help(cmd: Any) -> str:
    text = (cmd.help or cmd.short_help or "").replace("\b\n", "\n")
    text = "\n".join(line.rstrip() for line in text.strip().splitlines())
    # the help is plain text: '*_angles.png' is a file pattern, not emphasis
    return text.replace("<", "&lt;").replace("*", "\\*")


def cli_reference() -> str:
    """The CLI reference as Markdown, generated from the click tree."""
    tree = command_tree()
    lines = ["| command | what it does |", "|---|---|"]
    for full, cmd in tree.items():
        anchor = full.replace(" ", "-")
        lines.append(f"| [`ev3drive {full}`](#{anchor}) | {_cell(cmd.get_short_help_str(200))} |")
    root = root_command()
    lines += ["", "Options of `ev3drive` itself, before the command:", "",
              "| option | what it does |", "|---|---|"]
    for p in root.params:
        if _is_option(p):
            lines.append(f"| `{', '.join(p.opts)}` | {_cell(p.help or '')} |")
    for full, cmd in tree.items():
        anchor = full.replace(" ", "-")
        lines += ["", f"## `ev3drive {full}` {{#{anchor}}}", "", "```text",
                  _usage(cmd, full), "```", "", _help(cmd), ""]
        args = [p for p in cmd.params if p.param_type_name == "argument"]
        opts = [p for p in cmd.params if _is_option(p)]
        if args:
            lines += ["| argument | what it is |", "|---|---|"]
            for p in args:
                help_ = getattr(p, "help", None) or ""
                lines.append(f"| `{(p.metavar or p.name or '').upper()}` | {_cell(help_)} |")
            lines.append("")
        if opts:
            lines += ["| option | default | what it does |", "|---|---|---|"]
            for p in opts:
                spell = ", ".join(f"`{o}`" for o in [*p.opts, *p.secondary_opts])
                default = _default(p).replace("|", "\\|")
                default = f"`{default}`" if default and default != "required" else default
                lines.append(f"| {spell} | {default} | {_cell(p.help or '')} |")
            lines.append("")
    return "\n".join(lines)


def api_reference() -> str:
    """The public API (``ev3drive.__all__``) as mkdocstrings directives, grouped by stage."""
    import ev3drive

    by_stage: dict[str, list[str]] = {}
    for name, target in ev3drive._EXPORTS.items():
        module, _, attr = target.partition(":")
        by_stage.setdefault(module.split(".")[0], []).append(f"ev3drive.{module}.{attr or name}")
    lines: list[str] = []
    for stage in [*STAGES, *sorted(set(by_stage) - set(STAGES))]:
        if stage not in by_stage:
            continue
        lines += ["", f"## {STAGES.get(stage, stage)}", ""]
        for path in sorted(by_stage[stage], key=lambda p: p.rsplit(".", 1)[1].lower()):
            lines += [f"::: {path}", ""]
    return "\n".join(lines)
