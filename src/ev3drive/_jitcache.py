"""Where the compiled simulator caches its machine code, keyed by the compiled sources.

numba's on-disk cache checks only the timestamp of the file that holds the cached function, not
the files it calls into: after an edit of ``model/plant.py`` alone, the cached loop of
``sim/engine.py`` would still run the old equations. Keying the cache folder by a hash of every
compiled module makes a changed source compile afresh, and a second process with unchanged
sources loads the cache.
The base folder is ``$NUMBA_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/ev3drive`` (default
``~/.cache/ev3drive``).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_COMPILED = ("model/signals.py", "model/plant.py", "model/body.py", "model/motor.py",
             "sim/engine.py", "sim/replay.py")


def cache_dir() -> Path:
    """The cache folder for the current compiled sources."""
    here = Path(__file__).parent
    h = hashlib.sha1()
    for name in _COMPILED:
        h.update((here / name).read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "ev3drive")
    return Path(base) / f"ev3drive-{h.hexdigest()[:12]}"


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` (before any ev3drive function is compiled)."""
    from numba.core import config

    path = cache_dir()
    config.CACHE_DIR = str(path)


configure()
