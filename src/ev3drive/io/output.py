"""Writing results without leaving anything half-written behind.

:func:`check_out_dir` refuses an output folder that cannot be written (an existing file, a blank
name, a name too long for the filesystem, a path under ``/proc``) before anything is computed.
:func:`staged_output` stages every file of a run and publishes them only when the whole block
succeeded; on an exception (``KeyboardInterrupt`` and the CLI's SIGTERM included) the staging
folder is removed and the target is left as it was.

Where the staging lives: a new target is staged beside it (``.ev3drive-staging-PID-XXXX`` in
its parent) and renamed into place in one step; an existing target is staged *inside* it
(``TARGET/.ev3drive/staging-PID-XXXX``), so publishing never crosses a filesystem boundary (a
target that is a mount point: a USB stick, a container's bind mount) and the staging name never
lengthens the target's. The files go in with SIGINT and SIGTERM held, after a check that none of
them clashes with what is there (a folder where a file goes), which refuses the run and moves
nothing.

A rerun replaces its own earlier output: each run records the files it wrote in a manifest
(``TARGET/.ev3drive/written-OWNER.json``, one per command), and the next run of the same owner
removes those of them it does not write again. Files no manifest lists (the user's own, the
student's templates and notes) are never touched.

A process killed outright (SIGKILL, power loss) cannot clean up: every :func:`staged_output`
first removes the staging folders of processes no longer running, and finishes the publishing
of one that was killed half way through it (its journal lists what was still to move), so the
target ends as the complete new output, never a mix.
"""

from __future__ import annotations

import contextlib
import json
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

__all__ = ["check_out_dir", "staged_output", "stale_staging", "versions", "write_json",
           "META_DIR"]

#: The folder inside a target that holds ev3drive's manifests and an existing target's staging.
META_DIR = ".ev3drive"
#: ``.ev3drive-staging-PID-RANDOM`` (beside a new target) or ``staging-PID-RANDOM`` (in
#: ``TARGET/.ev3drive``): the pid tells a later run whether the folder's owner is alive.
_STAGING = re.compile(r"(?:\.ev3drive-)?staging-(?P<pid>\d+)-[0-9a-f]+")
#: In a staging folder: the journal of a publishing under way (written before the first move).
_JOURNAL = ".publishing.json"
_OWNER = re.compile(r"[a-z0-9][a-z0-9_-]{0,39}")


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
    _check_name_lengths(name, text, out)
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


def _check_name_lengths(name: str, text: str, out: Path) -> None:
    """Refuse a path whose folder names or whole length the filesystem cannot hold."""
    anc = out.absolute()
    while True:
        try:
            if anc.exists():
                break
        except OSError:  # a name too long to even look up: its parent says what fits
            pass
        anc = anc.parent
    try:
        name_max = os.pathconf(anc, "PC_NAME_MAX")
        path_max = os.pathconf(anc, "PC_PATH_MAX")
    except (OSError, ValueError, AttributeError):
        name_max, path_max = 255, 4096
    for part in out.parts:
        if len(os.fsencode(part)) > name_max:
            raise ParameterError(name, text, f"has a folder name of {len(os.fsencode(part))} "
                                 f"bytes; this filesystem allows at most {name_max}")
    # room for the files a run writes below it (the longest names are about 60 bytes)
    room = 100
    total = len(os.fsencode(str(out.absolute())))
    if total + room > path_max:
        raise ParameterError(name, text, f"is {total} bytes long; this filesystem allows paths "
                             f"of at most {path_max}, with room for the files inside")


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


def _stagings(target: Path) -> list[Path]:
    """The staging folders of ``target``: beside it (a new target) and inside it."""
    found = []
    places = [(target.parent, ".ev3drive-staging-*"), (target / META_DIR, "staging-*")]
    for folder, pattern in places:
        with contextlib.suppress(OSError):
            found += [p for p in folder.glob(pattern)
                      if _STAGING.fullmatch(p.name) and p.is_dir()]
    return sorted(found)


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
    target = Path(out_dir).resolve()
    return [p for p in _stagings(target)
            if not _pid_alive(int(_STAGING.fullmatch(p.name)["pid"]))]  # type: ignore[index]


def _new_staging(parent: Path, prefix: str) -> Path:
    # not tempfile.mkdtemp: its mode 0700 would become the target's mode by the final rename
    while True:
        stage = parent / f"{prefix}{os.getpid()}-{secrets.token_hex(4)}"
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


def _manifest(target: Path, owner: str) -> Path:
    return target / META_DIR / f"written-{owner}.json"


def _written_before(target: Path, owner: str) -> list[str]:
    """The files the last run of ``owner`` wrote into ``target`` (none if unknown)."""
    try:
        doc = json.loads(_manifest(target, owner).read_text(encoding="utf-8"))
        files = doc["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return [f for f in files if isinstance(f, str) and _inside(target, f)]


def _inside(target: Path, rel: str) -> bool:
    """Whether ``rel`` names a file strictly below ``target`` (a manifest is data, not trust)."""
    parts = Path(rel).parts
    return bool(parts) and not Path(rel).is_absolute() and ".." not in parts \
        and parts[0] != META_DIR


def _clashes(stage: Path, target: Path, files: list[str]) -> list[str]:
    """The staged files that cannot take their place in ``target``: a folder (or a file where
    a folder is needed) stands at their path."""
    bad = []
    for rel in files:
        dst = target / rel
        if dst.is_dir() and not dst.is_symlink():
            bad.append(f"{rel} (a folder is there)")
            continue
        for anc in list(Path(rel).parents)[:-1]:
            here = target / anc
            if here.exists() and not here.is_dir():
                bad.append(f"{rel} ({anc} is a file there)")
                break
    return bad


def _publish(stage: Path, target: Path, journal: dict[str, Any]) -> None:
    """Move the journal's files from ``stage`` into ``target``, remove the obsolete ones, write
    the manifest, remove the stage. Idempotent: a run killed half way is finished by the next."""
    for rel in journal["files"]:
        src = stage / rel
        if src.exists():
            dst = target / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            src.replace(dst)
    for rel in journal["remove"]:
        if _inside(target, rel):
            old = target / rel
            with contextlib.suppress(OSError):
                if old.is_file() or old.is_symlink():
                    old.unlink()
                    _prune(old.parent, target)
    manifest = _manifest(target, journal["owner"])
    manifest.parent.mkdir(parents=True, exist_ok=True)
    tmp = manifest.with_name(manifest.name + f".{os.getpid()}.tmp")
    tmp.write_text(dumps({"owner": journal["owner"], "files": journal["files"]}),
                   encoding="utf-8")
    tmp.replace(manifest)
    shutil.rmtree(stage, ignore_errors=True)


def _prune(folder: Path, target: Path) -> None:
    """Remove ``folder`` and its parents below ``target`` while they are empty."""
    while folder != target and target in folder.parents:
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent


def _clean_stale(target: Path) -> None:
    """Remove dead runs' staging folders; finish a publishing a dead run began."""
    for stale in stale_staging(target):
        journal_path = stale / _JOURNAL
        if stale.parent == target / META_DIR and journal_path.exists():
            try:
                journal = json.loads(journal_path.read_text(encoding="utf-8"))
                _publish(stale, target, journal)
                continue
            except (OSError, ValueError, KeyError, TypeError):
                pass
        shutil.rmtree(stale, ignore_errors=True)


def _staged_files(stage: Path) -> list[str]:
    return sorted(p.relative_to(stage).as_posix() for p in stage.rglob("*")
                  if (p.is_file() or p.is_symlink()) and p.name != _JOURNAL
                  and p.relative_to(stage).parts[0] != META_DIR)


@contextlib.contextmanager
def staged_output(out_dir: str | Path, *, owner: str = "output", name: str = "--out"
                  ) -> Iterator[Path]:
    """Yield a staging folder; on success publish its files into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        The folder the results belong in. It is created if needed. Files already there are
        kept, except those the previous run of the same ``owner`` wrote and this one does not
        write again.
    owner : str
        Who writes (the command: ``"simulate"``); its manifest lists the files it wrote.
    name : str
        How the user gave ``out_dir``, for messages (``--out``).

    Yields
    ------
    Path
        The staging folder to write into, with the same layout as ``out_dir``.

    Raises
    ------
    ParameterError
        If ``out_dir`` cannot be written (see :func:`check_out_dir`), before the block runs;
        or, after it and before anything moves, if a staged file clashes with what is in
        ``out_dir`` (a folder where a file goes).

    Notes
    -----
    A new ``out_dir`` is one rename, so even a SIGKILL leaves either nothing or everything. An
    existing one takes the files one by one with SIGINT and SIGTERM held, from a staging
    folder inside it (the same filesystem); a journal written first lets the next run finish a
    publishing that was killed half way. Folders created for the target's parents are removed
    again when the block fails.
    """
    if not _OWNER.fullmatch(owner):
        raise ValueError(f"owner {owner!r} is not a short lower-case name")
    out = check_out_dir(name, out_dir)
    target = out.resolve()
    parent = target.parent
    _clean_stale(target)
    existed = target.is_dir()
    created = [] if existed else _missing_parents(parent)
    stage: Path | None = None
    try:
        # made with the signals held and inside the try: an interruption that arrives just
        # after the folder exists is handled below, which removes it
        with _signals_deferred():
            if existed:
                (target / META_DIR).mkdir(exist_ok=True)
                stage = _new_staging(target / META_DIR, "staging-")
            else:
                parent.mkdir(parents=True, exist_ok=True)
                stage = _new_staging(parent, ".ev3drive-staging-")
        assert stage is not None
        yield stage
        files = _staged_files(stage)
        if existed or target.exists():
            bad = _clashes(stage, target, files)
            if bad:
                raise ParameterError(name, str(out_dir), "cannot take this run's files: "
                                     + "; ".join(bad[:3]) + ("; ..." if len(bad) > 3 else "")
                                     + ": move them away or choose another folder")
    except BaseException:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        for folder in created:  # deepest first; a folder someone else filled meanwhile stays
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    with _signals_deferred():
        if not existed and not target.exists():
            meta = stage / META_DIR
            meta.mkdir(exist_ok=True)
            (meta / f"written-{owner}.json").write_text(
                dumps({"owner": owner, "files": files}), encoding="utf-8")
            try:
                stage.rename(target)
                return
            except OSError:  # another process created it meanwhile: publish into it
                shutil.rmtree(meta, ignore_errors=True)
                inner = _new_staging(_meta_dir(target), "staging-")
                for rel in files:
                    (inner / rel).parent.mkdir(parents=True, exist_ok=True)
                    (stage / rel).replace(inner / rel)
                shutil.rmtree(stage, ignore_errors=True)
                stage = inner
        keep = set(files)
        journal = {"owner": owner, "files": files,
                   "remove": sorted(f for f in _written_before(target, owner) if f not in keep)}
        (stage / _JOURNAL).write_text(dumps(journal), encoding="utf-8")
        _publish(stage, target, journal)


def _meta_dir(target: Path) -> Path:
    meta = target / META_DIR
    meta.mkdir(exist_ok=True)
    return meta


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
