"""An interrupted run cancels its running figure jobs rather than waiting for them.

The job waits on an event that is never set while the pipeline is open: a pipeline that waited
for it would only return once the safety net (far beyond any real run) released it, and the job
would then have finished. Nothing here measures time.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
from pathlib import Path

import pytest

from ev3drive.plots.parallel import FigurePipeline


class _Stop(Exception):
    """Stands for the interruption (SIGTERM becomes an exception in the main thread)."""


def _waiting_for_a_result(ident: int | None) -> bool:
    """Whether thread ``ident`` is blocked in a future's ``result`` (concurrent.futures)."""
    frame = sys._current_frames().get(ident) if ident is not None else None
    while frame is not None:
        code = frame.f_code
        if code.co_name == "result" and code.co_filename.endswith(
                os.path.join("concurrent", "futures", "_base.py")):
            return True
        frame = frame.f_back
    return False


@pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs fork")
@pytest.mark.parametrize("stage", ["submitted", "final"])
def test_an_interruption_cancels_a_running_figure_job(stage: str) -> None:
    ctx = mp.get_context("fork")
    started, release, finished = ctx.Event(), ctx.Event(), ctx.Event()
    closed = threading.Event()

    def job() -> list[Path]:
        started.set()
        release.wait()
        finished.set()
        return []

    def quick() -> list[Path]:
        return []

    def safety_net() -> None:  # only for a regression: the test would otherwise hang
        if not closed.wait(600):
            release.set()

    threading.Thread(target=safety_net, daemon=True).start()
    pipe = FigurePipeline(workers=2)
    try:
        with pytest.raises(_Stop), pipe:
            if stage == "submitted":
                pipe.submit([job])
                started.wait()
                raise _Stop
            # the final stage: the job runs in finish's pool; a real signal interrupts the
            # main thread's wait, as SIGTERM does a workshop. It is sent once the main thread
            # is seen blocked in that wait: a signal that came while it was still starting the
            # pool could be handled inside a finalizer, where Python drops the exception
            main = threading.main_thread().ident

            def interrupt() -> None:
                started.wait()
                while not _waiting_for_a_result(main):
                    closed.wait(0.005)  # a pause of the poll, not a bound on anything
                signal.pthread_kill(main, signal.SIGINT)

            threading.Thread(target=interrupt, daemon=True).start()
            try:
                pipe.finish([job, quick])
            except KeyboardInterrupt:
                raise _Stop from None
        assert not release.is_set()  # returned while the job still waited
        assert not finished.is_set()  # and the job never finished: it was cancelled
    finally:
        closed.set()
