"""One student's lab: which robot, which identified model and box, which chosen controller,
the report's title block (:mod:`ev3drive.lab.state`), and the one resolution of "which model,
which controller, which conditions" every command asks (:func:`resolve`), from the user's
files (:mod:`~ev3drive.lab.files`: ranges, designs, controllers; :mod:`~ev3drive.lab.runconfig`:
the simulator's configuration) and :class:`~ev3drive.lab.controller.Controller`, a controller as
the user gave it."""

from ev3drive.lab.controller import Controller
from ev3drive.lab.files import (
    ControllerFile,
    NotAControllerFile,
    read_controller_file,
    read_design_file,
    read_ranges_file,
)
from ev3drive.lab.resolution import LEVELS, Resolution, Sourced, resolve
from ev3drive.lab.runconfig import build_config
from ev3drive.lab.state import (
    LAB_FILE,
    SCHEMA_VERSION,
    LabState,
    file_digest,
    find_lab,
    init_lab,
    load_lab,
    migrate,
    model_digest,
    record_choice,
    update_lab,
)

__all__ = ["LAB_FILE", "LEVELS", "SCHEMA_VERSION", "Controller", "ControllerFile", "LabState",
           "NotAControllerFile", "Resolution", "Sourced", "build_config", "file_digest",
           "find_lab", "init_lab", "load_lab", "migrate", "model_digest",
           "read_controller_file", "read_design_file", "read_ranges_file", "record_choice",
           "resolve", "update_lab"]
