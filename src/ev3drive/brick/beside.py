"""The real run beside the simulated one, as a figure (``brick verify``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["draw_beside"]


def draw_beside(log: Path, manifest_path: Path, config: Any, path: Path,
                report_path: Path | None = None) -> Path:
    """Draw the log of a run beside the simulation :func:`~ev3drive.export.runlog.judge_log`
    judges it against (:func:`~ev3drive.export.runlog.beside_config`); return the PNG.

    ``config`` is the lab's resolved configuration (its robot and conditions); with
    ``report_path`` the report's one-row figure of the same run is drawn there too
    (:func:`~ev3drive.plots.brick.write_report_beside_figure`)."""
    from ev3drive.export.runlog import beside_config, read_control_log, read_manifest
    from ev3drive.plots.brick import write_beside_figure, write_report_beside_figure
    from ev3drive.sim.run import simulate_batch

    run = read_control_log(log)
    manifest = read_manifest(manifest_path)
    lab = dataclasses.replace(config.lab, ts_s=manifest.ts_s)
    sim = simulate_batch(beside_config(manifest, lab, config.robot)).run(0)
    t = run.sample * manifest.ts_s  # on the Ts grid, as the simulation's samples
    periods = np.concatenate([[0.0], np.diff(run.time_s)])
    if report_path is not None:
        write_report_beside_figure(report_path, ts_s=manifest.ts_s, real_t_s=t,
                                   real_ref_deg=run.ref_deg, real_angle_deg=run.angle_deg,
                                   real_period_s=periods, sim_t_s=sim.time_s,
                                   sim_angle_deg=sim.angle_deg)
    return write_beside_figure(path, ts_s=manifest.ts_s, real_t_s=t, real_ref_deg=run.ref_deg,
                               real_angle_deg=run.angle_deg, real_command_pct=run.command_pct,
                               real_period_s=periods, sim_t_s=sim.time_s,
                               sim_angle_deg=sim.angle_deg, sim_command_pct=sim.command_pct,
                               title=f"{log.name}: the brick (solid) and the simulation "
                                     "(dashed)")
