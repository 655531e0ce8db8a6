"""MkDocs hook: fill the generated pages (CLI reference, API reference) at build time.

A page asks for a generated part with a marker line, replaced here:

* ``<!-- generated: cli-reference -->``: every ``ev3drive`` command and option, from click;
* ``<!-- generated: api-reference -->``: the public API, one mkdocstrings block per name.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import generate  # noqa: E402  (this folder, put on the path just above)

_MARKERS = {
    "<!-- generated: cli-reference -->": generate.cli_reference,
    "<!-- generated: api-reference -->": generate.api_reference,
}


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ANN001 (MkDocs's API)
    """Replace each marker line of ``markdown`` by what it asks for."""
    for marker, make in _MARKERS.items():
        if marker in markdown:
            markdown = markdown.replace(marker, make())
    return markdown
