"""A batch's runs: one parameter varied across the rows of the packed parameter matrix.

:func:`apply_variation` writes the values of one varied parameter (a dotted name of
:data:`~ev3drive.model.layout.PARAM_NAMES`, or a short name of :data:`BATCH_ALIASES`) into the
rows of the matrix :func:`ev3drive.sim.run.simulate_batch` hands the compiled engine. A lab value
(Kc, Vm, ...) varies only where the configuration uses that value's default signal or
controller: the rows are then what :func:`~ev3drive.sim.packing.pack_params` would give for
each value.
"""

from __future__ import annotations

import numpy as np

from ev3drive.errors import ParameterError
from ev3drive.model.controllers import tustin_open_loop_coeffs
from ev3drive.model.layout import (
    BD_IZ,
    BD_ROLL,
    C_DEN,
    C_NUM,
    CTRL_L,
    CTRL_R,
    PARAM_NAMES,
    SIG_REF_L,
    SIG_REF_R,
    SIG_TEST_L,
    SIG_TEST_R,
)
from ev3drive.model.params import LAB_ALIASES
from ev3drive.sim.config import SimConfig
from ev3drive.sim.packing import PARAM_INDEX

__all__ = ["BATCH_ALIASES", "apply_variation"]

#: Short names accepted by :func:`simulate_batch` besides the dotted ``PARAM_NAMES``.
BATCH_ALIASES: dict[str, str] = {
    **{k: f"lab.{v}" for k, v in LAB_ALIASES.items()},
    "battery_v": "robot.battery.open_circuit_v",
    "mass_kg": "mass_kg",
}
_ALLOW_ZERO = {"robot.battery.internal_resistance_ohm", "robot.firmware.pwm_offset_pct",
               "robot.body.rolling_load_n_m", "disturbance_scale", "error_window_start_s",
               "settle_window_start_s",
               "robot.sensors.quantise", "robot.firmware.integer_command",
               # the real-motor effects, 0 where they are off (an ablation switches them off)
               "robot.left.static_friction_n_m", "robot.right.static_friction_n_m",
               "robot.battery.discharge_v_per_a_s", "robot.body.com_offset_m",
               "robot.body.caster_friction_n", "robot.body.tyre_friction_coeff",
               # the synchronisation layer's gains, 0 where it is off (SimConfig's sync_kp/ki)
               "sync.kp", "sync.ki"}


def _lab_defaults_used(config: SimConfig) -> dict[str, bool]:
    return {
        "test": config.test_signal is None,
        "ref": config.reference is None and config.mode != "identify",
        "ol": config.mode == "open-loop" and config.controller_left is None,
        "cl": config.mode == "closed-loop" and config.controller_left is None,
    }


def apply_variation(P: np.ndarray, name: str, values: np.ndarray, config: SimConfig) -> None:
    """Write the batch values of parameter ``name`` into the rows of ``P`` (runs x P_SIZE).

    Raises
    ------
    ParameterError
        For a value that is not finite or out of its range, a parameter that changes the time
        grid or the loop structure (Ts, substeps, delay), or a name that is not a batch
        parameter of this configuration, each naming the parameter as the user wrote it.
    """
    key = BATCH_ALIASES.get(name, name)
    if not np.all(np.isfinite(values)):
        raise ParameterError(name, values[~np.isfinite(values)][0], "must be finite")
    if key not in _ALLOW_ZERO and not key.startswith(("controller_", "reference_", "test_")) \
            and key != "disturbance" and np.any(values <= 0):
        raise ParameterError(name, values[values <= 0][0], "must be > 0")
    if key in _ALLOW_ZERO and np.any(values < 0):  # as RobotParams and SimConfig refuse them
        raise ParameterError(name, values[values < 0][0], "must be >= 0")
    used = _lab_defaults_used(config)
    lab = config.lab
    if key in ("lab.ts_s", "substeps", "delay_samples"):
        raise ParameterError(name, values[0], "cannot vary within a batch (it changes the "
                             "time grid or the loop structure); run one batch per value")
    if key == "mass_kg":
        s = values / config.robot.body.mass_kg
        P[:, PARAM_INDEX["robot.body.mass_kg"]] = values
        P[:, BD_IZ] = config.robot.body.yaw_inertia_kg_m2 * s
        P[:, BD_ROLL] = config.robot.body.rolling_load_n_m * s
        return
    if key in PARAM_INDEX:
        P[:, PARAM_INDEX[key]] = values
        return
    if key == "lab.vm_pct" and used["test"]:
        if np.any(values > 100):
            raise ParameterError(name, values[values > 100][0], "must be <= 100 %")
        P[:, SIG_TEST_L + 1] = values
        P[:, SIG_TEST_R + 1] = values
        return
    if key == "lab.sq_wave_freq_hz" and (used["test"] or used["ref"]):
        if np.any(lab.ts_s >= 0.5 / values):
            raise ParameterError(name, values.max(), f"half its period must exceed Ts={lab.ts_s}")
        for base, on in ((SIG_TEST_L, used["test"]), (SIG_TEST_R, used["test"]),
                         (SIG_REF_L, used["ref"]), (SIG_REF_R, used["ref"])):
            if on:
                P[:, base + 2] = values
        return
    if key == "lab.thdot_ref_deg_s" and used["ref"]:
        P[:, SIG_REF_L + 1] = values
        P[:, SIG_REF_R + 1] = values
        return
    if key == "lab.kc" and used["cl"]:
        P[:, CTRL_L + C_NUM] = values
        P[:, CTRL_R + C_NUM] = values
        return
    if key in ("lab.km0", "lab.tm0_s", "lab.to_s") and used["ol"]:
        cols = {"lab.km0": lab.km0, "lab.tm0_s": lab.tm0_s, "lab.to_s": lab.to_s}
        cols[key] = values
        if np.any(np.asarray(cols["lab.to_s"]) <= lab.ts_s):
            raise ParameterError(name, values.min(), f"To must exceed Ts = {lab.ts_s}")
        num, den = tustin_open_loop_coeffs(cols["lab.km0"], cols["lab.tm0_s"], cols["lab.to_s"],
                                           lab.ts_s)
        for base in (CTRL_L, CTRL_R):
            P[:, base + C_NUM:base + C_NUM + 3] = num
            P[:, base + C_DEN:base + C_DEN + 3] = den
        return
    known = sorted(set(BATCH_ALIASES) | set(PARAM_NAMES))
    raise ParameterError(
        name, values[0], "is not a batch parameter of this configuration (for lab.* values the "
        f"mode must use that value's default signal/controller); known names: {known[:12]}...")
