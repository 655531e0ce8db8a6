"""Opening a file the user gave: regular files only, in bounded memory, refused in their words.

Every file ev3drive reads on a user's behalf (a parameter file, a log, a ranges or design JSON,
a results file) goes through :func:`read_user_bytes`. It refuses at once what is not a regular
file (a folder, a named pipe that would block forever, a device such as ``/dev/zero`` that
never ends), refuses a file larger than its kind's limit before reading it, and never reads
more than that limit, so no input can exhaust the memory. A log is read line by line in blocks
(:func:`iter_user_lines`), so its reader holds a block of text at a time, never the whole file,
and reports its progress to the hook the command line sets (:func:`set_read_progress`). The
limits are generous for what each kind holds; a user with a larger file sets one limit for
every kind with the command's ``--max-file-mb`` (:func:`set_max_file_mb`), or with
``EV3DRIVE_MAX_FILE_MB``, the option's default source; a refusal says which of them set the
limit it applies.
"""

from __future__ import annotations

import codecs
import math
import os
import stat
from collections.abc import Callable, Iterator
from pathlib import Path

from ev3drive.errors import ParameterError

__all__ = ["LIMITS_BYTES", "MAX_FILE_ENV", "MAX_FILE_OPTION", "PROGRESS_MIN_BYTES",
           "iter_user_lines", "read_user_bytes", "read_user_text", "set_max_file_mb",
           "set_read_progress", "size_limit"]

#: The largest file of each kind read without ``EV3DRIVE_MAX_FILE_MB`` (bytes).
LIMITS_BYTES: dict[str, int] = {
    "parameter file": 1 << 20,  # a few kB in practice
    "log": 256 << 20,  # a 10 kHz log of an hour is about 200 MB
    "ranges file": 16 << 20,
    "design file": 16 << 20,
    "results file": 64 << 20,
    "timing file": 64 << 20,
    "population file": 1 << 20,
    "conditions file": 1 << 20,
}
#: Environment variable: the limit, in MiB, for every kind (a larger file of a real test); the
#: default of :data:`MAX_FILE_OPTION`.
MAX_FILE_ENV = "EV3DRIVE_MAX_FILE_MB"
#: The option of every command that reads a user file: the limit, in MiB, for every kind.
MAX_FILE_OPTION = "--max-file-mb"
#: The largest limit either accepts, MiB (a slip of the keyboard beyond: 1 TiB).
MAX_FILE_MB = float(1 << 20)

_state: dict[str, float | None] = {"option_mb": None}


def set_max_file_mb(mb: float | None) -> None:
    """Set the limit of every kind, MiB, as the user gave it with :data:`MAX_FILE_OPTION`
    (None: back to :data:`MAX_FILE_ENV`, else :data:`LIMITS_BYTES`).

    Raises
    ------
    ParameterError
        ``mb`` is not a size in (0, :data:`MAX_FILE_MB`].
    """
    if mb is not None and not 0 < mb <= MAX_FILE_MB:
        raise ParameterError(MAX_FILE_OPTION, mb, f"must be a size in MB, > 0 and at most "
                             f"{MAX_FILE_MB:g}")
    _state["option_mb"] = mb


def size_limit(kind: str) -> tuple[int, str]:
    """The size limit of a file of ``kind``, bytes, and what set it (for a refusal).

    Returns
    -------
    limit : int
    source : str
        ``"--max-file-mb 2"``, ``"EV3DRIVE_MAX_FILE_MB=2"`` or ``""`` (the kind's default).

    Raises
    ------
    ParameterError
        :data:`MAX_FILE_ENV` is set to something that is not a size in MB.
    """
    mb = _state["option_mb"]
    if mb is not None:
        return int(mb * (1 << 20)), f"{MAX_FILE_OPTION} {mb:g}"
    env = os.environ.get(MAX_FILE_ENV, "").strip()
    if env:
        try:
            mb = float(env)
        except ValueError:
            mb = math.nan
        if not (math.isfinite(mb) and 0 < mb <= MAX_FILE_MB):
            # a value the user gave is used or refused, never replaced by the default
            raise ParameterError(MAX_FILE_ENV, env, f"must be a size in MB, > 0 and at most "
                                 f"{MAX_FILE_MB:g} (or unset it)")
        return int(mb * (1 << 20)), f"{MAX_FILE_ENV}={env}"
    return LIMITS_BYTES.get(kind, 16 << 20), ""


def _too_large(size: int, kind: str, limit: int, source: str) -> str:
    """Why a file of ``size`` bytes is not read, saying what set the limit and how to lift it."""
    if source.startswith(MAX_FILE_OPTION):
        return (f"is {size:,} bytes, over the {limit:,} bytes {source} allows; give a larger "
                f"{MAX_FILE_OPTION} to read it")
    if source:
        return (f"is {size:,} bytes, over the {limit:,} bytes {source} allows; give a larger "
                f"{MAX_FILE_OPTION} (or raise {MAX_FILE_ENV}) to read it")
    return (f"is {size:,} bytes; a {kind} is read up to {limit:,} bytes; give "
            f"{MAX_FILE_OPTION} with a larger size in MB (or set {MAX_FILE_ENV}) to read it")


#: A file read with :func:`iter_user_lines` reports its progress from this size on (bytes).
PROGRESS_MIN_BYTES = 4 << 20
#: Bytes read at a time by :func:`iter_user_lines`.
_BLOCK = 1 << 20
#: What :meth:`str.splitlines` ends a line at.
_LINE_ENDS = "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"

#: ``hook(name, done_bytes, total_bytes)`` called while a long file is read (None: quiet).
ReadProgress = Callable[[str, int, int], None]
_progress: dict[str, ReadProgress | None] = {"hook": None}


def set_read_progress(hook: ReadProgress | None) -> None:
    """Report the progress of reading a file of :data:`PROGRESS_MIN_BYTES` or more to ``hook``
    (the command line's, which writes on stderr when it is a terminal); None: no report.

    ``hook(name, done, total)`` is called after each block and once with ``done == total``
    at the end (also when the reading stops on an error).
    """
    _progress["hook"] = hook


def _what_it_is(mode: int) -> str | None:
    """Why a file of ``mode`` is not read, or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a folder, not a file"
    if stat.S_ISFIFO(mode):
        return "is a named pipe (FIFO), not a regular file: save the data to a file first"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "is a device, not a regular file"
    if stat.S_ISSOCK(mode):
        return "is a socket, not a regular file"
    return "is not a regular file"


def read_user_bytes(path: str | os.PathLike[str], *, option: str, kind: str) -> bytes:
    """The bytes of the regular file ``path``, which the user gave as ``option``.

    Parameters
    ----------
    path : str or os.PathLike
        The file, as the user wrote it (a link is followed).
    option : str
        Where the user gave it (``--params``, ``--log``), for messages.
    kind : str
        What it is, a key of :data:`LIMITS_BYTES` (``"log"``): sets the size limit.

    Returns
    -------
    bytes

    Raises
    ------
    ParameterError
        If the file does not exist, is not a regular file, cannot be read, or is larger than
        its kind's limit; the message names ``option`` and the path.
    """
    name = os.fspath(path)
    fd, _, limit = _open_checked(path, option, kind)  # no race with a file swapped after a check
    try:
        chunks, total = [], 0
        while True:  # bounded even if the file grows while it is read
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise ParameterError(option, name, f"grew past {limit:,} bytes while it was "
                                     f"read; a {kind} is read up to that size")
    except OSError as exc:
        raise ParameterError(option, name, f"cannot be read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    return b"".join(chunks)


def read_user_text(path: str | os.PathLike[str], *, option: str, kind: str,
                   encoding: str = "utf-8-sig") -> str:
    """:func:`read_user_bytes` decoded (UTF-8, a byte-order mark dropped by default).

    Raises
    ------
    ParameterError
        As :func:`read_user_bytes`, and for bytes that are not text in ``encoding``, naming
        the line.
    """
    raw = read_user_bytes(path, option=option, kind=kind)
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ParameterError(option, os.fspath(path), f"is not UTF-8 text (byte "
                             f"0x{raw[exc.start]:02X} on line {line}); save it as UTF-8"
                             ) from None


def _open_checked(path: str | os.PathLike[str], option: str, kind: str
                  ) -> tuple[int, os.stat_result, int]:
    """Open ``path`` as :func:`read_user_bytes` does: the descriptor, its status and limit."""
    name = os.fspath(path)
    try:
        fd = os.open(Path(path), os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ParameterError(option, name, "no such file") from None
    except IsADirectoryError:
        raise ParameterError(option, name, "is a folder, not a file") from None
    except OSError as exc:
        raise ParameterError(option, name, f"cannot be read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        why = _what_it_is(st.st_mode)
        if why is not None:
            raise ParameterError(option, name, why)
        limit, source = size_limit(kind)
        if st.st_size > limit:
            raise ParameterError(option, name, _too_large(st.st_size, kind, limit, source))
    except BaseException:
        os.close(fd)
        raise
    return fd, st, limit


def iter_user_lines(path: str | os.PathLike[str], *, option: str, kind: str,
                    encoding: str = "utf-8-sig") -> Iterator[list[str]]:
    """The lines of the regular file ``path`` (as :meth:`str.splitlines` cuts them), a block
    at a time: what :func:`read_user_text` reads, in bounded memory.

    The file is checked as by :func:`read_user_bytes` (regular, within its kind's limit)
    before the first block is read; a file of :data:`PROGRESS_MIN_BYTES` or more reports its
    progress to the hook of :func:`set_read_progress`.

    Parameters
    ----------
    path : str or os.PathLike
    option : str
        Where the user gave it, for messages.
    kind : str
        What it is, a key of :data:`LIMITS_BYTES`.
    encoding : str
        UTF-8 with a byte-order mark dropped by default.

    Yields
    ------
    list of str
        The next complete lines, without their line ends; the line numbers run on from one
        list to the next.

    Raises
    ------
    ParameterError
        As :func:`read_user_text`, naming the line of a byte that is not text.
    """
    name = os.fspath(path)
    fd, st, limit = _open_checked(path, option, kind)
    hook = _progress["hook"] if st.st_size >= PROGRESS_MIN_BYTES else None
    decoder = codecs.getincrementaldecoder(encoding)()
    total = newlines = 0
    rest = ""
    try:
        while True:
            try:
                block = os.read(fd, min(_BLOCK, limit + 1 - total))
            except OSError as exc:
                raise ParameterError(option, name, f"cannot be read ({exc.strerror or exc})"
                                     ) from None
            total += len(block)
            if total > limit:
                raise ParameterError(option, name, f"grew past {limit:,} bytes while it was "
                                     f"read; a {kind} is read up to that size")
            try:
                text = decoder.decode(block, final=not block)
            except UnicodeDecodeError as exc:
                line = newlines + exc.object.count(b"\n", 0, exc.start) + 1
                raise ParameterError(option, name, f"is not UTF-8 text (byte "
                                     f"0x{exc.object[exc.start]:02X} on line {line}); save "
                                     "it as UTF-8") from None
            newlines += block.count(b"\n")
            parts = (rest + text).splitlines(keepends=True)
            # the last line is cut by the block (or a \r whose \n is in the next one)
            rest = parts.pop() if parts and block and (parts[-1][-1] not in _LINE_ENDS
                                                        or parts[-1][-1] == "\r") else ""
            if parts:
                yield "".join(parts).splitlines()
            if hook is not None:
                hook(name, min(total, st.st_size), st.st_size)
            if not block:
                if rest:
                    yield [rest]
                break
    finally:
        os.close(fd)
        if hook is not None:
            hook(name, st.st_size, st.st_size)
