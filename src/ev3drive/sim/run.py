"""Running the detailed robot: one run (:func:`simulate`) or a compiled batch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ev3drive.errors import ParameterError
from ev3drive.sim.config import SimConfig, _apply_variation, _pushes_array, pack_params
from ev3drive.sim.engine import N_CH, N_SUM, run_batch, run_one
from ev3drive.sim.results import BatchResult, SimResult

__all__ = ["simulate", "simulate_batch"]


def simulate(config: SimConfig | None = None) -> SimResult:
    """Run the detailed robot once.

    Parameters
    ----------
    config : SimConfig, optional
        What to run; the default is the identification test on the built-in robot.

    Returns
    -------
    SimResult
        Time, per-wheel reference, controller output, command, measured and modelled angles,
        x, y, heading, voltages, the run summary and the configuration.
    """
    config = config or SimConfig()
    p = pack_params(config)
    traces = np.empty((config.n_steps + 1, N_CH))
    summary = np.empty(N_SUM)
    run_one(p, _pushes_array(config), config.n_steps, traces, True, summary)
    return SimResult.from_traces(config, traces, summary)


def simulate_batch(config: SimConfig, variations: dict[str, Any] | None = None, *,
                   traces: bool = True) -> BatchResult:
    """Run N variations of ``config`` in one compiled call, in parallel over both cores.

    Parameters
    ----------
    config : SimConfig
        The base configuration; every run shares its Ts, duration, sub-steps and delay.
    variations : dict of str to array_like
        Parameter name -> 1-D array of N values (all the same N). Names are the dotted
        ``plant.PARAM_NAMES`` (``"robot.left.resistance_ohm"``, ``"robot.battery.open_circuit_v"``,
        ``"lab.km"``, ...), the lab's names and fields (``"Vm"``/``"lab.vm_pct"``,
        ``"SqWaveFreq"``, ``"ThDotRef"``, ``"Kc"``, ``"Km0"``, ``"Tm0"``, ``"To"``, ``"Km"``,
        ``"Tm"``), ``"battery_v"`` and ``"mass_kg"`` (which scales yaw inertia and rolling load as
        :meth:`RobotParams.with_mass` does).
    traces : bool
        Keep full traces (N x samples x channels, 8 bytes each); without them only the per-run
        summary is kept, for large robustness studies.

    Returns
    -------
    BatchResult
    """
    variations = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in
                  (variations or {}).items()}
    sizes = {k: v.size for k, v in variations.items()}
    if len(set(sizes.values())) > 1:
        raise ParameterError("variations", sizes, "all arrays must have the same length")
    n = next(iter(sizes.values())) if sizes else 1
    if n < 1:
        raise ParameterError("variations", sizes, "need at least one run")
    base = pack_params(config)
    P = np.tile(base, (n, 1))
    for name, values in variations.items():
        if values.ndim != 1:
            raise ParameterError(name, values.shape, "must be a 1-D array")
        _apply_variation(P, name, values, config)
    k = config.n_steps + 1
    tr = np.empty((n, k if traces else 1, N_CH))
    summ = np.empty((n, N_SUM))
    run_batch(P, _pushes_array(config), config.n_steps, tr, traces, summ)
    return BatchResult(config=config, variations=variations, params=P,
                       time_s=np.arange(k) * config.lab.ts_s,
                       traces=tr if traces else None, summary=summ)
