"""asyncssh, imported once and quietly.

asyncssh still names the DSA classes that ``cryptography`` has deprecated, which warns at import
time; the brick link never offers or accepts DSA keys, so the warning says nothing about it.
"""

from __future__ import annotations

import warnings

try:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*DSA.*", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message=".*DSA.*")
        import asyncssh
except ImportError:  # pragma: no cover - the extra is missing
    asyncssh = None  # type: ignore[assignment]

__all__ = ["asyncssh", "need_asyncssh"]


def need_asyncssh() -> object:
    """Return the asyncssh module, or refuse with how to install it."""
    from ev3drive.errors import Ev3DriveError

    if asyncssh is None:
        raise Ev3DriveError("the brick link needs asyncssh: pip install 'ev3drive[brick]'")
    return asyncssh
