"""The documentation builds, holds together, and says only what the commands do.

* the site builds with ``mkdocs build --strict`` and prints no warning;
* every internal link and image of the built site resolves, anchors included, and so do the
  README's; no page loads anything from elsewhere;
* every ``ev3drive COMMAND --option`` the README and the docs mention exists in the click tree
  (the CLI reference itself is generated from that tree, ``docs/hooks/generate.py``);
* every shell block of the guide marked ``{.sh .run}`` runs and exits 0;
* no page states a dated measurement or an issue number (measured numbers live in the results
  file that ``make bench`` writes).
"""

from __future__ import annotations

import html.parser
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "hooks"))

import generate  # noqa: E402  (docs/hooks, put on the path just above)

#: The Markdown a user reads: the front page, the benchmarks' method and every page of the site.
PAGES = [ROOT / "README.md", ROOT / "benchmarks" / "README.md", ROOT / "CHANGELOG.md",
         *sorted(p for p in DOCS.rglob("*.md") if "hooks" not in p.parts)]
#: Pages that may hold dates: the results file is dated by design, the changelog by releases.
DATED = {DOCS / "benchmarks" / "results.md", ROOT / "CHANGELOG.md", DOCS / "changelog.md"}

FENCE = re.compile(r"^```[^\n]*\n.*?^```[ \t]*$", re.S | re.M)
RUN_BLOCK = re.compile(r"^```\{\.sh \.run\}[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")]).strip(
        os.pathsep)
    env["NO_MKDOCS_2_WARNING"] = "1"  # the theme's notice about MkDocs 2, not about this site
    env.setdefault("MPLBACKEND", "Agg")
    return env


# --------------------------------------------------------------------------------------------
# The build and its links
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f",
                           str(ROOT / "mkdocs.yml"), "-d", str(out)], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    warnings = [line for line in (proc.stdout + proc.stderr).splitlines()
                if "WARNING" in line or "ERROR" in line]
    assert warnings == []
    return out


class _Refs(html.parser.HTMLParser):
    """The ids and the href/src references of one HTML page."""

    def __init__(self) -> None:
        super().__init__()
        self.ids: set[str] = set()
        self.refs: list[str] = []
        self.loads: list[str] = []  # what the browser fetches to show the page

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for key, value in attrs:
            if key in ("id", "name") and value:
                self.ids.add(value)
            if key in ("href", "src") and value and tag in ("a", "img"):
                self.refs.append(value)
            if key in ("href", "src") and value and tag in ("script", "link", "img"):
                self.loads.append(value)


def _parse(path: Path) -> _Refs:
    p = _Refs()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def test_the_site_builds_and_every_internal_link_resolves(site: Path) -> None:
    site = site.resolve()
    # 404.html is served from any depth, so its links are absolute: not a page of the tree
    pages = {p: _parse(p) for p in site.rglob("*.html") if p.name != "404.html"}
    assert (site / "reference" / "cli" / "index.html") in pages
    broken = []
    for page, refs in pages.items():
        for ref in refs.refs:
            parts = urlsplit(ref)
            if parts.scheme or parts.netloc or ref.startswith("mailto:"):
                continue
            target = page if not parts.path else (page.parent / unquote(parts.path)).resolve()
            if target.is_dir():
                target = target / "index.html"
            if not target.exists():
                broken.append(f"{page.relative_to(site)}: {ref}")
                continue
            if parts.fragment and target.suffix == ".html":
                ids = pages[target].ids if target in pages else _parse(target).ids
                if unquote(parts.fragment) not in ids:
                    broken.append(f"{page.relative_to(site)}: {ref} (no such anchor)")
    assert broken == []
    # offline: the browser fetches nothing from elsewhere to show a page (formulas are MathML)
    remote = sorted({f"{page.relative_to(site)}: {ref}" for page, refs in pages.items()
                     for ref in refs.loads if urlsplit(ref).scheme or urlsplit(ref).netloc})
    assert remote == []


def test_the_generated_pages_hold_every_command_and_public_name(site: Path) -> None:
    cli = (site / "reference" / "cli" / "index.html").read_text(encoding="utf-8")
    for name, cmd in generate.command_tree().items():
        assert f"ev3drive {name}" in cli, name
        for opt in generate.option_names(cmd) - {"--help"}:
            assert f"<code>{opt}</code>" in cli, (name, opt)
    api = (site / "reference" / "api" / "index.html").read_text(encoding="utf-8")
    import ev3drive

    ids = _parse(site / "reference" / "api" / "index.html").ids
    missing = []
    for name, target in ev3drive._EXPORTS.items():
        module, _, attr = target.partition(":")
        if f"ev3drive.{module}.{attr or name}" not in ids:
            missing.append(name)
    assert missing == [] and api


def test_the_readmes_links_resolve() -> None:
    for page in (ROOT / "README.md", ROOT / "benchmarks" / "README.md"):
        for target in re.findall(r"\]\(([^)#\s]+)[^)]*\)", page.read_text()):
            if not urlsplit(target).scheme:
                assert (page.parent / target).exists(), f"{page.name}: {target}"


# --------------------------------------------------------------------------------------------
# What the pages say about the commands
# --------------------------------------------------------------------------------------------

#: Ends a command within a line of shell or prose.
_SEPARATOR = re.compile(r"\s(?:\|\s|;|&&|>|#|then\b)|;|\)\s")
_OPTION = re.compile(r"(?<![\w\[-])--([A-Za-z][\w-]*)")


def _snippets(text: str) -> list[str]:
    """The shell of a page: the lines of its non-Python code blocks and its inline code."""
    out: list[str] = []
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)  # notes to maintainers, not rendered
    for block in FENCE.findall(text):
        head = block.split("\n", 1)[0]
        if "python" in head or "toml" in head:
            continue
        lines = block.split("\n")[1:-1]
        if "console" in head:  # a session: the commands are the prompted lines, not the output
            lines = [ln[2:] for ln in lines if ln.startswith("$ ")]
        out += lines
    prose = FENCE.sub("", text)
    out += [" ".join(span.split()) for span in re.findall(r"`([^`]+)`", prose)]
    return out


def mentions(text: str, commands: set[str]) -> list[tuple[str, str]]:
    """Every (command, option) a page mentions: ``ev3drive CMD ... --opt`` in its shell, or an
    inline ``CMD --opt`` naming a command without the program's name."""
    found: list[tuple[str, str]] = []
    for snippet in _snippets(text):
        segments = snippet.split("ev3drive ")[1:]
        first = snippet.split()[0] if snippet.split() else ""
        if first in commands and " --" in snippet and not snippet.startswith("ev3drive"):
            segments.append(snippet)
        for seg in segments:
            seg = _SEPARATOR.split(seg, 1)[0]
            words = seg.split()
            if not words:
                continue
            name = words[0]
            if len(words) > 1 and f"{name} {words[1]}" in commands:
                name = f"{name} {words[1]}"
            if name.startswith("--"):
                name = ""  # an option of ev3drive itself
            elif name not in commands:
                if re.fullmatch(r"[a-z][a-z-]+", name) and name not in {"import"}:
                    found.append((name, "(no such command)"))
                continue
            found += [(name, f"--{o}") for o in _OPTION.findall(seg)]
    return found


def test_every_documented_command_and_option_exists() -> None:
    tree = generate.command_tree()
    known = {name: generate.option_names(cmd) for name, cmd in tree.items()}
    known[""] = generate.option_names(generate.root_command())
    wrong = []
    for page in PAGES:
        for name, opt in mentions(page.read_text(encoding="utf-8"), set(tree)):
            if name not in known or opt not in known[name]:
                wrong.append(f"{page.relative_to(ROOT)}: ev3drive {name} {opt}".replace("  ", " "))
    assert sorted(set(wrong)) == []


def test_the_option_check_finds_a_renamed_option() -> None:
    # the check above is only worth its silence if it speaks up
    page = "run `ev3drive design --km-rnge 6 7` or `verify --kc 3` then `ev3drive simulat`\n"
    found = mentions(page, {"design", "verify"})
    assert ("design", "--km-rnge") in found and ("verify", "--kc") in found
    assert ("simulat", "(no such command)") in found


def run_blocks() -> list[tuple[str, str]]:
    """Every ``{.sh .run}`` block of the docs: (page:line, command line), in page order."""
    out = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in RUN_BLOCK.finditer(text):
            line_no = text.count("\n", 0, m.start()) + 2
            for i, line in enumerate(m.group(1).splitlines()):
                if line.strip() and not line.lstrip().startswith("#"):
                    out.append((f"{page.relative_to(ROOT)}:{line_no + i}", line.strip()))
    return out


def test_the_guide_marks_commands_to_run() -> None:
    blocks = run_blocks()
    assert len(blocks) >= 10
    assert all(cmd.startswith("ev3drive ") for _, cmd in blocks)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """A folder to run the guide's commands in, with the repository's examples and test data."""
    d = tmp_path_factory.mktemp("guide")
    (d / "examples").symlink_to(ROOT / "examples")
    (d / "tests").symlink_to(ROOT / "tests")
    return d


@pytest.mark.parametrize("where, command", run_blocks(), ids=[w for w, _ in run_blocks()])
def test_the_guides_commands_run(where: str, command: str, scratch: Path,
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    # in this process (the command's own code, without a start-up per command: the start-up
    # is the CLI's tests' subject, not the guide's)
    from typer.testing import CliRunner

    from ev3drive.apps.cli.app import app

    args = shlex.split(command, comments=True)[1:]
    monkeypatch.chdir(scratch)
    res = CliRunner().invoke(app, args, catch_exceptions=False)
    assert res.exit_code == 0, f"{where}: {command}\n{res.stderr[-2000:]}"


# --------------------------------------------------------------------------------------------
# Numbers that stay true
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("page", [p for p in PAGES if p not in DATED],
                         ids=[str(p.relative_to(ROOT)) for p in PAGES if p not in DATED])
def test_no_page_states_a_dated_measurement_or_an_issue(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert re.findall(r"\b20\d\d-\d\d-\d\d\b", text) == []
    assert re.findall(r"\bissues? \d+", text, re.I) == []
