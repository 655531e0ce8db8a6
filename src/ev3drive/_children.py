"""Child processes that end with their parent.

A forked worker (a figure process, a process of the workshop's figure pool) inherits the pipes
of the workers forked before it, so a parent that is killed (SIGKILL, the out-of-memory killer)
does not close every pipe a worker waits on: the worker would wait forever, holding the
command's stdout open (``ev3drive workshop | cat`` would never end). :func:`die_with_parent`,
called first thing in the child, asks the kernel to kill the child when its parent ends
(Linux ``prctl(PR_SET_PDEATHSIG)``), and elsewhere starts a thread that watches the parent.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable

__all__ = ["die_with_parent", "guard"]

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_WATCH_PERIOD_S = 0.5


def _arm_kernel_signal() -> bool:
    """Ask Linux to send SIGKILL to this process when the thread that forked it ends."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch(parent_pid: int) -> None:
    import threading
    import time

    def loop() -> None:
        while os.getppid() == parent_pid:
            time.sleep(_WATCH_PERIOD_S)
        os._exit(1)

    threading.Thread(target=loop, name="ev3drive-parent-watch", daemon=True).start()


def die_with_parent(parent_pid: int, *, forked_by_main_thread: bool = True) -> None:
    """Make this (forked) process end when process ``parent_pid``, its parent, ends.

    Call it first thing in the child, with the parent's pid read before the fork. A parent that
    died before this call is seen at once (the child has been re-parented): the child exits.

    Parameters
    ----------
    parent_pid : int
        ``os.getpid()`` of the parent, read before it forked this process.
    forked_by_main_thread : bool
        Whether the parent forked from its main thread. Linux sends the kernel's signal when
        the forking *thread* ends, so a child forked by another thread (which may end before the
        process does) is watched by a thread instead.
    """
    if not (forked_by_main_thread and _arm_kernel_signal()):
        _watch(parent_pid)
    if os.getppid() != parent_pid:  # the parent ended before the signal was armed
        os._exit(1)


def guard() -> Callable[[], None]:
    """What a child should run first, read in the parent before it forks.

    Returns
    -------
    callable
        ``die_with_parent`` bound to this process's pid and thread, for an ``initializer``
        (``ProcessPoolExecutor``) or to call after ``os.fork()`` in the child.
    """
    import functools
    import threading

    return functools.partial(die_with_parent, os.getpid(), forked_by_main_thread=(
        threading.current_thread() is threading.main_thread()))
