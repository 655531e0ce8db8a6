"""The staged figure pipeline (plots/parallel.py): what a forked batch sees, order, errors.

The workshop starts each stage's figures in processes forked when the stage's data exist
(the workshop within 15 s). These tests pin the contract the workshop relies on:
a batch draws the state at its submit call, results come back in submission order whatever
the process count, a job's error surfaces in ``finish`` with its type and message, and no
worker outlives the pipeline.
"""

from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import pytest

from ev3drive.plots.parallel import FigurePipeline, render_jobs

pytestmark = pytest.mark.skipif("fork" not in mp.get_all_start_methods(),
                                reason="the parallel path needs fork")


def _writer(folder: Path, name: str, state: dict[str, int]):
    def job() -> list[Path]:
        p = folder / f"{name}.txt"
        p.write_text(f"{name}={state['value']}")
        return [p]
    return job


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_batches_draw_the_state_at_submit_and_return_in_order(tmp_path: Path,
                                                              workers: int) -> None:
    state = {"value": 1}
    with FigurePipeline(workers) as pipe:
        pipe.submit([_writer(tmp_path, f"a{i}", state) for i in range(5)])
        state["value"] = 2  # computed after the first stage was started: not seen by it
        pipe.submit([_writer(tmp_path, "b0", state)])
        state["value"] = 3
        paths = pipe.finish([_writer(tmp_path, f"c{i}", state) for i in range(3)])
    names = [p[0].stem for p in paths]
    assert names == ["a0", "a1", "a2", "a3", "a4", "b0", "c0", "c1", "c2"]
    got = {p[0].stem: p[0].read_text() for p in paths}
    assert got["a3"] == "a3=1" and got["b0"] == "b0=2" and got["c2"] == "c2=3"


def test_a_failing_job_raises_in_finish_and_no_worker_survives(tmp_path: Path) -> None:
    def bad() -> list[Path]:
        raise ValueError("figure 7 cannot be drawn: no data")

    pipe = FigurePipeline(2)
    pipe.submit([_writer(tmp_path, "ok", {"value": 0}), bad])
    with pytest.raises(ValueError, match="figure 7 cannot be drawn: no data"):
        pipe.finish([_writer(tmp_path, "late", {"value": 0})])
    assert mp.active_children() == []
    assert (tmp_path / "ok.txt").read_text() == "ok=0"


def test_close_without_finish_stops_the_batches(tmp_path: Path) -> None:
    with FigurePipeline(2) as pipe:
        pipe.submit([_writer(tmp_path, f"x{i}", {"value": i}) for i in range(4)])
    assert mp.active_children() == []
    assert render_jobs([_writer(tmp_path, "y", {"value": 5})], workers=2)[0][0].read_text() == "y=5"
