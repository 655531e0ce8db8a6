"""The flat parameter vector's layout is generated from name tuples; the offsets follow it."""

from __future__ import annotations

from ev3drive.model import layout
from ev3drive.model.controllers import MAX_COEFFS


def test_every_offset_equals_the_index_of_its_name() -> None:
    for const, name in layout.OFFSETS.items():
        value = getattr(layout, const)
        assert type(value) is int, const  # numba freezes plain ints as compile-time constants
        assert value == layout.PARAM_NAMES.index(name), (const, name)


def test_motor_block_offsets_and_sizes() -> None:
    for side, base in (("left", layout.LEFT), ("right", layout.RIGHT)):
        for const, field in (("M_R", "resistance_ohm"), ("M_L", "inductance_h"),
                             ("M_KE", "ke_v_s_rad"), ("M_ETA", "gear_efficiency"),
                             ("M_J", "inertia_kg_m2"), ("M_BV", "viscous_n_m_s_rad"),
                             ("M_TC", "coulomb_n_m"), ("M_WS", "friction_smoothing_rad_s"),
                             ("M_BL", "backlash_deg"), ("M_K", "gear_stiffness_n_m_rad"),
                             ("M_C", "gear_damping_n_m_s_rad")):
            assert base + getattr(layout, const) == layout.PARAM_NAMES.index(
                f"robot.{side}.{field}")
    assert layout.RIGHT - layout.LEFT == layout.NM == 14
    assert layout.P_SIZE == len(layout.PARAM_NAMES)
    assert len(set(layout.PARAM_NAMES)) == layout.P_SIZE
    assert layout.N_COEFFS == MAX_COEFFS == 8
    # input, n_num, n_den, num[8], den[8], aw_beta, n_ff, ff[8]
    assert layout.CTRL_SIZE == 5 + 3 * MAX_COEFFS
    assert layout.PARAM_NAMES[layout.CTRL_R + layout.C_FF + 7] == "controller_right.ff7"
    assert layout.PARAM_NAMES[layout.CTRL_L + layout.C_AW] == "controller_left.aw_beta"
    assert layout.PARAM_NAMES[layout.CTRL_L + layout.C_NFF] == "controller_left.n_ff"
    assert layout.CTRL_R - layout.CTRL_L == layout.CTRL_SIZE
    assert layout.PARAM_NAMES[layout.CTRL_L + layout.C_NUM] == "controller_left.num0"
    assert layout.PARAM_NAMES[layout.CTRL_R + layout.C_DEN + 7] == "controller_right.den7"
    for i, sig in enumerate(layout.SIGNALS):
        for j, f in enumerate(layout.SIGNAL_FIELDS):
            assert layout.PARAM_NAMES[layout.SIG_BASE + i * layout.SIG_SIZE + j] == f"{sig}.{f}"
