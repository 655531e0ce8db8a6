"""The compiled loop's outputs by name: its trace channels and its per-run summary entries.

Their own module, without numba, so that a :class:`~ev3drive.sim.results.SimResult` loads (in a
figure process, say) without the compiler; :mod:`ev3drive.sim.engine` writes them in this order.
"""

from __future__ import annotations

__all__ = ["CHANNELS", "N_CH", "N_SUM", "SUMMARY"]

#: Trace channels, in column order.
CHANNELS = (
    "ref_left_deg", "ref_right_deg",
    "controller_left_pct", "controller_right_pct",
    "command_left_pct", "command_right_pct",
    "angle_left_deg", "angle_right_deg",
    "model_angle_left_deg", "model_angle_right_deg",
    "x_m", "y_m", "heading_deg",
    "voltage_left_v", "voltage_right_v", "battery_v",
)
N_CH = len(CHANNELS)

#: Per-run summary entries, computed in the loop so a large batch need not keep traces.
SUMMARY = (
    "max_abs_controller_left_pct", "max_abs_controller_right_pct",
    "first_saturation_left_s", "first_saturation_right_s",
    "max_abs_error_left_deg", "max_abs_error_right_deg",
    "rms_error_left_deg", "rms_error_right_deg",
    "final_x_m", "final_y_m", "final_heading_deg", "diverged",
    "mean_error_left_deg", "mean_error_right_deg",
    # settling window (t >= settle_window_start_s): extremes of the angle error ref - measured
    # and the number of direction reversals of the measured angle (NaN / 0 when disabled)
    "settle_error_min_left_deg", "settle_error_min_right_deg",
    "settle_error_max_left_deg", "settle_error_max_right_deg",
    "settle_reversals_left", "settle_reversals_right",
    # divergence (NaN when the run did not diverge): the time of the first implausible state,
    # its wheel (0 left, 1 right, -1 the body), which state (DIVERGED_STATES) and its value
    "diverged_at_s", "diverged_wheel", "diverged_state", "diverged_value",
)
N_SUM = len(SUMMARY)
