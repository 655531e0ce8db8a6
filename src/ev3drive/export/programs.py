"""One entry point per target: the files of a program set and writing them without leftovers."""

from __future__ import annotations

import json
from pathlib import Path

from ev3drive.errors import ParameterError
from ev3drive.export.c_target import c_programs
from ev3drive.export.python_targets import ev3dev_programs, pybricks_programs
from ev3drive.export.spec import TARGETS, ExportSpec
from ev3drive.io.output import staged_output

__all__ = ["programs", "write_programs", "MANIFEST"]

#: The manifest written beside the programs (provenance, file list, how to run).
MANIFEST = "export.json"

_RUN = {
    "pybricks": ["copy the folder to the brick (Pybricks VS Code extension) and run "
                 "ident_test.py, then control_loop.py", "logs: ident.csv, control.csv",
                 "loop_probe.py (the wheels held still) logs probe.csv: `ev3drive verify "
                 "--timing replay:probe.csv`"],
    "ev3dev": ["scp *.py robot@ev3dev.local: ; ssh robot@ev3dev.local python3 ident_test.py ; "
               "python3 control_loop.py", "logs: ident.csv, control.csv",
               "python3 loop_probe.py (the wheels held still) logs probe.csv: `ev3drive verify "
               "--timing replay:probe.csv`"],
    "c": ["make (on the brick, or with an arm-linux-gnueabi cross compiler); ./ident_test ; "
          "./control_loop", "logs: ident.csv, control.csv"],
}


def programs(spec: ExportSpec, target: str) -> dict[str, str]:
    """Return ``{file name: text}`` of ``target``'s programs for ``spec`` (with the manifest)."""
    if target == "pybricks":
        files = pybricks_programs(spec)
    elif target == "ev3dev":
        files = ev3dev_programs(spec)
    elif target == "c":
        files = c_programs(spec)
    else:
        raise ParameterError("--target", target, f"must be one of {list(TARGETS)}")
    manifest = {"kind": "ev3drive.export", "target": target, "files": sorted(files),
                "run": _RUN[target], **spec.provenance()}
    files[MANIFEST] = json.dumps(manifest, indent=2, sort_keys=True, allow_nan=False) + "\n"
    return files


def write_programs(spec: ExportSpec, target: str, out_dir: str | Path) -> list[Path]:
    """Write ``target``'s programs into ``out_dir`` (all or nothing); return the paths."""
    files = programs(spec, target)
    out = Path(out_dir)
    with staged_output(out, owner="export") as stage:
        for name, text in files.items():
            (stage / name).write_text(text)
    return [out / name for name in sorted(files)]
