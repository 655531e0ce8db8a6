"""MkDocs hook: fill the generated pages (CLI reference, API reference) at build time.

A page asks for a generated part with a marker line, replaced here:

* ``<!-- generated: cli-reference -->``: every ``ev3drive`` command and option, from click;
* ``<!-- generated: api-reference -->``: the public API, one mkdocstrings block per name.

Display formulas (``$$ ... $$`` outside code blocks) become MathML at build time
(latex2mathml), which browsers draw themselves: the site loads no script from anywhere.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import generate  # noqa: E402  (this folder, put on the path just above)

_MARKERS = {
    "<!-- generated: cli-reference -->": generate.cli_reference,
    "<!-- generated: api-reference -->": generate.api_reference,
}


_FENCE = re.compile(r"^```[^\n]*\n.*?^```[ \t]*$", re.S | re.M)
_DISPLAY = re.compile(r"\$\$(.+?)\$\$", re.S)


def mathml(markdown: str) -> str:
    """``markdown`` with every display formula outside code blocks as a MathML block."""
    from latex2mathml.converter import convert

    def one(m: re.Match[str]) -> str:
        return "\n\n" + convert(" ".join(m.group(1).split()), display="block") + "\n\n"

    parts, last = [], 0
    for fence in _FENCE.finditer(markdown):
        parts += [_DISPLAY.sub(one, markdown[last:fence.start()]), fence.group(0)]
        last = fence.end()
    parts.append(_DISPLAY.sub(one, markdown[last:]))
    return "".join(parts)


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ANN001 (MkDocs's API)
    """Replace each marker line of ``markdown`` by what it asks for; formulas as MathML."""
    for marker, make in _MARKERS.items():
        if marker in markdown:
            markdown = markdown.replace(marker, make())
    return mathml(markdown)
