"""ev3drive: the EV3 drive-wheel modelling and control lab, without MATLAB or Simulink.

The package's folders are the stages of the lab, and data flows one way through them::

    model -> io -> sim -> specs -> ident | design -> analysis | validate -> lab -> plots
          -> report -> export -> brick -> apps

(``tests/test_layers.py`` keeps every import going down that list.)

Only the names in ``__all__`` are the public API. They are imported on first use (PEP 562), so
``import ev3drive`` and the command line start quickly; ``from ev3drive import simulate`` works
as usual.
"""

from __future__ import annotations

import importlib
from typing import Any

from ev3drive._deprecated import aliases

#: The one source of the version: pyproject.toml reads it (``dynamic``, setuptools ``attr``).
__version__ = "0.1.0"

# public name -> module that defines it ("module:attribute" where the names differ: a function
# called like its module, such as verify.verify, would be shadowed by the submodule itself)
_EXPORTS: dict[str, str] = {
    "Ev3DriveError": "errors",
    "ParameterError": "errors",
    "LAB_ALIASES": "model.params",
    "BatteryParams": "model.params",
    "BodyParams": "model.params",
    "DisturbanceParams": "model.params",
    "FirmwareParams": "model.params",
    "LabParams": "model.params",
    "ModelRanges": "model.params",
    "MotorParams": "model.params",
    "Push": "model.params",
    "RobotParams": "model.params",
    "SensorParams": "model.params",
    "default_robot": "model.params",
    "load_param_file": "io.paramfile",
    "Signal": "model.signals",
    "square_wave": "model.signals",
    "triangle_wave": "model.signals",
    "ramp": "model.signals",
    "step": "model.signals",
    "DiscreteController": "model.controllers",
    "direct_voltage": "model.controllers",
    "proportional": "model.controllers",
    "discrete_tf": "model.controllers",
    "open_loop_inverse": "model.controllers",
    "SimConfig": "sim.config",
    "simulate": "sim.run",
    "simulate_batch": "sim.run",
    "mode_from_switches": "sim.config",
    "SimResult": "sim.results",
    "BatchResult": "sim.results",
    "IdentData": "ident.data",
    "read_log": "ident.logs",
    "write_log": "ident.logs",
    "identify": "ident.fit",
    "compare_by_hand": "ident.fit",
    "fit_wheel": "ident.fit",
    "fit_shared": "ident.fit",
    "simulate_model": "ident.response",
    "fit_percent": "ident.response",
    "zoh_coefficients": "model.motor",
    "IdentResult": "ident.fit",
    "WheelFit": "ident.fit",
    "SharedFit": "ident.fit",
    "CompareResult": "ident.fit",
    "run_sweep": "ident.sweep",
    "SweepResult": "ident.sweep",
    "SweepPoint": "ident.sweep",
    "explain_mismatch": "ident.mismatch",
    "calibrate_log": "ident.calibrate",
    "Calibration": "ident.calibrate",
    "calibrate_logs": "ident.calibrate",
    "calibrate_and_cross_validate": "ident.crossval",
    "CrossValidation": "ident.crossval",
    "replay_fidelity": "ident.fidelity",
    "Fidelity": "ident.fidelity",
    "MismatchReport": "ident.mismatch",
    "OpenLoopDesign": "design.openloop",
    "FeasibleInterval": "design.proportional",
    "Bound": "design.proportional",
    "KcCheck": "design.proportional",
    "PointCheck": "design.proportional",
    "RECOMMENDATION_RULE": "design.proportional",
    "ol_controller": "design.openloop",
    "design_open_loop": "design.openloop",
    "feasible_kc_interval": "design.proportional",
    "check_kc": "design.proportional",
    "recommend_kc": "design.proportional",
    "spec_headroom": "design.proportional",
    "Headroom": "design.proportional",
    "FeedbackSpecs": "model.params",
    "CommandResponse": "model.loop",
    "command_response": "model.loop",
    "peak_command_pct": "model.loop",
    "ramp_error_deg": "model.loop",
    "stability_limit_kc": "model.loop",
    "saturation_limit_kc": "design.proportional",
    "Margins": "model.loop",
    "FeedbackAnalysis": "model.loop",
    "FeedbackDesign": "design.proportional",
    "TsStudyRow": "design.proportional",
    "RootLocus": "analysis.locus",
    "analyze_feedback": "model.loop",
    "design_feedback": "design.proportional",
    "ts_study": "design.proportional",
    "root_locus": "analysis.locus",
    "kc_for_pole": "analysis.locus",
    "OpenLoopStepFamily": "analysis.openloop",
    "StepCase": "analysis.openloop",
    "RelativeSensitivityTFs": "analysis.openloop",
    "ol_step_family": "analysis.openloop",
    "relative_sensitivity_tfs": "analysis.openloop",
    "ol_step_response": "analysis.symbolic",
    "ol_relative_sensitivities": "analysis.symbolic",
    "cl_relative_sensitivities": "analysis.symbolic",
    "compare_sensitivities": "analysis.symbolic",
    "open_loop_derivation": "analysis.derivations",
    "closed_loop_derivation": "analysis.derivations",
    "design_bundle": "analysis.derivations",
    "SpecCheck": "specs.judge",
    "Verification": "validate.verify",
    "RobustnessResult": "validate.verify",
    "make_controller": "validate.verify",
    "verify_controller": "validate.verify",
    "verify_robustness": "validate.verify",
    "sample_robots": "validate.verify",
    "ModelComparison": "validate.detailed_vs_linear",
    "PathStudy": "validate.detailed_vs_linear",
    "compare_with_model": "validate.detailed_vs_linear",
    "path_study": "validate.detailed_vs_linear",
    "LabState": "lab.state",
    "open_lab": "lab.recording",
    "record_identification": "lab.recording",
    "record_design": "lab.recording",
    "build_lab_report": "report.build",
    "LabReport": "report.build",
    "WorkshopOutcome": "apps.workshop",
    "run_workshop": "apps.workshop",
    "run_lab_workshop": "apps.workshop",
    "SampledLoop": "model.loop",
    "LAB_MODEL_BOX": "model.params",
    "judge_linear": "specs.judge",
    "judge_robot": "specs.judge",
    "SCOPE_NOTE": "specs.judge",
    "motor_tf": "model.motor",
    "motor_tf_zoh": "model.motor",
    "discretise": "design.families",
    "family_from_box": "design.families",
    "ProportionalDesign": "design.families",
    "LeadLagDesign": "design.families",
    "PIDesign": "design.families",
    "PIDDesign": "design.families",
    "TwoDOFDesign": "design.families",
    "certify_box": "design.certify",
    "Certificate": "design.certify",
    "optimise_family": "design.optimise",
    "Optimum": "design.optimise",
    "feasible_region": "design.region",
    "FeasibleRegion": "design.region",
    "SyncDesign": "design.sync",
    "design_sync": "design.sync",
}

__all__ = ["__version__", *_EXPORTS]

# old public names, served with a DeprecationWarning for one release (not in __all__)
_renamed = aliases(__name__, {
    "certify": "design.certify:certify_box",
    "fidelity": "ident.fidelity:replay_fidelity",
    "optimise": "design.optimise:optimise_family",
})


def __getattr__(name: str) -> Any:
    target = _EXPORTS.get(name)
    if target is None:
        return _renamed(name)
    module, _, attr = target.partition(":")
    value = getattr(importlib.import_module(f".{module}", __name__), attr or name)
    globals()[name] = value  # cache: later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
