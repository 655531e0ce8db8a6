"""The package's data flow: every import goes down the stages, never up, and no module imports
itself back through a circle.

The stages (``shared/architecture.md``, and the package's own docstring, which must agree)::

    base (errors, JSON encoding, jit cache, child processes, notebook display, deprecations)
         -> model -> io -> sim -> specs -> ident | design -> analysis | validate -> lab
         -> plots -> report -> export -> brick -> apps

A module may import from its own stage and from any stage to its left. Imports inside functions
count too: a lazy import against the flow is still a dependency against the flow. A renamed
name's deprecated alias (``moved_module(__name__, "new")``, ``aliases(__name__, {...})`` of
``ev3drive._deprecated``) is an import of its target, checked the same way.

Two libraries have their own stages: matplotlib and reportlab are imported only in ``plots/``
and ``report/`` (an import under ``if TYPE_CHECKING:`` loads nothing and is not counted), and
the numerical libraries (numpy, scipy, python-control, sympy, numba) not in ``apps/``, which
turns arguments into library calls and results into text: the apps modules of
:data:`NUMERIC_IN_APPS` are the exceptions, each with its reason.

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
BASE_MODULES = {"errors", "encoding", "_jitcache", "_cachedir", "_scipy_ext", "_children",
                "display", "_deprecated"}
ENTRY_MODULES = {"ev3drive", "ev3drive.__main__"}  # the lazy public API and python -m
#: The only import by name the package may make: (importing module, imported module).
ALLOWED_STRING_IMPORTS = {("ev3drive.display", "ev3drive.plots.dispatch")}
#: Imports by an f-string name with a literal package prefix: (importing module, prefix).
ALLOWED_PREFIX_IMPORTS = {("ev3drive.apps.cli.app", "ev3drive.apps.cli."),
                          ("ev3drive.apps.cli", "ev3drive.apps.cli."),
                          ("ev3drive.apps.figure_worker", "ev3drive.plots.")}
#: The one module that imports names it is given: the deprecation mechanism resolves an old
#: name to its new home, and each alias's target is checked where it is declared.
NAME_RESOLVERS = {"ev3drive._deprecated"}
#: Libraries that draw: imported only by these stages.
DRAWING_LIBRARIES = {"matplotlib", "reportlab"}
DRAWING_STAGES = {"plots", "report"}
#: Libraries that compute: not imported by apps/ (it parses, calls the library and prints) ...
NUMERIC_LIBRARIES = {"numpy", "scipy", "control", "sympy", "numba"}
#: ... but for these modules, each with its reason.
NUMERIC_IN_APPS: dict[str, str] = {
    "ev3drive.apps.studio.payload": "shapes the library's arrays into the page's JSON lists "
                                    "(decimated, rounded, diverged samples as gaps); computes "
                                    "nothing",
    "ev3drive.apps.cli.map_cmd": "parses --kc/--ts lo:hi:n into its values with "
                                 "numpy.linspace, the numbers the map's cells are named by",
}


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


def _imports(path: Path, me: str | None = None, aliases: bool = True) -> list[tuple[int, str]]:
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
        elif aliases and isinstance(node, ast.Call):
            out += [(node.lineno, t) for t in _alias_targets(node)]
    return out


def _alias_targets(call: ast.Call) -> list[str]:
    """The modules a deprecated alias points to: ``moved_module(__name__, "new")`` and the
    values ``"module:attribute"`` of ``aliases(__name__, {...})`` (``ev3drive.`` may be left
    out of them, as :func:`ev3drive._deprecated.aliases` allows)."""
    f = call.func
    name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
    if name not in ("moved_module", "aliases") or len(call.args) < 2:
        return []
    arg = call.args[1]
    if name == "moved_module":
        values = [arg]
    elif isinstance(arg, ast.Dict):
        values = list(arg.values)
    else:
        return ["ev3drive.<unchecked alias>"]
    out = []
    while values:
        v = values.pop()
        if isinstance(v, ast.Dict):  # {**{...}, ...}
            values += v.values
            continue
        if isinstance(v, ast.DictComp):  # {n: f"module:{n}" for n in (...)}
            values.append(v.value)
            continue
        text = v.value if isinstance(v, ast.Constant) else (
            v.values[0].value if isinstance(v, ast.JoinedStr) and v.values
            and isinstance(v.values[0], ast.Constant) else None)
        if not isinstance(text, str) or (name == "aliases" and ":" not in text):
            out.append("ev3drive.<unchecked alias>")
            continue
        mod = text.partition(":")[0]
        out.append(mod if mod.startswith("ev3drive") else f"ev3drive.{mod}")
    return out


def _third_party(path: Path) -> list[tuple[int, str]]:
    """Top-level names of the non-ev3drive packages a module imports, anywhere in it, except
    under ``if TYPE_CHECKING:`` (for annotations only: nothing is loaded)."""
    tree = ast.parse(path.read_text())
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for b in node.body for n in ast.walk(b)}
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[0]) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
    return [(line, name) for line, name in out if name != "ev3drive"]


def _library_violations(path: Path, me: str | None = None) -> list[str]:
    me = me or _module_name(path)
    stage = _stage(me)
    bad = []
    for line, name in sorted(set(_third_party(path))):
        if name in DRAWING_LIBRARIES and stage not in DRAWING_STAGES:
            bad.append(f"{me}:{line} imports {name}: only plots/ and report/ draw")
        if name in NUMERIC_LIBRARIES and stage == "apps" and me not in NUMERIC_IN_APPS:
            bad.append(f"{me}:{line} imports {name}: apps/ computes nothing; move the "
                       "numerical work down (analysis/, validate/, lab/)")
    return bad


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
    if _stage(me) == "root":  # the lazy public API resolves its names by design
        return []
    bad = []
    if me in NAME_RESOLVERS:  # resolves the aliases it is given; those are checked where given
        return []
    for line, target in _string_imports(path):
        if target is None:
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
        if target == "ev3drive.<unchecked alias>":
            bad.append(f"{me}:{line} declares an alias whose target is not a string literal")
            continue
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
    assert _library_violations(path) == []


def test_every_numeric_exception_in_apps_is_real() -> None:
    # an allowance nobody needs any more is removed, not kept "just in case"
    for mod, reason in NUMERIC_IN_APPS.items():
        path = SRC.parent / Path(*mod.split(".")).with_suffix(".py")
        assert path.exists() and reason, mod
        assert {n for _, n in _third_party(path)} & NUMERIC_LIBRARIES, mod


def _flow(text: str) -> list[set[str]]:
    """The stages of a ``a -> b | c -> ...`` sketch, in order (siblings as one set)."""
    lines = [ln.strip() for ln in text.splitlines()]
    start = next(i for i, ln in enumerate(lines) if ln.startswith(("model ->", "base")))
    chain = []
    for ln in lines[start:]:
        if not ln:
            break
        chain.append(ln)
    sketch = " ".join(chain).replace("base (", "(").split(")")[-1]
    return [{s.strip() for s in step.split("|")} for step in sketch.split("->") if step.strip()]


def _stage_order() -> list[set[str]]:
    ranks = sorted(set(STAGES.values()))
    return [{s for s, r in STAGES.items() if r == k} for k in ranks if k > 0]


def test_the_documented_flow_is_the_checked_one() -> None:
    # the package's docstring and this file's show the order STAGES enforces, lab included
    import ev3drive

    assert _flow(ev3drive.__doc__ or "") == _stage_order()
    assert _flow(__doc__ or "") == _stage_order()
    assert {"lab"} in _stage_order()


def test_the_one_import_by_name_is_the_plot_lookup() -> None:
    # exactly one string import in the package, and it is the allowed one
    found = {(_module_name(f), t) for f in FILES for _, t in _string_imports(f)
             if _stage(_module_name(f)) != "root" and _module_name(f) not in NAME_RESOLVERS}
    prefixes = {(m, t.removeprefix("prefix:")) for m, t in found
                if t is not None and t.startswith("prefix:")}
    assert prefixes == ALLOWED_PREFIX_IMPORTS
    assert found - {(m, "prefix:" + t) for m, t in prefixes} == ALLOWED_STRING_IMPORTS


def test_no_import_circle() -> None:
    graph: dict[str, set[str]] = {}
    for f in FILES:
        me = _module_name(f)
        # an alias is looked up when an old name is used, not on import: no edge of a circle
        graph[me] = {t for _, t in _imports(f, aliases=False) if t != me and t != "ev3drive"}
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


# --- the rules fail on planted violations ---------------------------------------------------


def test_the_checker_sees_a_drawing_library_outside_plots_and_report(tmp_path: Path) -> None:
    f = tmp_path / "fake.py"
    f.write_text("from typing import TYPE_CHECKING\n"
                 "if TYPE_CHECKING:\n    from matplotlib.figure import Figure\n"
                 "def g():\n    import matplotlib.pyplot as plt\n"
                 "    from reportlab.lib import colors\n")
    assert _library_violations(f, "ev3drive.validate.fake") == [
        "ev3drive.validate.fake:5 imports matplotlib: only plots/ and report/ draw",
        "ev3drive.validate.fake:6 imports reportlab: only plots/ and report/ draw"]
    assert _library_violations(f, "ev3drive.apps.studio.fake") != []
    assert _library_violations(f, "ev3drive.plots.fake") == []
    assert _library_violations(f, "ev3drive.report.fake") == []


def test_the_checker_sees_numerical_work_in_apps(tmp_path: Path) -> None:
    f = tmp_path / "fake.py"
    f.write_text("import math\nimport numpy as np\n"
                 "def g():\n    from scipy.optimize import brentq\n    import control\n")
    bad = _library_violations(f, "ev3drive.apps.studio.fake")
    assert [b.split(": ")[0] for b in bad] == [
        "ev3drive.apps.studio.fake:2 imports numpy", "ev3drive.apps.studio.fake:4 imports scipy",
        "ev3drive.apps.studio.fake:5 imports control"]
    assert "move the numerical work down" in bad[0]
    assert _library_violations(f, "ev3drive.analysis.fake") == []  # below apps it is their job
    assert _library_violations(f, "ev3drive.apps.studio.payload") == []  # the allowance


def test_the_checker_sees_an_alias_against_the_flow(tmp_path: Path) -> None:
    # a deprecated alias is an import of its target: an old name in model/ may not serve a
    # name that moved up to sim/, and a target the checker cannot read is refused
    f = tmp_path / "fake.py"
    f.write_text("from ev3drive._deprecated import aliases, moved_module\n"
                 "moved_module(__name__, 'ev3drive.sim.run')\n"
                 "__getattr__ = aliases(__name__, {'old': 'design.proportional:check_kc',\n"
                 "                                 'fine': 'model.loop:SampledLoop',\n"
                 "                                 **{n: f'sim.run:{n}' for n in ('a', 'b')}})\n"
                 "aliases(__name__, TABLE)\n")
    assert _violations(f, "ev3drive.model.fake") == [
        "ev3drive.model.fake:2 imports ev3drive.sim.run: stage model may not depend on sim",
        "ev3drive.model.fake:3 imports ev3drive.design.proportional: stage model may not "
        "depend on design",
        "ev3drive.model.fake:3 imports ev3drive.sim.run: stage model may not depend on sim",
        "ev3drive.model.fake:6 declares an alias whose target is not a string literal"]
    assert len(_violations(f, "ev3drive.apps.fake")) == 1  # from apps only the unreadable one


def test_the_checker_sees_a_stage_missing_from_the_documented_flow() -> None:
    with_lab = ("    model -> io -> sim -> specs -> ident | design -> analysis | validate -> lab\n"
                "          -> plots -> report -> export -> brick -> apps\n")
    assert _flow(with_lab) == _stage_order()
    without = with_lab.replace(" -> lab", "")
    assert _flow(without) != _stage_order()
    swapped = with_lab.replace("plots -> report", "report -> plots")
    assert _flow(swapped) != _stage_order()
