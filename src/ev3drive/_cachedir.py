"""The one default folder for what ev3drive keeps between processes and may compute again.

The compiled simulator's machine code (:mod:`ev3drive._jitcache`) and the report's formula images
(:func:`ev3drive.report.math.default_cache_dir`) live under it unless ``$NUMBA_CACHE_DIR`` or
``$EV3DRIVE_CACHE_DIR`` names another folder. The default belongs to the Python environment, not
to the shell: ``make demo``, a command typed in an activated shell and a notebook's kernel run the
same Python and so find what another one compiled, while a fresh clone's new virtual
environment starts cold and ``make clean`` (which removes ``.venv``) removes it.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path


def default_cache_base() -> Path:
    """Return the cache folder used when no environment variable names one.

    Returns
    -------
    Path
        ``<prefix>/var/cache/ev3drive`` when Python runs from a virtual environment whose folder
        is writable, else ``$XDG_CACHE_HOME/ev3drive`` (``~/.cache/ev3drive``), else a per-user
        folder under the temporary directory when there is no home.
    """
    if sys.prefix != sys.base_prefix and os.access(sys.prefix, os.W_OK):
        return Path(sys.prefix) / "var" / "cache" / "ev3drive"
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg) / "ev3drive"
    if "HOME" in os.environ or os.name == "nt":
        return Path.home() / ".cache" / "ev3drive"
    uid = getattr(os, "getuid", lambda: "")()
    return Path(tempfile.gettempdir()) / f"ev3drive-cache{'-' if uid != '' else ''}{uid}"
