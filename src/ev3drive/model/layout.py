"""The flat parameter vector the compiled simulator reads: its names and integer offsets.

Every entry of ``p`` (:data:`PARAM_NAMES`) and the offset constants the compiled code indexes it
with. The layout is generated from the field-name tuples below; every offset constant is
looked up in it by name, so adding a field cannot leave a hand-numbered offset behind. The
constants are plain module-level ints, which numba freezes into the compiled code of the
modules that import them (:mod:`ev3drive.model.plant`, :mod:`ev3drive.sim.engine`).

Its own module, without numba, so that what only describes a run (``SimConfig``, a
``SimResult`` unpickled by a figure process) loads without the compiler.
"""

from __future__ import annotations

__all__ = ["BD_B", "BD_IZ", "BD_JW", "BD_M", "BD_ROLL", "BD_RW", "B_DIS", "B_RB", "B_VOC",
           "CONTROLLER_FIELDS", "CTRL_BASE", "CTRL_L", "CTRL_R", "CTRL_SIZE", "C_AW", "C_DEN",
           "C_FF", "C_NFF", "C_NUM", "DELAY", "DIST_ON", "DIST_SCALE", "ERR_WINDOW", "F_INT",
           "F_LIM", "F_OFF", "F_SLOPE", "LEFT", "L_KM", "L_TM", "L_TS", "MOTOR_FIELDS", "M_BL",
           "M_BV", "M_C", "M_ETA", "M_J", "M_K", "M_KE", "M_L", "M_R", "M_REV", "M_TC", "M_TS",
           "M_VST", "M_WS", "NM", "N_COEFFS", "OFFSETS", "PARAM_NAMES", "P_SIZE", "RIGHT",
           "ROBOT_GROUP_FIELDS", "RUN_FIELDS", "SETTLE_WINDOW", "SIGNALS", "SIGNAL_FIELDS",
           "SIG_BASE", "SIG_REF_L", "SIG_REF_R", "SIG_SIZE", "SIG_TEST_L", "SIG_TEST_R",
           "SUBSTEPS", "SYNC_KI", "SYNC_KP", "S_QUANT", "S_RES", "TAIL_FIELDS"]

MOTOR_FIELDS = (
    "resistance_ohm", "inductance_h", "ke_v_s_rad", "gear_efficiency", "inertia_kg_m2",
    "viscous_n_m_s_rad", "coulomb_n_m", "friction_smoothing_rad_s", "backlash_deg",
    "gear_stiffness_n_m_rad", "gear_damping_n_m_s_rad",
    # stick-slip (0: off, the smoothed Coulomb friction above), direction asymmetry
    "static_friction_n_m", "stribeck_speed_rad_s", "reverse_gain",
)
ROBOT_GROUP_FIELDS = {
    "battery": ("open_circuit_v", "internal_resistance_ohm", "discharge_v_per_a_s"),
    "firmware": ("pwm_offset_pct", "pwm_slope", "command_limit_pct"),
    "body": ("mass_kg", "wheel_radius_m", "half_track_m", "yaw_inertia_kg_m2",
             "wheel_inertia_kg_m2", "rolling_load_n_m",
             # centre-of-mass offset, caster friction, tyre slip (model/body.py)
             "com_offset_m", "com_angle_rad", "caster_distance_m", "caster_friction_n",
             "tyre_friction_coeff"),
    "sensors": ("encoder_resolution_deg", "quantise"),
}
RUN_FIELDS = ("lab.ts_s", "lab.km", "lab.tm_s", "disturbance", "disturbance_scale",
              "delay_samples", "substeps")
#: The four signals (reference left/right, test left/right) and the slots of each.
SIGNALS = ("reference_left", "reference_right", "test_left", "test_right")
SIGNAL_FIELDS = ("code", "amplitude", "freq_hz", "start_s", "hold_s")
#: Coefficient slots per controller polynomial (numerator and denominator, 8 each).
N_COEFFS = 8
CONTROLLER_FIELDS = ("input", "n_num", "n_den", *(f"num{i}" for i in range(N_COEFFS)),
                     *(f"den{i}" for i in range(N_COEFFS)),
                     # anti-windup weight and the feedforward numerator on the reference
                     # (DiscreteController.aw_beta, .ff_num); zeros leave the law unchanged
                     "aw_beta", "n_ff", *(f"ff{i}" for i in range(N_COEFFS)))
#: Entries after the controllers, in order. ``sync.kp``/``sync.ki``: the wheel synchronisation
#: layer (cross-coupling of the error difference, :mod:`ev3drive.design.sync`); 0 is off.
TAIL_FIELDS = ("error_window_start_s", "robot.firmware.integer_command",
               "settle_window_start_s", "sync.kp", "sync.ki")


def _param_names() -> tuple[str, ...]:
    names: list[str] = []
    for side in ("left", "right"):
        names += [f"robot.{side}.{f}" for f in MOTOR_FIELDS]
    for group, fields in ROBOT_GROUP_FIELDS.items():
        names += [f"robot.{group}.{f}" for f in fields]
    names += list(RUN_FIELDS)
    for sig in SIGNALS:
        names += [f"{sig}.{f}" for f in SIGNAL_FIELDS]
    for side in ("left", "right"):
        names += [f"controller_{side}.{f}" for f in CONTROLLER_FIELDS]
    names += list(TAIL_FIELDS)
    if len(set(names)) != len(names):
        raise AssertionError("duplicate parameter names")
    return tuple(names)


#: Name of every entry of the flat parameter vector, in order.
PARAM_NAMES = _param_names()
_OFFSET = {name: i for i, name in enumerate(PARAM_NAMES)}
P_SIZE = len(PARAM_NAMES)

# offsets within a motor's block, and the two blocks
M_R = MOTOR_FIELDS.index("resistance_ohm")
M_L = MOTOR_FIELDS.index("inductance_h")
M_KE = MOTOR_FIELDS.index("ke_v_s_rad")
M_ETA = MOTOR_FIELDS.index("gear_efficiency")
M_J = MOTOR_FIELDS.index("inertia_kg_m2")
M_BV = MOTOR_FIELDS.index("viscous_n_m_s_rad")
M_TC = MOTOR_FIELDS.index("coulomb_n_m")
M_WS = MOTOR_FIELDS.index("friction_smoothing_rad_s")
M_BL = MOTOR_FIELDS.index("backlash_deg")
M_K = MOTOR_FIELDS.index("gear_stiffness_n_m_rad")
M_C = MOTOR_FIELDS.index("gear_damping_n_m_s_rad")
M_TS = MOTOR_FIELDS.index("static_friction_n_m")
M_VST = MOTOR_FIELDS.index("stribeck_speed_rad_s")
M_REV = MOTOR_FIELDS.index("reverse_gain")
NM = len(MOTOR_FIELDS)
LEFT = _OFFSET["robot.left.resistance_ohm"]
RIGHT = _OFFSET["robot.right.resistance_ohm"]
B_VOC = _OFFSET["robot.battery.open_circuit_v"]
B_RB = _OFFSET["robot.battery.internal_resistance_ohm"]
B_DIS = _OFFSET["robot.battery.discharge_v_per_a_s"]
F_OFF = _OFFSET["robot.firmware.pwm_offset_pct"]
F_SLOPE = _OFFSET["robot.firmware.pwm_slope"]
F_LIM = _OFFSET["robot.firmware.command_limit_pct"]
BD_M = _OFFSET["robot.body.mass_kg"]
BD_RW = _OFFSET["robot.body.wheel_radius_m"]
BD_B = _OFFSET["robot.body.half_track_m"]
BD_IZ = _OFFSET["robot.body.yaw_inertia_kg_m2"]
BD_JW = _OFFSET["robot.body.wheel_inertia_kg_m2"]
BD_ROLL = _OFFSET["robot.body.rolling_load_n_m"]
S_RES = _OFFSET["robot.sensors.encoder_resolution_deg"]
S_QUANT = _OFFSET["robot.sensors.quantise"]
L_TS = _OFFSET["lab.ts_s"]
L_KM = _OFFSET["lab.km"]
L_TM = _OFFSET["lab.tm_s"]
DIST_ON = _OFFSET["disturbance"]
DIST_SCALE = _OFFSET["disturbance_scale"]
DELAY = _OFFSET["delay_samples"]
SUBSTEPS = _OFFSET["substeps"]
# four signals, each (code, amplitude, freq_hz, start_s, hold_s)
SIG_SIZE = len(SIGNAL_FIELDS)
SIG_BASE = _OFFSET["reference_left.code"]
SIG_REF_L = _OFFSET["reference_left.code"]
SIG_REF_R = _OFFSET["reference_right.code"]
SIG_TEST_L = _OFFSET["test_left.code"]
SIG_TEST_R = _OFFSET["test_right.code"]
# two controllers, each (input code, n_num, n_den, num[8], den[8])
CTRL_SIZE = len(CONTROLLER_FIELDS)
CTRL_BASE = _OFFSET["controller_left.input"]
CTRL_L = _OFFSET["controller_left.input"]
CTRL_R = _OFFSET["controller_right.input"]
C_NUM = CONTROLLER_FIELDS.index("num0")  # offsets within a controller block
C_DEN = CONTROLLER_FIELDS.index("den0")
C_AW = CONTROLLER_FIELDS.index("aw_beta")
C_NFF = CONTROLLER_FIELDS.index("n_ff")
C_FF = CONTROLLER_FIELDS.index("ff0")
ERR_WINDOW = _OFFSET["error_window_start_s"]  # error statistics start here (s)
F_INT = _OFFSET["robot.firmware.integer_command"]  # 1: the command is rounded to an integer %
SETTLE_WINDOW = _OFFSET["settle_window_start_s"]  # settling statistics from here (s); inf: off
SYNC_KP = _OFFSET["sync.kp"]  # %/deg on (e_L - e_R), added to the left, taken from the right
SYNC_KI = _OFFSET["sync.ki"]  # %/(deg s) on the running sum of (e_L - e_R) Ts

#: Every offset constant above and the parameter it points at (tested against PARAM_NAMES).
OFFSETS: dict[str, str] = {
    "LEFT": "robot.left.resistance_ohm", "RIGHT": "robot.right.resistance_ohm",
    "B_VOC": "robot.battery.open_circuit_v", "B_RB": "robot.battery.internal_resistance_ohm",
    "B_DIS": "robot.battery.discharge_v_per_a_s",
    "F_OFF": "robot.firmware.pwm_offset_pct", "F_SLOPE": "robot.firmware.pwm_slope",
    "F_LIM": "robot.firmware.command_limit_pct", "BD_M": "robot.body.mass_kg",
    "BD_RW": "robot.body.wheel_radius_m", "BD_B": "robot.body.half_track_m",
    "BD_IZ": "robot.body.yaw_inertia_kg_m2", "BD_JW": "robot.body.wheel_inertia_kg_m2",
    "BD_ROLL": "robot.body.rolling_load_n_m", "S_RES": "robot.sensors.encoder_resolution_deg",
    "S_QUANT": "robot.sensors.quantise", "L_TS": "lab.ts_s", "L_KM": "lab.km",
    "L_TM": "lab.tm_s", "DIST_ON": "disturbance", "DIST_SCALE": "disturbance_scale",
    "DELAY": "delay_samples", "SUBSTEPS": "substeps", "SIG_BASE": "reference_left.code",
    "SIG_REF_L": "reference_left.code", "SIG_REF_R": "reference_right.code",
    "SIG_TEST_L": "test_left.code", "SIG_TEST_R": "test_right.code",
    "CTRL_BASE": "controller_left.input", "CTRL_L": "controller_left.input",
    "CTRL_R": "controller_right.input", "ERR_WINDOW": "error_window_start_s",
    "F_INT": "robot.firmware.integer_command", "SETTLE_WINDOW": "settle_window_start_s",
    "SYNC_KP": "sync.kp", "SYNC_KI": "sync.ki",
}
