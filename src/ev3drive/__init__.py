"""ev3drive: the EV3 drive-wheel modelling and control lab, without MATLAB or Simulink.

The data flows one way::

    params -> plant + signals + controllers -> sim -> ident / design -> analysis / verify
           -> plots -> report, cli, studio

Only the names in ``__all__`` are the public API. They are imported on first use (PEP 562), so
``import ev3drive`` and the command line start quickly; ``from ev3drive import simulate`` works
as usual.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> module that defines it ("module:attribute" where the names differ: a function
# called like its module, such as verify.verify, would be shadowed by the submodule itself)
_EXPORTS: dict[str, str] = {
    # errors and parameters
    "Ev3DriveError": "errors", "ParameterError": "errors",
    "LAB_ALIASES": "params", "BatteryParams": "params", "BodyParams": "params",
    "DisturbanceParams": "params", "FirmwareParams": "params", "LabParams": "params",
    "ModelRanges": "params", "MotorParams": "params", "Push": "params",
    "RobotParams": "params", "SensorParams": "params", "default_robot": "params",
    "load_param_file": "paramfile",
    # signals and controllers
    "Signal": "signals", "square_wave": "signals", "triangle_wave": "signals",
    "ramp": "signals", "step": "signals",
    "DiscreteController": "controllers", "direct_voltage": "controllers",
    "proportional": "controllers", "discrete_tf": "controllers",
    "open_loop_inverse": "controllers",
    # simulation
    "SimConfig": "sim", "simulate": "sim", "simulate_batch": "sim",
    "mode_from_switches": "sim", "SimResult": "results", "BatchResult": "results",
    # identification
    "IdentData": "logs", "read_log": "logs", "write_log": "logs",
    "identify": "ident", "compare_by_hand": "ident:compare", "fit_wheel": "ident",
    "fit_shared": "ident",
    "simulate_model": "ident", "zoh_coefficients": "ident", "fit_percent": "ident",
    "IdentResult": "ident", "WheelFit": "ident", "SharedFit": "ident",
    "CompareResult": "ident",
    "run_sweep": "sweep", "SweepResult": "sweep", "SweepPoint": "sweep",
    "explain_mismatch": "mismatch", "MismatchReport": "mismatch",
    # design and analysis
    "OpenLoopDesign": "design", "FeasibleInterval": "design", "Bound": "design",
    "KcCheck": "design", "PointCheck": "design", "RECOMMENDATION_RULE": "design",
    "ol_controller": "design", "design_open_loop": "design",
    "feasible_kc_interval": "design", "check_kc": "design", "recommend_kc": "design",
    "FeedbackSpecs": "feedback", "CommandResponse": "feedback",
    "command_response": "feedback", "peak_command_pct": "feedback",
    "ramp_error_deg": "feedback", "stability_limit_kc": "feedback",
    "saturation_limit_kc": "feedback",
    "Margins": "analysis", "FeedbackAnalysis": "analysis", "FeedbackDesign": "analysis",
    "TsStudyRow": "analysis", "RootLocus": "analysis", "loop_margins": "analysis",
    "analyze_feedback": "analysis", "design_feedback": "analysis", "ts_study": "analysis",
    "root_locus": "analysis",
    "OpenLoopStepFamily": "openloop", "StepCase": "openloop",
    "RelativeSensitivityTFs": "openloop", "ol_step_family": "openloop",
    "relative_sensitivity_tfs": "openloop",
    "ol_step_response": "symbolic", "ol_relative_sensitivities": "symbolic",
    "cl_relative_sensitivities": "symbolic", "compare_sensitivities": "symbolic",
    "open_loop_derivation": "derivations", "closed_loop_derivation": "derivations",
    "design_bundle": "derivations",
    # validation and the whole lab
    "SpecCheck": "verify", "Verification": "verify", "RobustnessResult": "verify",
    "make_controller": "verify", "verify_controller": "verify:verify",
    "verify_robustness": "verify",
    "sample_robots": "verify",
    "ModelComparison": "compare", "PathStudy": "compare", "compare_with_model": "compare",
    "path_study": "compare",
    "WorkshopOutcome": "workshop", "run_workshop": "workshop",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    target = _EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'ev3drive' has no attribute {name!r}")
    module, _, attr = target.partition(":")
    value = getattr(importlib.import_module(f".{module}", __name__), attr or name)
    globals()[name] = value  # cache: later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
