"""An interrupted run cancels its running figure jobs rather than waiting for them.

The job waits on an event that is never set while the pipeline is open: a pipeline that waited
for it would only return once the safety net (far beyond any real run) released it, and the job
would then have finished. Nothing here measures time.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import threading
from pathlib import Path

import pytest

from ev3drive.plots.parallel import FigurePipeline


class _Stop(Exception):
    """Stands for the interruption (SIGTERM becomes an exception in the main thread)."""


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
            # main thread's wait, as SIGTERM does a workshop
            main = threading.main_thread().ident

            def interrupt() -> None:
                started.wait()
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
