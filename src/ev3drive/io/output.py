"""Writing results without leaving anything half-written behind.

:func:`check_out_dir` refuses an output folder that cannot be written (an existing file, a blank
name, a path under ``/proc``) before anything is computed. :func:`staged_output` stages every
file in a hidden folder beside the target, named ``.NAME.staging-PID-XXXX``, and moves the files
into place only when the whole block succeeded; on an exception (``KeyboardInterrupt`` and the
CLI's SIGTERM included) the staging folder is removed and the target is left as it was. A process
killed outright (SIGKILL, power loss) cannot clean up, so every :func:`staged_output` first
removes the staging folders of the same target whose process is no longer running.
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ev3drive.encoding import dumps
from ev3drive.errors import ParameterError

__all__ = ["check_out_dir", "staged_output", "stale_staging", "versions", "write_json"]

#: ``.NAME.staging-PID-RANDOM``: the pid tells a later run whether the folder's owner is alive.
_STAGING = re.compile(r"\.(?P<name>.+)\.staging-(?P<pid>\d+)-[0-9a-f]+")


def _probe_writable(folder: Path) -> str | None:
    """Return why ``folder`` cannot take a new entry, or None when it can.

    ``os.access`` is not enough: it says yes to root everywhere, including ``/proc`` and
    read-only mounts, so the probe creates (and at once removes) an empty folder.
    """
    try:
        probe = tempfile.mkdtemp(prefix=".ev3drive-probe-", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.rmdir(probe)
    return None


def check_out_dir(name: str, path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path` if results can be written there.

    Nothing is created. Call it before the computation, so a run that could never be saved is
    refused at once instead of after minutes of work.

    Parameters
    ----------
    name : str
        How the user gave the path (``--out``), for the message.
    path : str or os.PathLike
        The output folder. It may exist (a folder) or not (then its nearest existing ancestor
        must be a writable folder).

    Returns
    -------
    Path

    Raises
    ------
    ParameterError
        If ``path`` is blank, is an existing file, lies under a file, or cannot be written.
    """
    text = os.fspath(path)
    if not str(text).strip():
        raise ParameterError(name, text, "is empty: give a folder name, e.g. out")
    out = Path(text)
    if out.exists():
        if not out.is_dir():
            raise ParameterError(name, text, "is an existing file, not a folder")
        # files are moved into the folder, the staging folder is created beside it
        targets = [out, out.resolve().parent]
    else:
        anc = out.absolute().parent
        while not anc.exists():
            anc = anc.parent
        if not anc.is_dir():
            raise ParameterError(name, text, f"{anc} is a file, not a folder")
        targets = [anc]
    for folder in targets:
        why = _probe_writable(folder)
        if why is not None:
            raise ParameterError(name, text, f"cannot write in {folder}: {why}")
    return out


def _pid_alive(pid: int) -> bool:
    if pid <= 0 or pid == os.getpid():  # 0 would probe the whole process group
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):  # alive (another user's), or no pid we wrote
        return True
    try:  # a killed child not yet reaped by its parent is a zombie: it will never clean up
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[:1] != ["Z"]


def stale_staging(out_dir: str | os.PathLike[str]) -> list[Path]:
    """Return the staging folders of ``out_dir`` left by processes that are no longer running.

    Parameters
    ----------
    out_dir : str or os.PathLike
        The target folder of :func:`staged_output`.

    Returns
    -------
    list of Path
        Sorted; folders of live processes (another run writing the same target) are not listed.
    """
    out = Path(out_dir).resolve()
    found = []
    with contextlib.suppress(OSError):
        for p in out.parent.glob(f".{glob_escape(out.name)}.staging-*"):
            m = _STAGING.fullmatch(p.name)
            if m and m["name"] == out.name and p.is_dir() and not _pid_alive(int(m["pid"])):
                found.append(p)
    return sorted(found)


def glob_escape(text: str) -> str:
    """Escape glob metacharacters so a folder named ``run[1]`` matches only itself."""
    return re.sub(r"([*?\[])", r"[\1]", text)


def _new_staging(parent: Path, name: str) -> Path:
    # not tempfile.mkdtemp: its mode 0700 would become the target's mode by the final rename
    while True:
        stage = parent / f".{name}.staging-{os.getpid()}-{secrets.token_hex(4)}"
        try:
            stage.mkdir()
        except FileExistsError:
            continue
        return stage


def _missing_parents(folder: Path) -> list[Path]:
    missing = []
    while not folder.exists():
        missing.append(folder)
        folder = folder.parent
    return missing  # deepest first


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM while files move into place, so an interruption cannot leave the
    target with some new files and some old ones; the signal is delivered right after."""
    block = hasattr(signal, "pthread_sigmask")
    if block:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        if block:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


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

    Raises
    ------
    ParameterError
        If ``out_dir`` cannot be written (see :func:`check_out_dir`), before the block runs.

    Notes
    -----
    When ``out_dir`` does not exist yet, the staging folder is renamed to it in one step, so even
    a SIGKILL leaves either nothing or everything. When it exists, the files are moved in one by
    one with SIGINT and SIGTERM held. Folders created for the target's parents are removed again
    when the block fails.
    """
    out = check_out_dir("out_dir", out_dir)
    target = out.resolve()
    parent = target.parent
    for stale in stale_staging(target):
        shutil.rmtree(stale, ignore_errors=True)
    created = _missing_parents(parent)
    parent.mkdir(parents=True, exist_ok=True)
    stage = _new_staging(parent, target.name)
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        for folder in created:  # deepest first; a folder someone else filled meanwhile stays
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    with _signals_deferred():
        if not target.exists():
            with contextlib.suppress(OSError):  # another process created it meanwhile
                stage.rename(target)
                return
        target.mkdir(parents=True, exist_ok=True)
        for src in sorted(stage.rglob("*")):
            if src.is_file():
                dst = target / src.relative_to(stage)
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
