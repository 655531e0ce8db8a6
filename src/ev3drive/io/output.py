"""Writing results without leaving anything half-written behind.

:func:`staged_output` stages every file in a hidden folder beside the target and moves the files
into place only when the whole block succeeded; on an exception the staging folder is removed and
the target folder is left as it was.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ev3drive.encoding import dumps

__all__ = ["staged_output", "versions", "write_json"]


@contextlib.contextmanager
def staged_output(out_dir: str | Path) -> Iterator[Path]:
    """Yield a staging folder; on success move its files into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        The folder the results belong in. It is created if needed; files already there and not
        rewritten are kept.

    Yields
    ------
    Path
        The staging folder to write into, with the same layout as ``out_dir``.
    """
    out = Path(out_dir)
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=parent))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    out.mkdir(parents=True, exist_ok=True)
    for src in sorted(stage.rglob("*")):
        if src.is_file():
            dst = out / src.relative_to(stage)
            dst.parent.mkdir(parents=True, exist_ok=True)
            src.replace(dst)
    shutil.rmtree(stage, ignore_errors=True)


def versions() -> dict[str, str]:
    """Return the versions of ev3drive and the libraries its results depend on."""
    import importlib.metadata as md
    import platform

    out = {"python": platform.python_version()}
    for name in ("ev3drive", "numpy", "scipy", "control", "numba", "sympy", "matplotlib"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = "not installed"
    return out


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as canonical JSON (:func:`ev3drive.encoding.dumps`: non-finite floats as
    null, keys sorted, indented), so the same data gives the same bytes."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(dumps(data), encoding="utf-8")
    return p
