"""What a stage records in the lab: the identified model and the chosen designs.

The one writer of ``lab.toml``'s ``[model]`` (:func:`record_model`, behind ``identify`` and
``identify --sweep``) and of a proportional design's choice (:func:`record_p_design`, behind
``design --save``), and the same steps from Python (:func:`open_lab`,
:func:`record_identification`, :func:`record_design`), so that a notebook and the command line
leave the same lab.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path
from typing import Any

from ev3drive.errors import ParameterError
from ev3drive.lab.files import read_ranges_file
from ev3drive.lab.state import (
    LAB_FILE,
    LabState,
    init_lab,
    load_lab,
    model_digest,
    now_text,
    record_choice,
    update_lab,
)
from ev3drive.model.params import ModelRanges

__all__ = ["open_lab", "record_design", "record_identification", "record_model",
           "record_p_design"]

LabLike = LabState | str | os.PathLike[str]


def _state(lab: LabLike) -> LabState:
    return lab if isinstance(lab, LabState) else load_lab(lab)


def open_lab(path: str | os.PathLike[str], *, robot_params: str | os.PathLike[str] | None = None,
             preset: str | None = None) -> LabState:
    """The lab in folder ``path``: read when it holds a ``lab.toml``, else started there (as
    ``ev3drive lab init``).

    Parameters
    ----------
    path : path
        The lab folder (created when needed).
    robot_params : path, optional
        A new lab's robot parameter file (copied in); refused for an existing lab, whose robot
        is already recorded.
    preset : str, optional
        A new lab's named robot (``lab`` or ``bench``); refused for an existing lab likewise.

    Returns
    -------
    LabState
        The lab as on disk.

    Raises
    ------
    ParameterError
        A robot given for a lab that exists, or ``path`` is a file.
    """
    folder = Path(path)
    if (folder / LAB_FILE).is_file():
        if robot_params is not None or preset is not None:
            raise ParameterError("robot_params" if robot_params is not None else "preset",
                                 str(robot_params or preset), f"{folder} already holds a lab "
                                 "with its robot (`ev3drive lab show` prints it)")
        return load_lab(folder)
    return init_lab(folder, robot_params=robot_params, preset=preset)


def record_model(state: LabState, path: Path, method: str, runs: str, *,
                 log: Path | None = None, flags: list[str] | None = None) -> str:
    """Record the box of the identification file ``path`` (ranges.json, identify.json) in the
    lab, with its provenance; the one writer of the lab's ``[model]``. A fit of a real ``log``
    records the log's SHA-256 and the fit's flags too (an empty list: every estimate
    supported), so a later stage can say what it builds on.

    Returns
    -------
    str
        The sentence saying what was recorded (and which choices it makes stale).
    """
    box, _ = read_ranges_file(path)
    try:
        rel = str(path.resolve().relative_to(state.root.resolve()))
    except ValueError:
        rel = str(path.resolve())
    digest = model_digest(box)
    when = now_text()

    extra: dict[str, Any] = {}
    if log is not None:
        extra = {"log_sha256": hashlib.sha256(Path(log).read_bytes()).hexdigest(),
                 "flags": list(flags or []), "supported": not flags}

    def change(doc: dict[str, Any]) -> None:
        doc["model"] = {**dataclasses.asdict(box), "file": rel, "method": method, "runs": runs,
                        "digest": digest, "date": when, **extra}
        stages = dict(doc.get("stages") or {})
        # the robot a simulated identification ran on (its calibration), to tell when the
        # robot changed after it
        stages["identify"] = {"digest": digest, "date": when,
                              "robot": str((doc.get("calibration") or {}).get("digest", ""))}
        doc["stages"] = stages

    new = update_lab(state.root, change)
    stale = [t for t in ("controller", "open_loop", "family") if new.stale(t)]
    return (f"recorded the model in {state.file} (Km0 = {box.km0:.4g}, box Km "
            f"{box.km_min:.4g}-{box.km_max:.4g}, Tm {box.tm_min_s:.4g}-{box.tm_max_s:.4g} s"
            + (f"; flags: {', '.join(flags)}" if flags else "") + ")"
            + (f"; the chosen {', '.join(stale)} predate it (stale): design again"
               if stale else ""))


def record_identification(lab: LabLike, sweep: Any) -> LabState:
    """Record a sweep's box as the lab's identified model, as ``ev3drive identify --sweep``
    does: its ``ranges.json`` into ``LAB/identify/``, then ``[model]`` with its provenance.

    Parameters
    ----------
    lab : LabState or path
        The lab (see :func:`open_lab`).
    sweep : SweepResult
        The sweep (:func:`ev3drive.run_sweep`) whose ranges become the lab's box.

    Returns
    -------
    LabState
        The lab as written; ``.model`` is the sweep's box. A design chosen before is now
        stale (:meth:`LabState.stale`).
    """
    state = _state(lab)
    if not getattr(sweep, "points", None):
        raise ParameterError("sweep", type(sweep).__name__, "is not a sweep with runs "
                             "(give the result of run_sweep)")
    path = sweep.write_ranges(state.root / "identify" / "ranges.json")
    record_model(state, path, "run_sweep (Python)",
                 f"sweep of {len(sweep.points)} runs: Vm "
                 + ",".join(sorted({f"{p.vm_pct:g}" for p in sweep.points}, key=float))
                 + " %, SqWaveFreq "
                 + ",".join(sorted({f"{p.freq_hz:.4g}" for p in sweep.points}, key=float))
                 + " Hz")
    return load_lab(state.root)


def record_p_design(root: str | os.PathLike[str], box: ModelRanges, *, kc: float | None,
                    to_s: float | None, set_by: str) -> LabState:
    """Record a proportional design chosen on ``box``: the gain ``kc`` (``[controller]``)
    and/or C_OL's ``to_s`` with the box's nominal Km0, Tm0 (``[open_loop]``), in one write."""
    choices: dict[str, dict[str, Any]] = {}
    if kc is not None:
        choices["controller"] = {"kc": float(kc)}
    if to_s is not None:
        choices["open_loop"] = {"km0": box.km0, "tm0_s": box.tm0_s, "to_s": float(to_s)}
    return record_choice(root, choices, set_by=set_by, model=box)


def record_design(lab: LabLike, *, kc: float | None = None, to_s: float | None = None
                  ) -> LabState:
    """Record a chosen design on the lab's identified model, as ``ev3drive design --save``
    does: the feedback gain, C_OL's filter time constant, or both.

    Parameters
    ----------
    lab : LabState or path
        The lab; it must hold an identified model (:func:`record_identification`).
    kc : float, optional
        The chosen gain Kc (%/deg), > 0.
    to_s : float, optional
        C_OL's filter time constant To (s), > 0; C_OL inverts the model's Km0, Tm0.

    Returns
    -------
    LabState
        The lab as written; ``workshop --out LAB`` then validates and reports this Kc.

    Raises
    ------
    ParameterError
        Neither given, a value that is not positive, or no model identified yet.
    """
    state = _state(lab)
    if kc is None and to_s is None:
        raise ParameterError("kc", "None", "give kc, to_s or both")
    for name, v in (("kc", kc), ("to_s", to_s)):
        if v is not None and not (float(v) > 0 and float(v) < float("inf")):
            raise ParameterError(name, str(v), "must be a positive number")
    box = state.model
    if box is None:
        raise ParameterError("lab", str(state.root), "holds no identified model yet: "
                             "record_identification(lab, sweep) or `ev3drive identify "
                             "--sweep` first")
    return record_p_design(state.root, box, kc=kc, to_s=to_s, set_by="record_design (Python)")
