"""The flat parameter vector the compiled engine reads, packed from a :class:`SimConfig`.

The vector's layout is :data:`ev3drive.model.layout.PARAM_NAMES`; :func:`pack_params` fills it
from a validated configuration (defaults resolved) and :func:`pushes_array` gives the
disturbance pushes as the engine's (start, duration, left, right) rows.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ev3drive.model.layout import (
    C_AW,
    C_DEN,
    C_FF,
    C_NFF,
    C_NUM,
    CTRL_L,
    CTRL_R,
    P_SIZE,
    PARAM_NAMES,
    SIG_REF_L,
    SIG_REF_R,
    SIG_SIZE,
    SIG_TEST_L,
    SIG_TEST_R,
)
from ev3drive.model.params import MotorParams
from ev3drive.sim.config import SimConfig

__all__ = ["PARAM_INDEX", "pack_params", "pushes_array"]

#: Position of each of :data:`~ev3drive.model.layout.PARAM_NAMES` in the packed vector.
PARAM_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}
_MOTOR_FIELDS = tuple(f.name for f in dataclasses.fields(MotorParams))
_GROUP_FIELDS = {
    g: tuple(n.split(".")[2] for n in PARAM_NAMES if n.startswith(f"robot.{g}."))
    for g in ("battery", "firmware", "body", "sensors")
}


def pushes_array(config: SimConfig) -> np.ndarray:
    """The disturbance pushes as rows (start s, duration s, left N m, right N m), (0, 4) if none."""
    pushes = config.robot.disturbance.pushes
    if not pushes:
        return np.zeros((0, 4))
    return np.array([[p.start_s, p.duration_s, p.left_n_m, p.right_n_m] for p in pushes],
                    dtype=float)


def pack_params(config: SimConfig) -> np.ndarray:
    """Return the flat parameter vector the compiled engine reads (see ``layout.PARAM_NAMES``)."""
    p = np.zeros(P_SIZE)
    idx = PARAM_INDEX
    robot = config.robot
    for side in ("left", "right"):
        motor = getattr(robot, side)
        for f in _MOTOR_FIELDS:
            p[idx[f"robot.{side}.{f}"]] = getattr(motor, f)
    for group, names in _GROUP_FIELDS.items():
        obj = getattr(robot, group)
        for f in names:
            p[idx[f"robot.{group}.{f}"]] = float(getattr(obj, f))
    lab = config.lab
    p[idx["lab.ts_s"]] = lab.ts_s
    p[idx["lab.km"]] = lab.km
    p[idx["lab.tm_s"]] = lab.tm_s
    p[idx["disturbance"]] = 1.0 if config.disturbance else 0.0
    p[idx["disturbance_scale"]] = 1.0
    p[idx["delay_samples"]] = config.delay_samples
    p[idx["substeps"]] = config.n_substeps
    p[idx["error_window_start_s"]] = config.error_window_start_s
    p[idx["settle_window_start_s"]] = config.settle_window_start_s
    p[idx["sync.kp"]] = config.sync_kp
    p[idx["sync.ki"]] = config.sync_ki
    refs, tests = config.references(), config.test_signals()
    for base, sig in zip((SIG_REF_L, SIG_REF_R, SIG_TEST_L, SIG_TEST_R), (*refs, *tests),
                         strict=True):
        p[base:base + SIG_SIZE] = (sig.code, sig.amplitude, sig.freq_hz, sig.start_s,
                                   sig.hold_s)
    for base, c in zip((CTRL_L, CTRL_R), config.controllers(), strict=True):
        p[base] = c.input_code
        p[base + 1] = len(c.num)
        p[base + 2] = len(c.den)
        p[base + C_NUM:base + C_NUM + len(c.num)] = c.num
        p[base + C_DEN:base + C_DEN + len(c.den)] = c.den
        p[base + C_AW] = c.aw_beta
        p[base + C_NFF] = len(c.ff_num)
        p[base + C_FF:base + C_FF + len(c.ff_num)] = c.ff_num
    return p
