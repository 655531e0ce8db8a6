"""The package's data flow: every import goes down the stages, never up, and no module imports
itself back through a circle.

The stages (``shared/architecture.md``)::

    base (errors, JSON encoding, jit cache, child processes, notebook display)
         -> model -> io -> sim -> specs -> ident | design -> analysis | validate -> lab
         -> plots -> report -> export -> brick -> apps

A module may import from its own stage and from any stage to its left. Imports inside functions
count too: a lazy import against the flow is still a dependency against the flow.

Imports by name (``importlib.import_module``, ``__import__``) of ev3drive modules are refused
too, all but two: ``ev3drive.display`` (base) looks up ``ev3drive.plots.dispatch`` when a result's
``.plot()`` is called, so that results can draw themselves without their stages importing the
plotting layer (``ev3drive.display`` explains the choice). That edge is a call-time lookup,
not an import-time dependency, so it is not part of the circle check. And the CLI's lazy
command group (``ev3drive.apps.cli.app``) imports its own command modules by name,
``f"ev3drive.apps.cli.{module}"``: a prefix inside its own stage, checked as such; the
console's figure processes (``ev3drive.apps.figure_worker``) import the plotting
modules they draw with, ``f"ev3drive.plots.{name}"``: a prefix down the flow.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "ev3drive"

#: rank of each stage; equal ranks may not import each other (ident and design are siblings)
STAGES: dict[str, int] = {
    "base": 0, "model": 1, "io": 2, "sim": 3, "specs": 4, "ident": 5, "design": 5,
    "analysis": 6, "validate": 6, "lab": 7, "plots": 8, "report": 9, "export": 10, "brick": 11,
    "apps": 12,
}
BASE_MODULES = {"errors", "encoding", "_jitcache", "_scipy_ext", "_children", "display",
                "_deprecated"}
ENTRY_MODULES = {"ev3drive", "ev3drive.__main__"}  # the lazy public API and python -m
#: The only import by name the package may make: (importing module, imported module).
ALLOWED_STRING_IMPORTS = {("ev3drive.display", "ev3drive.plots.dispatch")}
#: Modules that may import by a computed name. ``_deprecated`` resolves a renamed name to its new
#: home when an old name is used; the new home is the same module's replacement, which its caller
#: (the old module) names in a literal table.
ALLOWED_DYNAMIC_IMPORTS = {"ev3drive._deprecated"}
#: Imports by an f-string name with a literal package prefix: (importing module, prefix).
ALLOWED_PREFIX_IMPORTS = {("ev3drive.apps.cli.app", "ev3drive.apps.cli."),
                          ("ev3drive.apps.cli", "ev3drive.apps.cli."),
                          ("ev3drive.apps.figure_worker", "ev3drive.plots.")}


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _stage(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "ev3drive":
        return None
    if module in ENTRY_MODULES:
        return "root"
    if parts[1] in STAGES:
        return parts[1]
    if parts[1] in BASE_MODULES:
        return "base"
    raise AssertionError(f"{module} is in no stage: add it to a stage folder")


def _imports(path: Path, me: str | None = None) -> list[tuple[int, str]]:
    me = me or _module_name(path)
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("ev3drive")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = me.split(".") if is_pkg else me.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            if mod.startswith("ev3drive"):
                # "from ev3drive.x import y" may name a submodule y
                for a in node.names:
                    sub = f"{mod}.{a.name}"
                    known = (SRC.parent / Path(*sub.split("."))).with_suffix(".py").exists() or \
                        (SRC.parent / Path(*sub.split(".")) / "__init__.py").exists()
                    out.append((node.lineno, sub if known else mod))
    return out


def _string_imports(path: Path) -> list[tuple[int, str | None]]:
    """Calls of ``import_module``/``__import__``: (line, target), ``None`` if the target is not
    a string literal or a module-level string constant (then it cannot be checked)."""
    tree = ast.parse(path.read_text())
    consts = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) \
                and isinstance(node.value.value, str):
            consts.update({t.id: node.value.value for t in node.targets
                           if isinstance(t, ast.Name)})
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) \
                and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            consts[node.target.id] = node.value.value
    out: list[tuple[int, str | None]] = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call) or not node.args:
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) \
            else None
        if name not in ("import_module", "__import__"):
            continue
        arg = node.args[0]
        if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            out.append((node.lineno, arg.value))
        elif isinstance(arg, ast.Name) and arg.id in consts:
            out.append((node.lineno, consts[arg.id]))
        elif isinstance(arg, ast.JoinedStr) and arg.values and \
                isinstance(arg.values[0], ast.Constant) and arg.values[0].value.endswith("."):
            out.append((node.lineno, "prefix:" + arg.values[0].value))
        else:
            out.append((node.lineno, None))
    return out


def _string_violations(path: Path, me: str | None = None) -> list[str]:
    me = me or _module_name(path)
    if _stage(me) == "root":
        return []
    bad = []
    for line, target in _string_imports(path):
        if target is None:
            if me not in ALLOWED_DYNAMIC_IMPORTS:
                bad.append(f"{me}:{line} imports a module by a name that cannot be checked")
        elif target.startswith("prefix:"):
            prefix = target.removeprefix("prefix:")
            theirs, mine = _stage(prefix.rstrip(".")), _stage(me)
            if (me, prefix) not in ALLOWED_PREFIX_IMPORTS or theirs == "root" or (
                    theirs != mine and STAGES[theirs] >= STAGES[mine]):
                bad.append(f"{me}:{line} imports {prefix}* by name against the flow")
        elif target.startswith("ev3drive") and (me, target) not in ALLOWED_STRING_IMPORTS:
            bad.append(f"{me}:{line} imports {target} by name: import it (down the stages)")
    return bad


FILES = sorted(SRC.rglob("*.py"))


def test_every_module_is_in_a_stage() -> None:
    for f in FILES:
        assert _stage(_module_name(f)) is not None


def _violations(path: Path, me: str | None = None) -> list[str]:
    me = me or _module_name(path)
    mine = _stage(me)
    if mine == "root":  # the lazy public API and the entry point name every stage
        return []
    bad = []
    for line, target in sorted(_imports(path, me)):
        theirs = _stage(target)
        if theirs is None:
            continue
        if theirs == "root":
            bad.append(f"{me}:{line} imports {target}: import the owner module, not the root")
        elif theirs != mine and STAGES[theirs] >= STAGES[mine]:
            bad.append(f"{me}:{line} imports {target}: stage {mine} may not depend on {theirs}")
    return bad


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(SRC)))
def test_imports_follow_the_flow(path: Path) -> None:
    assert _violations(path) == []
    assert _string_violations(path) == []


def test_the_one_import_by_name_is_the_plot_lookup() -> None:
    # exactly one string import in the package, and it is the allowed one
    found = {(_module_name(f), t) for f in FILES for _, t in _string_imports(f)
             if _stage(_module_name(f)) != "root"
             and not (t is None and _module_name(f) in ALLOWED_DYNAMIC_IMPORTS)}
    prefixes = {(m, t.removeprefix("prefix:")) for m, t in found
                if t is not None and t.startswith("prefix:")}
    assert prefixes == ALLOWED_PREFIX_IMPORTS
    assert found - {(m, "prefix:" + t) for m, t in prefixes} == ALLOWED_STRING_IMPORTS


def test_no_import_circle() -> None:
    graph: dict[str, set[str]] = {}
    for f in FILES:
        me = _module_name(f)
        graph[me] = {t for _, t in _imports(f) if t != me and t != "ev3drive"}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if m not in graph:
                continue
            if state.get(m) == 1:
                cycle = stack[stack.index(m):] + [m]
                raise AssertionError("import circle: " + " -> ".join(cycle))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_the_checker_sees_a_violation(tmp_path: Path) -> None:
    # a test that cannot fail is a defect: upward, sibling and root imports must be caught,
    # at module level and inside a function, absolute and relative
    f = tmp_path / "fake.py"
    f.write_text("from ev3drive.sim.run import simulate\n"
                 "def g():\n    from ..design.proportional import check_kc\n"
                 "from ev3drive import simulate_batch\n"
                 "from ..model.params import LabParams\n")
    bad = _violations(f, "ev3drive.ident.fake")
    assert len(bad) == 2 and "depend on design" in bad[0] and "not the root" in bad[1]
    assert len(_violations(f, "ev3drive.model.fake")) == 3  # sim is downstream of model
    with pytest.raises(AssertionError, match="in no stage"):
        _stage("ev3drive.nowhere")


def test_the_checker_sees_an_import_by_name(tmp_path: Path) -> None:
    f = tmp_path / "fake.py"
    f.write_text("import importlib\nMOD = 'ev3drive.plots.dispatch'\n"
                 "def g(name):\n    importlib.import_module('ev3drive.sim.run')\n"
                 "    importlib.import_module(MOD)\n    __import__(name)\n")
    assert _string_violations(f, "ev3drive.model.fake") == [
        "ev3drive.model.fake:4 imports ev3drive.sim.run by name: import it (down the stages)",
        "ev3drive.model.fake:5 imports ev3drive.plots.dispatch by name: import it (down the "
        "stages)",
        "ev3drive.model.fake:6 imports a module by a name that cannot be checked",
    ]
    # the allowance names the importer: the same lookup from display itself passes
    assert len(_string_violations(f, "ev3drive.display")) == 2


def test_the_checker_sees_a_prefix_import_against_the_flow(tmp_path: Path) -> None:
    # the figure processes' lookup is allowed for its module only, and only down the flow
    f = tmp_path / "fake.py"
    f.write_text("import importlib\ndef g(name):\n"
                 "    importlib.import_module(f'ev3drive.plots.{name}')\n")
    assert _string_violations(f, "ev3drive.apps.figure_worker") == []
    assert _string_violations(f, "ev3drive.apps.other") == [
        "ev3drive.apps.other:3 imports ev3drive.plots.* by name against the flow"]
    up = tmp_path / "up.py"
    up.write_text("import importlib\ndef g(name):\n"
                  "    importlib.import_module(f'ev3drive.apps.{name}')\n")
    assert _string_violations(up, "ev3drive.apps.figure_worker") == [
        "ev3drive.apps.figure_worker:3 imports ev3drive.apps.* by name against the flow"]
