"""Opening a file the user gave: regular files only, in bounded memory, refused in their words.

Every file ev3drive reads on a user's behalf (a parameter file, a log, a ranges or design JSON,
a results file) goes through :func:`read_user_bytes`. It refuses at once what is not a regular
file (a folder, a named pipe that would block forever, a device such as ``/dev/zero`` that
never ends), refuses a file larger than its kind's limit before reading it, and never reads
more than that limit, so no input can exhaust the memory. The limits are generous for what
each kind holds; ``EV3DRIVE_MAX_FILE_MB`` raises them all for a user with a larger file.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ev3drive.errors import ParameterError

__all__ = ["LIMITS_BYTES", "MAX_FILE_ENV", "read_user_bytes", "read_user_text"]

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
#: Environment variable: the limit, in MiB, for every kind (a larger file of a real test).
MAX_FILE_ENV = "EV3DRIVE_MAX_FILE_MB"


def _limit(kind: str) -> int:
    env = os.environ.get(MAX_FILE_ENV, "").strip()
    if env:
        try:
            mb = float(env)
        except ValueError:
            mb = 0.0
        if mb > 0:
            return int(mb * (1 << 20))
    return LIMITS_BYTES.get(kind, 16 << 20)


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
    p = Path(path)
    name = os.fspath(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ParameterError(option, name, "no such file") from None
    except IsADirectoryError:
        raise ParameterError(option, name, "is a folder, not a file") from None
    except OSError as exc:
        raise ParameterError(option, name, f"cannot be read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)  # of what was opened: no race with a file swapped after a check
        why = _what_it_is(st.st_mode)
        if why is not None:
            raise ParameterError(option, name, why)
        limit = _limit(kind)
        if st.st_size > limit:
            raise ParameterError(option, name, f"is {st.st_size:,} bytes; a {kind} is read up "
                                 f"to {limit:,} bytes (set {MAX_FILE_ENV} to a larger size "
                                 "in MB to read it)")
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
