"""How the studio runs the library's blocking calls: light jobs on a small thread pool, heavy
ones (:data:`HEAVY_SLOTS`) at a time with a queue and a time limit, and a page's superseded
requests (an older sequence number of the same client) answered 409 instead of computed."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import anyio

from ev3drive.apps.studio.answers import Refused

__all__ = ["Jobs", "HEAVY_SLOTS", "HEAVY_QUEUE_S", "HEAVY_TIMEOUT_S", "LIGHT_THREADS"]

#: Heavy jobs (identification 1-5 s, an uncached wide-box interval 2-3 s) that run at once:
#: the machine the lab uses has 2 cores, and the views of every other client need one.
HEAVY_SLOTS = 1
#: How long a heavy job waits for a slot before it is answered 503, s.
HEAVY_QUEUE_S = 15.0
#: How long a heavy job may run before its request is answered 503, s (the worst case the
#: issue measured is 5.4 s; the library call cannot be interrupted, so its thread finishes and
#: only then frees the slot).
HEAVY_TIMEOUT_S = 30.0
#: Threads computing views at once (light jobs): more only adds GIL contention on 2 cores.
LIGHT_THREADS = 4


class _Sequencer:
    """The newest sequence number seen per client (bounded: old clients are forgotten)."""

    def __init__(self, size: int = 256) -> None:
        self._latest: OrderedDict[str, int] = OrderedDict()
        self._lock = threading.Lock()
        self._size = size

    def see(self, client: str, seq: int) -> None:
        with self._lock:
            if seq > self._latest.get(client, -1):
                self._latest[client] = seq
            self._latest.move_to_end(client)
            while len(self._latest) > self._size:
                self._latest.popitem(last=False)

    def superseded(self, client: str, seq: int) -> bool:
        with self._lock:
            return self._latest.get(client, -1) > seq


class Jobs:
    """Runs the blocking library calls in threads: light ones on a small pool, heavy ones one
    (:data:`HEAVY_SLOTS`) at a time with a queue limit and a time limit."""

    def __init__(self) -> None:
        self.light = anyio.CapacityLimiter(LIGHT_THREADS)
        # a threading semaphore, held by the worker thread itself: a job whose request timed
        # out keeps its slot until its thread really ends, so the cap bounds the CPU work
        self.heavy = threading.BoundedSemaphore(HEAVY_SLOTS)
        self.sequencer = _Sequencer()
        self.heavy_limiter = anyio.CapacityLimiter(HEAVY_SLOTS + 8)  # threads waiting + running

    async def run(self, job: Callable[[Any], dict[str, Any]], heavy: bool, body: Any,
                  seq: tuple[str, int] | None) -> dict[str, Any]:
        if seq is not None:
            self.sequencer.see(*seq)

        def work() -> dict[str, Any]:
            if seq is not None and self.sequencer.superseded(*seq):
                raise Refused(409, "superseded by a newer request of the same page")
            if not heavy:
                return job(body)
            if not self.heavy.acquire(timeout=HEAVY_QUEUE_S):
                raise Refused(503, f"busy: {HEAVY_SLOTS} heavy job(s) already running for "
                                   f"more than {HEAVY_QUEUE_S:g} s; try again",)
            try:
                if seq is not None and self.sequencer.superseded(*seq):
                    raise Refused(409, "superseded by a newer request of the same page")
                return job(body)
            finally:
                self.heavy.release()

        if not heavy:
            return await anyio.to_thread.run_sync(work, limiter=self.light)
        try:
            with anyio.fail_after(HEAVY_QUEUE_S + HEAVY_TIMEOUT_S):
                return await anyio.to_thread.run_sync(work, limiter=self.heavy_limiter,
                                                      abandon_on_cancel=True)
        except TimeoutError:
            raise Refused(503, f"the job ran longer than {HEAVY_TIMEOUT_S:g} s and was "
                               "abandoned; try a narrower model box") from None


