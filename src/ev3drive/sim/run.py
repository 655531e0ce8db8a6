"""Running the detailed robot: one run (:func:`simulate`) or a compiled batch.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ev3drive.errors import DivergenceError, ParameterError
from ev3drive.sim.config import SimConfig
from ev3drive.sim.engine import (
    _DIVERGED_RAD,
    DIVERGED_STATES,
    N_CH,
    N_SUM,
    PLAUSIBLE_FACTOR,
    SUMMARY,
    run_batch,
    run_scheduled,
)
from ev3drive.sim.packing import pack_params, pushes_array
from ev3drive.sim.results import BatchResult, SimResult
from ev3drive.sim.stability import gear_modes
from ev3drive.sim.variations import apply_variation

__all__ = ["divergence_error", "simulate", "simulate_batch"]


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

    Raises
    ------
    DivergenceError
        When a state becomes non-finite or physically implausible (see
        :data:`ev3drive.sim.engine.PLAUSIBLE_FACTOR`), naming the time, wheel, state and the
        likely cause. (:func:`simulate_batch` marks such runs instead.)
    """
    config = config or SimConfig()
    p = pack_params(config)
    traces = np.empty((config.n_steps + 1, N_CH))
    summary = np.empty(N_SUM)
    run_scheduled(p, pushes_array(config), config.n_steps, traces, True, summary,
                  config.schedule())
    if summary[SUMMARY.index("diverged")] != 0.0:
        raise divergence_error(config, summary)
    return SimResult.from_traces(config, traces, summary)


def divergence_error(config: SimConfig, summary: np.ndarray) -> DivergenceError:
    """The :class:`DivergenceError` of a diverged run from its summary row."""
    s = dict(zip(SUMMARY, map(float, summary), strict=True))
    t = s["diverged_at_s"]
    wi = int(s["diverged_wheel"])
    code = int(s["diverged_state"])
    wheel = ("left", "right")[wi] if wi in (0, 1) else "body"
    robot = config.robot
    voc = robot.battery.open_circuit_v
    f = PLAUSIBLE_FACTOR
    detail, unit = "", ""
    if wheel != "body":
        m = getattr(robot, wheel)
        if code == 0:
            unit = "A"
            detail = (f"beyond the plausible +/-{f * voc / m.resistance_ohm:.3g} A ({f:g}x the "
                      f"stall current Voc/R = {voc / m.resistance_ohm:.3g} A)")
        elif code in (1, 2):
            unit = "rad/s"
            detail = (f"beyond the plausible +/-{f * voc / m.ke_v_s_rad:.3g} rad/s ({f:g}x the "
                      f"no-load speed Voc/Ke = {voc / m.ke_v_s_rad:.3g} rad/s)")
        else:
            unit = "rad"
            detail = f"beyond +/-{_DIVERGED_RAD:.0e} rad"
    return DivergenceError(t, wheel, DIVERGED_STATES[code], s["diverged_value"], detail,
                           _likely_cause(config, t), unit)


def _likely_cause(config: SimConfig, t: float) -> str:
    robot = config.robot
    stall = min(m.gear_efficiency * m.ke_v_s_rad * robot.battery.open_circuit_v
                / m.resistance_ohm for m in (robot.left, robot.right))
    pushes = [(abs(tq), tq, side, p.start_s)
              for p in (robot.disturbance.pushes if config.disturbance else ())
              if p.start_s <= t + 1e-12
              for side, tq in (("left", p.left_n_m), ("right", p.right_n_m))]
    if pushes:
        mag, tq, side, start = max(pushes)
        if mag > 2.0 * stall:
            return (f"the push of {tq:g} N m on the {side} wheel from {start:g} s, "
                    f"{mag / stall:.3g}x the motor's stall torque {stall:.3g} N m")
    h = config.lab.ts_s / config.n_substeps
    mode = max(gear_modes(robot), key=lambda g: h / g.h_limit_s)
    ratio = h / mode.h_limit_s
    motor = getattr(robot, mode.side)
    value = getattr(motor, mode.blame.rsplit(".", 1)[1])
    if ratio > 0.5 or not math.isfinite(ratio):
        return (f"{mode.blame} = {value!r}: the RK4 step {h * 1e3:.3g} ms is "
                f"{100 * ratio:.0f} % of the gear contact's stability limit "
                f"{mode.h_limit_s * 1e3:.3g} ms; use more substeps or a softer contact")
    return ("no push beyond the stall torque and no gear contact near its stability limit "
            f"(the nearest: {mode.blame} = {value!r} at {100 * ratio:.0f} %); check the "
            "controller, the signals and the firmware limits against the lab's values")


def simulate_batch(config: SimConfig, variations: dict[str, Any] | None = None, *,
                   traces: bool = True, parallel: bool | None = None) -> BatchResult:
    """Run N variations of ``config`` without Python in the loop, in parallel over the cores.

    Parameters
    ----------
    config : SimConfig
        The base configuration; every run shares its Ts, duration, sub-steps and delay.
    variations : dict of str to array_like
        Parameter name -> 1-D array of N values (all the same N). Names are the dotted
        ``layout.PARAM_NAMES`` (``"robot.left.resistance_ohm"``, ``"robot.battery.open_circuit_v"``,
        ``"lab.km"``, ...), the lab's names and fields (``"Vm"``/``"lab.vm_pct"``,
        ``"SqWaveFreq"``, ``"ThDotRef"``, ``"Kc"``, ``"Km0"``, ``"Tm0"``, ``"To"``, ``"Km"``,
        ``"Tm"``), ``"battery_v"`` and ``"mass_kg"`` (which scales yaw inertia and rolling load as
        :meth:`RobotParams.with_mass` does).
    traces : bool
        Keep full traces (N x samples x channels, 8 bytes each); without them only the per-run
        summary is kept, for large robustness studies.
    parallel : bool, optional
        Run on threads (:func:`ev3drive.sim.engine.batch_threads`: the cores) or row after row
        in the single-run loop. Default: on threads above
        :data:`ev3drive.sim.engine.SERIAL_MAX_RUNS` runs. On threads, the lab robot runs four
        rows per call of the four-lane loop when the batch has at least
        :data:`ev3drive.sim.engine.LANES_MIN_RUNS` runs, when that loop is in the cache
        already, or when ``parallel=True`` was asked for (a caller that runs many batches,
        the certificate engine's chunks, pays its one compile). Every row equals its single
        run bit for bit in every case.

    Returns
    -------
    BatchResult
        A run that diverges does not raise: it is marked (:attr:`BatchResult.diverged`, summary
        ``diverged``) and its traces after the divergence are NaN.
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
        apply_variation(P, name, values, config)
    k = config.n_steps + 1
    tr = np.empty((n, k if traces else 1, N_CH))
    summ = np.empty((n, N_SUM))
    run_batch(P, pushes_array(config), config.n_steps, tr, traces, summ, config.schedule(),
              parallel)
    return BatchResult(config=config, variations=variations, params=P,
                       time_s=config.sample_times(),
                       traces=tr if traces else None, summary=summ)


def warm_kernel(which: str, kind: int) -> None:
    """Compile the engine's loop ``which`` ("loop": one run of variant ``kind``; "lanes": the
    lab robot's loop on four runs at once) into numba's cache with a short run (what
    :mod:`ev3drive.sim.engine` runs in a child process on a cold cache, so every process then
    runs cached machine code)."""
    import dataclasses

    from ev3drive.model.params import RobotParams
    from ev3drive.model.presets import preset
    from ev3drive.sim.engine import BODY, STICK

    robot = RobotParams()
    if kind == STICK:
        robot = preset("bench")  # static friction above Coulomb
    elif kind == BODY:
        robot = dataclasses.replace(robot, body=dataclasses.replace(robot.body,
                                                                    com_offset_m=0.01))
    cfg = SimConfig(robot=robot, duration_s=0.05)
    if which == "loop":
        simulate(cfg)
    else:
        simulate_batch(cfg, {"battery_v": [7.4, 7.5]}, traces=False, parallel=True)
