"""The flat parameter vector's layout is generated from name tuples; the offsets follow it."""

from __future__ import annotations

from ev3drive.model import plant
from ev3drive.model.controllers import MAX_COEFFS


def test_every_offset_equals_the_index_of_its_name() -> None:
    for const, name in plant.OFFSETS.items():
        value = getattr(plant, const)
        assert type(value) is int, const  # numba freezes plain ints as compile-time constants
        assert value == plant.PARAM_NAMES.index(name), (const, name)


def test_motor_block_offsets_and_sizes() -> None:
    for side, base in (("left", plant.LEFT), ("right", plant.RIGHT)):
        for const, field in (("M_R", "resistance_ohm"), ("M_L", "inductance_h"),
                             ("M_KE", "ke_v_s_rad"), ("M_ETA", "gear_efficiency"),
                             ("M_J", "inertia_kg_m2"), ("M_BV", "viscous_n_m_s_rad"),
                             ("M_TC", "coulomb_n_m"), ("M_WS", "friction_smoothing_rad_s"),
                             ("M_BL", "backlash_deg"), ("M_K", "gear_stiffness_n_m_rad"),
                             ("M_C", "gear_damping_n_m_s_rad")):
            assert base + getattr(plant, const) == plant.PARAM_NAMES.index(
                f"robot.{side}.{field}")
    assert plant.RIGHT - plant.LEFT == plant.NM == 14
    assert plant.P_SIZE == len(plant.PARAM_NAMES)
    assert len(set(plant.PARAM_NAMES)) == plant.P_SIZE
    assert plant.N_COEFFS == MAX_COEFFS == 8
    # input, n_num, n_den, num[8], den[8], aw_beta, n_ff, ff[8]
    assert plant.CTRL_SIZE == 5 + 3 * MAX_COEFFS
    assert plant.PARAM_NAMES[plant.CTRL_R + plant.C_FF + 7] == "controller_right.ff7"
    assert plant.PARAM_NAMES[plant.CTRL_L + plant.C_AW] == "controller_left.aw_beta"
    assert plant.PARAM_NAMES[plant.CTRL_L + plant.C_NFF] == "controller_left.n_ff"
    assert plant.CTRL_R - plant.CTRL_L == plant.CTRL_SIZE
    assert plant.PARAM_NAMES[plant.CTRL_L + plant.C_NUM] == "controller_left.num0"
    assert plant.PARAM_NAMES[plant.CTRL_R + plant.C_DEN + 7] == "controller_right.den7"
    for i, sig in enumerate(plant.SIGNALS):
        for j, f in enumerate(plant.SIGNAL_FIELDS):
            assert plant.PARAM_NAMES[plant.SIG_BASE + i * plant.SIG_SIZE + j] == f"{sig}.{f}"
