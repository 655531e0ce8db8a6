"""One student's lab on disk: ``lab.toml`` and the stages' results beside it.

A lab folder holds::

    lab.toml            what the lab chose and found (this module's one file format)
    robot.toml          the robot's parameter file, when the student gave one (copied in)
    identify/           identification's results (ranges.json, sweep.json, figures)
    design/             a saved family design (family.json) and design's results
    ...                 any other stage's results, by stage name

``lab.toml`` is TOML a person can read and edit. Its tables:

``schema_version``
    The format's version (:data:`SCHEMA_VERSION`); an older file is migrated on read
    (:func:`migrate`), a newer one refused.
``[robot]``
    ``source = "built-in"`` (with an optional ``preset``) or ``"file"`` with ``params``, the
    robot's parameter file (relative to the lab).
``[model]``
    The identified G(s) box: ``km0``, ``tm0_s``, ``km_min``, ``km_max``, ``tm_min_s``,
    ``tm_max_s`` with their provenance: ``file`` (the results file, relative to the lab),
    ``method`` (the command that identified it), ``runs`` (which runs or logs), ``digest``
    (sha256 of the numbers) and ``date``.
``[controller]``
    The chosen feedback gain ``kc`` (``set_by``, ``date``, and ``model_digest``, the model
    it was chosen on).
``[open_loop]``
    The chosen C_OL: ``km0``, ``tm0_s``, ``to_s`` (with the same provenance keys).
``[family]``
    A chosen family design: ``file`` (a design.json, relative to the lab), ``name``.
``[calibration]``
    The robot ``calibrate`` fitted to real logs, used on top of ``[robot]``: ``file`` (its
    calibrated.toml, relative to the lab), ``preset``, ``logs`` and ``log_digests`` (sha256 of
    each log's bytes: which data it was fitted to), ``fit_pct``, ``digest`` (sha256 of the
    calibrated file), ``set_by``, ``date``.
``[conditions]``
    Run conditions that replace the lab script's defaults: ``ts_s``, ``thdot_ref_deg_s``,
    ``sq_wave_freq_hz``, ``vm_pct``.
``[targets]``
    The optional margin targets saved with a design from the studio: ``gain_margin_db``,
    ``phase_margin_deg`` (numbers >= 0; a target not set is absent), ``set_by``, ``date``.
``[report]``
    The report's title block: ``author``, ``group``, ``date``.

Every write goes through :func:`update_lab`: an exclusive ``fcntl`` lock on ``.lab.lock``
around read, change and an atomic replace (temporary file, ``fsync``, ``os.replace``), so two
processes never interleave their changes and a reader never sees half a file.

A choice records the digest of the model it was made on; when the model is identified again
the choice is *stale* (:meth:`LabState.stale`): still the user's choice, used and reported as
such, with a note that the model changed after it.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import hashlib
import json
import math
import os
import tempfile
import tomllib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ev3drive.errors import Ev3DriveError, ParameterError
from ev3drive.model.params import ModelRanges

__all__ = ["LAB_FILE", "SCHEMA_VERSION", "LabState", "find_lab", "init_lab", "load_lab",
           "migrate", "model_digest", "file_digest", "record_choice", "update_lab",
           "write_lab", "LAB_TABLES", "TARGET_KEYS", "now_text"]

#: The lab's one file.
LAB_FILE = "lab.toml"
#: Version of the ``lab.toml`` format this code writes.
SCHEMA_VERSION = 1
_LOCK_FILE = ".lab.lock"
#: The tables of ``lab.toml`` and the keys each may hold (anything else is refused on read).
LAB_TABLES: dict[str, tuple[str, ...]] = {
    "robot": ("source", "preset", "params", "set_by", "date"),
    "model": ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s", "file", "method",
              "runs", "digest", "date", "log_sha256", "flags", "supported"),
    "controller": ("kc", "set_by", "date", "model_digest"),
    "open_loop": ("km0", "tm0_s", "to_s", "set_by", "date", "model_digest"),
    "family": ("file", "name", "set_by", "date", "model_digest"),
    "calibration": ("file", "preset", "logs", "log_digests", "fit_pct", "digest", "set_by",
                    "date"),
    "conditions": ("ts_s", "thdot_ref_deg_s", "sq_wave_freq_hz", "vm_pct"),
    # the designer's optional margin targets, saved with the design (the studio judges them)
    "targets": ("gain_margin_db", "phase_margin_deg", "set_by", "date"),
    "report": ("author", "group", "date"),
    "stages": (),  # stage name -> {date, digest, after}: free-form per stage
}
_NUMBERS = {"model": ("km0", "tm0_s", "km_min", "km_max", "tm_min_s", "tm_max_s"),
            "controller": ("kc",), "open_loop": ("km0", "tm0_s", "to_s"),
            "conditions": LAB_TABLES["conditions"]}
_HEADER = ("# ev3drive lab: one student's lab. `ev3drive lab show` prints it; change it with\n"
           "# `ev3drive lab set KEY VALUE`, `ev3drive design --save`, or by hand.\n")


def now_text() -> str:
    """The local time, to the second, as the lab records it (ISO 8601)."""
    return _dt.datetime.now().replace(microsecond=0).isoformat()


def file_digest(path: str | os.PathLike[str]) -> str:
    """sha256 (first 16 hex digits) of a file's bytes: which log a result was computed from."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()[:16]


def model_digest(ranges: ModelRanges) -> str:
    """sha256 (first 16 hex digits) of a box's six numbers: what a choice records it was
    made on."""
    text = json.dumps([ranges.km0, ranges.tm0_s, ranges.km_min, ranges.km_max,
                       ranges.tm_min_s, ranges.tm_max_s])
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class LabState:
    """What ``lab.toml`` holds (read with :func:`load_lab`).

    Attributes
    ----------
    root : Path
        The lab folder.
    data : mapping
        The tables of ``lab.toml`` (see the module docstring), migrated to
        :data:`SCHEMA_VERSION`.
    """

    root: Path
    data: Mapping[str, Any] = field(default_factory=dict)

    @property
    def file(self) -> Path:
        """The lab's ``lab.toml``."""
        return self.root / LAB_FILE

    def table(self, name: str) -> dict[str, Any]:
        """A table of the file (empty when absent)."""
        return dict(self.data.get(name) or {})

    @property
    def model(self) -> ModelRanges | None:
        """The identified box, or None when nothing was identified yet."""
        m = self.table("model")
        if "km0" not in m:
            return None
        return ModelRanges(*(float(m[k]) for k in _NUMBERS["model"]))

    def path(self, rel: str) -> Path:
        """A path the lab records, relative to the lab folder (absolute kept)."""
        p = Path(rel)
        return p if p.is_absolute() else self.root / p

    def shown(self, rel: str) -> str:
        """A recorded path as a message shows it: the lab's folder name, then the path."""
        p = Path(rel)
        # a lab given as "." has no name of its own: show its folder's
        return str(p) if p.is_absolute() else f"{self.root.name or self.root.resolve().name}/{p}"

    def stale(self, table: str) -> bool:
        """True when choice ``table`` was made on a model that has since been identified
        again (its ``model_digest`` differs from the model's)."""
        t, m = self.table(table), self.table("model")
        return bool(t) and "model_digest" in t and "digest" in m and \
            t["model_digest"] != m["digest"]

    def robot_digest(self) -> str:
        """The digest of the robot the lab simulates beyond its ``[robot]`` table: the
        calibration's, or "" without one."""
        return str(self.table("calibration").get("digest", ""))

    def model_on_other_robot(self) -> bool:
        """True when the model was identified on the simulated robot and the robot has been
        calibrated (again) since: identification should run again on the calibrated one."""
        m = self.table("model")
        if "km0" not in m or "--log" in str(m.get("method", "")):
            return False  # nothing identified, or identified from a real log: no robot in it
        used = (self.table("stages").get("identify") or {}).get("robot", "")
        return used != self.robot_digest()

    def stage_stale(self, stage: str) -> bool:
        """True when stage ``stage``'s results were computed before its upstream stage was
        rerun (``[stages.STAGE] after`` names the upstream digest it used)."""
        st = self.table("stages")
        me = st.get(stage) or {}
        up = me.get("after")
        if not up:
            return False
        name, _, digest = str(up).partition("@")
        return (st.get(name) or {}).get("digest") != digest


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------

def migrate(doc: dict[str, Any], source: str = LAB_FILE) -> dict[str, Any]:
    """Bring a ``lab.toml`` document to :data:`SCHEMA_VERSION`.

    Version 1 is the first; a document without ``schema_version`` is refused (it is not a lab
    file) and a newer version too (written by a newer ev3drive). A future version 2 adds its
    step here, ``if version == 1: doc = _v1_to_v2(doc)``, so every lab keeps opening.

    Raises
    ------
    Ev3DriveError
        Naming ``source`` and what is wrong.
    """
    version = doc.get("schema_version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise Ev3DriveError(f"{source}: schema_version is missing or not a whole number: not "
                            "a lab file (start one with `ev3drive lab init DIR`)")
    if version > SCHEMA_VERSION:
        raise Ev3DriveError(f"{source}: schema_version {version} is newer than this ev3drive "
                            f"reads ({SCHEMA_VERSION}); update ev3drive")
    if version < 1:
        raise Ev3DriveError(f"{source}: schema_version {version} is unknown (the first is 1)")
    return doc


def _check(doc: dict[str, Any], source: str) -> dict[str, Any]:
    for key, value in doc.items():
        if key in ("schema_version", "created"):
            continue
        if key not in LAB_TABLES:
            raise Ev3DriveError(f"{source}: unknown table [{key}] (known: "
                                f"{', '.join(LAB_TABLES)})")
        if not isinstance(value, dict):
            raise Ev3DriveError(f"{source}: {key} must be a table [{key}]")
        if key == "stages":
            continue
        for k, v in value.items():
            if k not in LAB_TABLES[key]:
                raise Ev3DriveError(f"{source}: unknown key {key}.{k} (known: "
                                    f"{', '.join(LAB_TABLES[key])})")
            if k in _NUMBERS.get(key, ()):
                if isinstance(v, bool) or not isinstance(v, int | float) or \
                        not math.isfinite(v) or v <= 0:
                    raise ParameterError(f"{source}: {key}.{k}", v, "must be a number > 0")
            if k in TARGET_KEYS and key == "targets" and (
                    isinstance(v, bool) or not isinstance(v, int | float) or
                    not math.isfinite(v) or v < 0):
                raise ParameterError(f"{source}: {key}.{k}", v, "must be a number >= 0")
    if "model" in doc and "km0" in doc["model"]:
        m = doc["model"]
        missing = [k for k in _NUMBERS["model"] if k not in m]
        if missing:
            raise Ev3DriveError(f"{source}: [model] lacks {', '.join(missing)}")
        try:
            ModelRanges(*(float(m[k]) for k in _NUMBERS["model"]))
        except ParameterError as exc:
            raise ParameterError(f"{source}: model.{exc.name}", exc.value, exc.reason) from None
    return doc


def load_lab(root: str | os.PathLike[str]) -> LabState:
    """Read the lab in folder ``root``.

    Raises
    ------
    Ev3DriveError
        No ``lab.toml`` there, malformed TOML, an unknown table or key, a value out of range,
        or a schema version this code cannot read.
    """
    folder = Path(root)
    f = folder / LAB_FILE
    if not f.is_file():
        raise ParameterError("--lab", str(folder), f"holds no {LAB_FILE} (start a lab with "
                             "`ev3drive lab init DIR`)")
    source = str(f)
    try:
        doc = tomllib.loads(f.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise Ev3DriveError(f"{source}: malformed TOML: {exc}") from None
    return LabState(folder, _check(migrate(doc, source), source))


def find_lab(lab: str | os.PathLike[str] | None, *, cwd: Path | None = None
             ) -> LabState | None:
    """The lab a command works in: ``--lab DIR`` if given, else the current folder when it
    holds a ``lab.toml``, else None (no lab: built-in defaults)."""
    if lab is not None:
        return load_lab(lab)
    here = cwd or Path.cwd()
    if (here / LAB_FILE).is_file():
        return load_lab(here)
    return None


# --------------------------------------------------------------------------------------------
# Writing: one TOML writer for this file's simple shape, atomic, under a lock
# --------------------------------------------------------------------------------------------

def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"lab.toml cannot hold {type(v).__name__}")


def _toml_key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else json.dumps(k)


def to_toml(doc: Mapping[str, Any]) -> str:
    """``lab.toml``'s text of ``doc`` (scalars, then one table per section, nested once)."""
    lines = [_HEADER]
    for k, v in doc.items():
        if not isinstance(v, dict):
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}\n")
    for k, v in doc.items():
        if isinstance(v, dict):
            flat = {a: b for a, b in v.items() if not isinstance(b, dict)}
            subs = {a: b for a, b in v.items() if isinstance(b, dict)}
            if flat or not subs:
                lines.append(f"\n[{_toml_key(k)}]\n")
                lines += [f"{_toml_key(a)} = {_toml_value(b)}\n" for a, b in flat.items()]
            for a, b in subs.items():
                lines.append(f"\n[{_toml_key(k)}.{_toml_key(a)}]\n")
                lines += [f"{_toml_key(x)} = {_toml_value(y)}\n" for x, y in b.items()]
    return "".join(lines)


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def _locked(root: Path) -> Iterator[None]:
    with open(root / _LOCK_FILE, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)  # blocks while another process changes the lab
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def write_lab(root: Path, doc: Mapping[str, Any]) -> None:
    """Write ``doc`` as ``root/lab.toml`` atomically (the caller holds the lock)."""
    _atomic_write(root / LAB_FILE, to_toml(doc))


def update_lab(root: str | os.PathLike[str], change: Callable[[dict[str, Any]], None]
               ) -> LabState:
    """Change the lab in ``root``: lock, read, ``change(doc)`` in place, check, write.

    Parameters
    ----------
    root : path
        The lab folder (holding ``lab.toml``).
    change : callable
        Edits the document (a dict of tables) in place.

    Returns
    -------
    LabState
        The lab as written.
    """
    folder = Path(root)
    with _locked(folder):
        doc = {k: (dict(v) if isinstance(v, dict) else v)
               for k, v in load_lab(folder).data.items()}
        change(doc)
        doc = {k: v for k, v in doc.items() if v != {}}
        _check(doc, str(folder / LAB_FILE))
        write_lab(folder, doc)
    return LabState(folder, doc)


#: The chosen designs; a feedback design is one of ``controller`` (a gain) or ``family``.
CHOICES = ("controller", "open_loop", "family")
#: The margin targets ``[targets]`` may hold (gain margin in dB, phase margin in degrees).
TARGET_KEYS = ("gain_margin_db", "phase_margin_deg")


def record_choice(root: str | os.PathLike[str], choices: Mapping[str, Mapping[str, Any]], *,
                  set_by: str, model: ModelRanges,
                  targets: Mapping[str, float | None] | None = None) -> LabState:
    """Record designs the user chose (``design --save``, ``lab set``, the studio's Save), in
    one locked write: each table's values with who set it, when, and the digest of the model
    it was chosen on (so that a later identification marks it stale).

    Parameters
    ----------
    root : path
        The lab folder.
    choices : mapping
        Table (``controller``, ``open_loop``, ``family``) to its keys (``kc``; ``km0``,
        ``tm0_s``, ``to_s``; ``file``, ``name``); keys not given keep their recorded value.
    set_by : str
        The command, as ``lab show`` prints it.
    model : ModelRanges
        The model in effect when they were chosen.
    targets : mapping, optional
        The margin targets saved with the design (:data:`TARGET_KEYS` to a number, or
        ``None`` for no target): they replace ``[targets]``, which goes when none is set.
        Not given: ``[targets]`` stays as it is.

    Returns
    -------
    LabState
        The lab as written.
    """
    unknown = set(choices) - set(CHOICES)
    if unknown:
        raise ValueError(f"not a choice: {', '.join(sorted(unknown))}")
    if targets is not None and set(targets) - set(TARGET_KEYS):
        raise ValueError(f"not a target: {', '.join(sorted(set(targets) - set(TARGET_KEYS)))}")
    stamp = {"set_by": set_by, "date": now_text(), "model_digest": model_digest(model)}

    def change(doc: dict[str, Any]) -> None:
        for table, values in choices.items():
            doc[table] = {**dict(doc.get(table) or {}), **values, **stamp}
            if table in ("controller", "family"):  # one chosen feedback design
                doc.pop("family" if table == "controller" else "controller", None)
        if targets is not None:
            given = {k: float(targets[k]) for k in TARGET_KEYS if targets.get(k) is not None}
            if given:
                doc["targets"] = {**given, "set_by": set_by, "date": stamp["date"]}
            else:
                doc.pop("targets", None)

    return update_lab(root, change)


def init_lab(root: str | os.PathLike[str], *, robot_params: str | os.PathLike[str] | None = None,
             preset: str | None = None, report: Mapping[str, str] | None = None,
             exist_ok: bool = False) -> LabState:
    """Start a lab in folder ``root`` (created if needed).

    Parameters
    ----------
    root : path
        The lab folder.
    robot_params : path, optional
        The robot's parameter file; it is copied into the lab (``robot`` + its suffix) so the
        lab stays whole when the original moves.
    preset : str, optional
        The named robot (``lab`` or ``bench``) when no file is given.
    report : mapping, optional
        The report's title block (``author``, ``group``, ``date``).
    exist_ok : bool
        Accept a folder that already holds a lab (then it is started again).

    Raises
    ------
    ParameterError
        The folder already holds a lab (and not ``exist_ok``), or is a file.
    """
    folder = Path(root)
    if folder.exists() and not folder.is_dir():
        raise ParameterError("DIR", str(folder), "is an existing file, not a folder")
    if (folder / LAB_FILE).exists() and not exist_ok:
        raise ParameterError("DIR", str(folder), f"already holds a lab ({LAB_FILE}); "
                             "`ev3drive lab show` prints it")
    folder.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {"schema_version": SCHEMA_VERSION, "created": now_text()}
    robot: dict[str, Any] = {"source": "built-in"}
    if preset is not None:
        robot["preset"] = preset
    if robot_params is not None:
        src = Path(robot_params)
        dest = folder / f"robot{src.suffix.lower()}"
        if src.resolve() != dest.resolve():
            _atomic_write(dest, src.read_text(encoding="utf-8"))
        robot = {"source": "file", "params": dest.name, **({"preset": preset} if preset else {})}
    robot["date"] = now_text()
    doc["robot"] = robot
    if report and any(report.values()):
        doc["report"] = {k: v for k, v in report.items() if v}
    with _locked(folder):
        _check(doc, str(folder / LAB_FILE))
        write_lab(folder, doc)
    return LabState(folder, doc)
