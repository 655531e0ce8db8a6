"""Software in the loop: run a generated program against stand-ins of the brick's APIs.

The stand-ins (:data:`STUBS`: small ``pybricks`` and ``ev3dev2`` packages) keep a virtual clock
(``StopWatch``, ``wait``, ``time.monotonic`` and ``time.sleep`` read and advance it; nothing
really sleeps) and replay encoder angles: the n-th read of a motor's ``angle()`` /
``position`` returns the n-th replayed angle of that port, and every ``dc()`` /
``duty_cycle_sp`` write is recorded against the sample it belongs to. Feeding a program the
encoder angles of an ev3drive simulation of the same controller and reference, its commands
must equal the simulation's ``command_pct`` at every sample: if they agree at every step the
closed loop is the same loop.

:func:`run_c_core` compiles the C target's controller core with a small driver that reads the
replayed angles on stdin and prints the commands, for the same comparison.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ev3drive.errors import Ev3DriveError

__all__ = ["SilRun", "BrickRun", "STUBS", "write_stubs", "run_python_program", "run_c_core",
           "C_DRIVER", "find_c_compiler", "fake_sysfs", "fake_brick_command",
           "run_on_fake_brick"]

_STATE = r'''
"""Shared state of the SIL stand-ins: virtual clock, replayed angles, recorded commands."""
import atexit
import json
import os

with open(os.environ["SIL_REPLAY"]) as _fh:
    REPLAY = json.load(_fh)  # port letter -> list of angles (deg)
READ_COST_NS = int(round(float(os.environ.get("SIL_READ_COST_S", "0")) * 1e9))
# per-read costs, s, cycled over every angle read of any port (overrides READ_COST_NS)
COSTS_NS = [int(round(float(c) * 1e9)) for c in json.loads(os.environ.get("SIL_READ_COSTS_S",
                                                                          "[]"))]
NOW_NS = [0]
READS = {}
N_READS = [0]
WRITES = {}  # port -> list of (reads so far, value)


def now_s():
    return NOW_NS[0] / 1e9


def advance_s(dt):
    if dt > 0:
        NOW_NS[0] += int(round(dt * 1e9))


def read_angle(port, offset):
    n = READS.get(port, 0)
    seq = REPLAY[port]
    if n >= len(seq):
        raise RuntimeError("SIL: port %s read %d times, only %d angles to replay"
                           % (port, n + 1, len(seq)))
    READS[port] = n + 1
    NOW_NS[0] += COSTS_NS[N_READS[0] % len(COSTS_NS)] if COSTS_NS else READ_COST_NS
    N_READS[0] += 1
    return int(seq[n]) + offset


def peek_angle(port):
    n = READS.get(port, 0)
    seq = REPLAY[port]
    return int(seq[min(n, len(seq) - 1)])


def write_duty(port, value):
    WRITES.setdefault(port, []).append((READS.get(port, 0), value))


def _dump():
    with open(os.environ["SIL_RECORD"], "w") as fh:
        json.dump({"reads": READS, "writes": WRITES, "now_s": now_s()}, fh)


atexit.register(_dump)
'''

_RUNNER = r'''
"""Run a generated program under the SIL stand-ins with a virtual time module."""
import runpy
import sys
import time

import _sil_state as S

time.monotonic = S.now_s
time.time = S.now_s
time.perf_counter = S.now_s
time.sleep = S.advance_s
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
'''

STUBS: dict[str, str] = {
    "_sil_state.py": _STATE,
    "_sil_run.py": _RUNNER,
    "pybricks/__init__.py": '"""SIL stand-in of Pybricks (EV3 MicroPython) for tests."""\n',
    "pybricks/parameters.py": '''
class Direction:
    CLOCKWISE = "clockwise"
    COUNTERCLOCKWISE = "counterclockwise"


class Port:
    A = "A"
    B = "B"
    C = "C"
    D = "D"
''',
    "pybricks/ev3devices.py": '''
import _sil_state as S


class Motor:
    def __init__(self, port, positive_direction=None, gears=None):
        self.port = port
        self.offset = 0

    def angle(self):
        return S.read_angle(self.port, self.offset)

    def reset_angle(self, angle):
        self.offset = int(angle) - S.peek_angle(self.port)

    def dc(self, duty):
        if not -100 <= duty <= 100:
            raise ValueError("duty %r out of -100..100" % (duty,))
        S.write_duty(self.port, duty)

    def stop(self):
        S.write_duty(self.port, "stop")

    def brake(self):
        S.write_duty(self.port, "stop")
''',
    "pybricks/hubs.py": '''
class _Battery:
    def voltage(self):
        return 8000


class _Buttons:
    def pressed(self):
        return []


class EV3Brick:
    def __init__(self):
        self.battery = _Battery()
        self.buttons = _Buttons()
''',
    "pybricks/tools.py": '''
import _sil_state as S


def wait(time):
    S.advance_s(time / 1000.0)


class StopWatch:
    def __init__(self):
        self.t0 = S.now_s()

    def time(self):
        return int((S.now_s() - self.t0) * 1000.0 + 1e-6)

    def reset(self):
        self.t0 = S.now_s()


class DataLog:
    def __init__(self, *headers, name="log", timestamp=True, extension="csv", append=False):
        fname = name + ("_2020_01_01_00_00_00_000000" if timestamp else "") + "." + extension
        self.fh = open(fname, "a" if append else "w")
        if headers:
            self.fh.write(", ".join(str(h) for h in headers) + "\\n")
            self.fh.flush()

    def log(self, *values):
        self.fh.write(", ".join(str(v) for v in values) + "\\n")
        self.fh.flush()
''',
    "ev3dev2/__init__.py": '"""SIL stand-in of python-ev3dev2 for tests."""\n',
    "ev3dev2/motor.py": '''
import _sil_state as S

OUTPUT_A = "outA"
OUTPUT_B = "outB"
OUTPUT_C = "outC"
OUTPUT_D = "outD"


class Motor:
    def __init__(self, address=None):
        self.port = address[-1]
        self.offset = 0
        self._duty = 0
        self.command = None
        self.polarity = "normal"

    @property
    def position(self):
        return S.read_angle(self.port, self.offset)

    @position.setter
    def position(self, value):
        self.offset = int(value) - S.peek_angle(self.port)

    @property
    def duty_cycle_sp(self):
        return self._duty

    @duty_cycle_sp.setter
    def duty_cycle_sp(self, value):
        if not isinstance(value, int) or not -100 <= value <= 100:
            raise ValueError("duty_cycle_sp %r is not an int in -100..100" % (value,))
        self._duty = value
        S.write_duty(self.port, value)

    def run_direct(self, **kwargs):
        self.command = "run-direct"

    def stop(self, **kwargs):
        self.command = "stop"
        S.write_duty(self.port, "stop")


class LargeMotor(Motor):
    pass


class MediumMotor(Motor):
    pass
''',
    "ev3dev2/power.py": '''
class PowerSupply:
    measured_volts = 8.0
''',
}


@dataclass(frozen=True)
class SilRun:
    """What a program did in the loop.

    Attributes
    ----------
    commands : ndarray, shape (K, 2)
        The last command written to the left and right motor during each sample (NaN if none);
        sample k is the time between the (k+1)-th and (k+2)-th angle read.
    reads : tuple of int
        Angle reads per motor (left, right).
    stdout : str
        What the program printed.
    workdir : Path
        Where it ran (its logs are there).
    """

    commands: np.ndarray
    reads: tuple[int, int]
    stdout: str
    workdir: Path


def write_stubs(directory: str | Path) -> Path:
    """Write the stand-in packages into ``directory``; return it."""
    d = Path(directory)
    for name, text in STUBS.items():
        p = d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text.lstrip("\n"))
    return d


def run_python_program(program: str | Path, angles_deg: np.ndarray, workdir: str | Path, *,
                       ports: tuple[str, str] = ("B", "C"), read_cost_s: float = 0.0,
                       read_costs_s: tuple[float, ...] = (), python: str | None = None,
                       timeout_s: float = 120.0) -> SilRun:
    """Run a generated Python program with replayed encoder angles.

    Parameters
    ----------
    program : path
        ``control_loop.py`` or ``ident_test.py`` of the pybricks or ev3dev target.
    angles_deg : ndarray, shape (K, 2)
        Integer encoder angles of the left and right wheel, one row per sample.
    workdir : path
        Created if needed; the program runs there (its CSV logs land there).
    ports : (str, str)
        Ports of the left and right motor.
    read_cost_s : float
        Virtual time each angle read takes (to exercise overrun detection).
    read_costs_s : tuple of float
        Virtual time of each angle read in turn (of either port, cycled), instead of
        ``read_cost_s``: a pass of the control loop reads left then right, so pass ``i`` takes
        ``read_costs_s[2 i] + read_costs_s[2 i + 1]`` (cycled).
    python : str, optional
        Interpreter (default: this one).

    Raises
    ------
    Ev3DriveError
        If the program fails (its stderr in the message).
    """
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    stubs = write_stubs(wd / "_sil_stubs")
    a = np.asarray(angles_deg)
    replay = {ports[0]: [int(v) for v in a[:, 0]], ports[1]: [int(v) for v in a[:, 1]]}
    (wd / "_replay.json").write_text(json.dumps(replay))
    env = {**os.environ, "PYTHONPATH": str(stubs), "SIL_REPLAY": str(wd / "_replay.json"),
           "SIL_RECORD": str(wd / "_record.json"), "SIL_READ_COST_S": repr(read_cost_s),
           "SIL_READ_COSTS_S": json.dumps([float(c) for c in read_costs_s])}
    proc = subprocess.run([python or sys.executable, str(stubs / "_sil_run.py"),
                           str(Path(program).resolve())], cwd=wd, env=env, capture_output=True,
                          text=True, timeout=timeout_s)
    if proc.returncode != 0:
        raise Ev3DriveError(f"{program} failed in the loop:\n{proc.stderr[-3000:]}")
    return sil_run(json.loads((wd / "_record.json").read_text()), ports, proc.stdout, wd)


def sil_run(rec: dict, ports: tuple[str, str], stdout: str, workdir: Path) -> SilRun:
    """The :class:`SilRun` of a stand-in's record ``{"reads": {port: n}, "writes": {port:
    [(reads so far, duty or "stop"), ...]}}`` (the C harness writes the same record)."""
    reads = tuple(int(rec["reads"].get(p, 0)) for p in ports)
    k = max(reads) if reads else 0
    cmds = np.full((k, 2), np.nan)
    for w, port in enumerate(ports):
        for n, value in rec["writes"].get(port, []):
            if value == "stop":
                break  # what follows the stop (a duty of 0 for good measure) is no sample's
            if n >= 1:
                cmds[n - 1, w] = value
    return SilRun(cmds, (reads[0], reads[1]), stdout, workdir)


_BRICK = r'''
"""A fake EV3 for the real python-ev3dev2: a sysfs tree, a virtual clock and two motors.

ev3dev2 reads and writes the files under BRICK_ROOT (ev3dev2.Device.DEVICE_ROOT_PATH) as on the
brick. The clock is virtual: time.monotonic/time.time/time.perf_counter read it and time.sleep
advances it, and every call is one tick of the brick: the duty and command the program wrote
are read (then the files are emptied, as the kernel consumes a write; ev3dev2's attribute
writer is wrapped to tick after each write, its file I/O untouched), the motors advance
exactly over the elapsed virtual time (first-order speed Km / (Tm s + 1) per duty percent), and
the encoder positions are written back. Events fire at given virtual times (SIGINT or SIGTERM
to the process, a garbled position file that makes ev3dev2 raise). Nothing really sleeps.
"""
import atexit
import json
import math
import os
import runpy
import signal
import sys
import time

CFG = json.loads(os.environ["BRICK_CONFIG"])
ROOT = CFG["root"]
NOW = [0.0]
MOTORS = []
EVENTS = sorted(CFG.get("events", []), key=lambda e: e["t"])
LOG = []  # (t, port, what, value)


def _path(m, attr):
    return os.path.join(ROOT, "tacho-motor", m["dir"], attr)


def _take(m, attr):
    """What the program wrote into attr since the last tick (None: nothing); empties it."""
    p = _path(m, attr)
    with open(p) as fh:
        text = fh.read().strip()
    if not text:
        return None
    with open(p, "w"):
        pass
    return text


def _write_position(m):
    # ev3dev2 reads the whole file; a fixed width with leading blanks lets the brick see a
    # write of the program's (position = 0) over its own text
    text = "%20d\n" % m["reported"]
    # one write of a fixed width over the old text, never a truncation first: a signal that
    # interrupts the brick between two calls never leaves the file empty (its record unwritable)
    fd = os.open(_path(m, "position"), os.O_WRONLY)
    try:
        os.pwrite(fd, text.encode(), 0)
    finally:
        os.close(fd)
    m["text"] = text


def _tick():
    for m in MOTORS:
        with open(_path(m, "position")) as fh:
            text = fh.read()
        if text != m["text"] and not m.get("garbled"):
            m["offset"] = m["sign"] * m["theta"] - float(text.split()[0])
            m["reported"] = int(math.floor(m["sign"] * m["theta"] - m["offset"] + 0.5))
            _write_position(m)
        for attr in ("polarity", "command", "duty_cycle_sp"):
            v = _take(m, attr)
            if v is None:
                continue
            LOG.append((NOW[0], m["port"], attr, v))
            if attr == "polarity":
                m["polarity"] = v
            elif attr == "command":
                m["command"] = v
                if v in ("stop", "reset"):
                    m["duty"] = 0
            else:
                m["duty"] = int(v)
    while EVENTS and EVENTS[0]["t"] <= NOW[0] + 1e-12:
        ev = EVENTS.pop(0)
        LOG.append((NOW[0], "", "event", ev["kind"]))
        if ev["kind"] == "key":
            PRESSED[0] = True
        elif ev["kind"] == "garble":
            for m in MOTORS:
                if m["port"] == ev.get("port", m["port"]):
                    m["garbled"] = True
                    with open(_path(m, "position"), "w") as fh:
                        fh.write("not a number\n")
        else:
            os.kill(os.getpid(), getattr(signal, ev["kind"]))


def _advance(dt):
    for m in MOTORS:
        running = m["command"] == "run-direct"
        sign_pol = -1.0 if m["polarity"] == "inversed" else 1.0
        target = m["km"] * sign_pol * m["duty"] if running else 0.0
        e = math.exp(-dt / m["tm"])
        w0 = m["speed"]
        m["theta"] += target * dt + (w0 - target) * m["tm"] * (1.0 - e)
        m["speed"] = target + (w0 - target) * e
        # an encoder counting against the drive (the issue's mirrored motor) flips the sign
        m["sign"] = sign_pol * (-1.0 if m["reversed"] else 1.0)
        m["reported"] = int(math.floor(m["sign"] * m["theta"] - m["offset"] + 0.5))
        if not m.get("garbled"):
            _write_position(m)
    NOW[0] += dt


def monotonic():
    _tick()
    return NOW[0]


GATE = [int(os.environ["BRICK_GATE_FD"])] if os.environ.get("BRICK_GATE_FD") else []


def sleep(dt):
    _tick()
    if GATE and not os.read(GATE[0], 1):  # a paced clock: one byte per sleep, EOF: free
        os.close(GATE.pop())
    if dt > 0:
        _advance(dt)
    _tick()


class _Keys:
    """The brick's keys on the fake brick: pressed from an event of kind "key" on."""

    def __init__(self, *args, **kwargs):
        pass

    def any(self):
        return PRESSED[0]


PRESSED = [False]


def _dump():
    _tick()
    out = {"now_s": NOW[0], "log": LOG,
           "motors": {m["port"]: {"command": m["command"], "duty": m["duty"],
                                  "theta_deg": m["theta"]} for m in MOTORS}}
    with open(CFG["record"], "w") as fh:
        json.dump(out, fh)


for spec in CFG["motors"]:
    m = {"port": spec["port"], "dir": spec["dir"], "km": spec["km"], "tm": spec["tm"],
         "reversed": spec.get("reversed", False), "theta": 0.0, "speed": 0.0, "offset": 0.0,
         "duty": 0, "command": "", "polarity": "normal", "sign": 1.0, "reported": 0,
         "text": ""}
    MOTORS.append(m)
    _write_position(m)
atexit.register(_dump)

import ev3dev2  # noqa: E402  (the real python-ev3dev2)

ev3dev2.Device.DEVICE_ROOT_PATH = ROOT
_set_attribute = ev3dev2.Device._set_attribute


def _consumed(self, attribute, name, value):
    # the kernel consumes each write at once; a file keeps what was written last, so the
    # brick reads every write before the next one lands on the same file
    out = _set_attribute(self, attribute, name, value)
    _tick()
    return out


ev3dev2.Device._set_attribute = _consumed
if any(e["kind"] == "key" for e in EVENTS):  # no evdev here: the keys the events press
    import ev3dev2.button

    ev3dev2.button.Button = _Keys
time.monotonic = monotonic
time.time = monotonic
time.perf_counter = monotonic
time.sleep = sleep
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
'''


@dataclass(frozen=True)
class BrickRun:
    """What a program did on the fake brick (:func:`run_on_fake_brick`).

    Attributes
    ----------
    returncode : int
        The program's exit status.
    stdout, stderr : str
        What it printed.
    motors : dict
        Per port: the last ``command`` the brick received, the ``duty`` it was driving at the
        end, the motor's angle ``theta_deg``.
    events : list
        ``(virtual time s, port, attribute, value)`` of every write the brick received, and
        the events that fired.
    now_s : float
        Virtual time at the end.
    workdir : Path
        Where the program ran (its logs are there); the sysfs tree is ``workdir / "sys"``.
    """

    returncode: int
    stdout: str
    stderr: str
    motors: dict
    events: list
    now_s: float
    workdir: Path


def fake_sysfs(root: str | Path, motors: dict[str, str], *, battery_v: float = 8.0) -> Path:
    """Lay out an ev3dev sysfs tree under ``root``: ``tacho-motor/motorN`` per port (``motors``
    maps a port letter to its ``driver_name``) and the EV3 battery at ``battery_v``.

    The attribute files get group read-write bits, as on the brick: python-ev3dev2 opens an
    attribute read-write only when they allow it.
    """
    r = Path(root)
    for n, (port, driver) in enumerate(sorted(motors.items())):
        d = r / "tacho-motor" / f"motor{n}"
        d.mkdir(parents=True, exist_ok=True)
        for attr, text in (("address", f"ev3-ports:out{port}\n"), ("driver_name", driver + "\n"),
                           ("position", "0\n"), ("command", ""), ("duty_cycle_sp", ""),
                           ("polarity", ""), ("count_per_rot", "360\n"),
                           ("max_speed", ("1560\n" if "-m-" in driver else "1050\n"))):
            (d / attr).write_text(text)
            os.chmod(d / attr, 0o664)
    b = r / "power_supply" / "lego-ev3-battery"
    b.mkdir(parents=True, exist_ok=True)
    (b / "voltage_now").write_text(f"{round(battery_v * 1e6)}\n")
    os.chmod(b / "voltage_now", 0o444)
    return r


def fake_brick_command(program: str | Path, workdir: str | Path, root: str | Path,
                       motors: dict[str, dict], *, events: list[dict] | None = None,
                       args: tuple[str, ...] = (), km: float = 7.0, tm_s: float = 0.1,
                       python: str | None = None) -> tuple[list[str], dict[str, str]]:
    """The command line and environment that run ``program`` on the fake brick whose sysfs
    tree :func:`fake_sysfs` laid out at ``root`` for ``motors`` (see
    :func:`run_on_fake_brick`); the brick's record lands in ``workdir / "_brick.json"``."""
    wd = Path(workdir).resolve()
    (wd / "_brick_run.py").write_text(_BRICK.lstrip("\n"))
    cfg = {"root": str(Path(root).resolve()), "record": str(wd / "_brick.json"),
           "events": events or [],
           "motors": [{"port": p, "dir": f"motor{n}", "km": m.get("km", km), "tm": tm_s,
                       "reversed": bool(m.get("reversed", False))}
                      for n, (p, m) in enumerate(sorted(motors.items()))]}
    env = {**os.environ, "BRICK_CONFIG": json.dumps(cfg), "FAKE_SYS": "1"}
    env.pop("PYTHONPATH", None)  # the real ev3dev2, not the SIL stand-ins
    return [python or sys.executable, str(wd / "_brick_run.py"), str(Path(program).resolve()),
            *args], env


def run_on_fake_brick(program: str | Path, workdir: str | Path, *,
                      motors: dict[str, dict] | None = None, battery_v: float = 8.0,
                      events: list[dict] | None = None, args: tuple[str, ...] = (),
                      km: float = 7.0, tm_s: float = 0.1, python: str | None = None,
                      timeout_s: float = 300.0) -> BrickRun:
    """Run an ev3dev2 program under the real python-ev3dev2 on a fake brick.

    Parameters
    ----------
    program : path
        An exported ev3dev ``control_loop.py`` or ``ident_test.py``.
    workdir : path
        Created if needed; holds the sysfs tree (``sys``) and the program's logs.
    motors : dict, optional
        Port letter -> ``{"driver": "lego-ev3-l-motor", "reversed": False, "km": 7.0}``
        (default: large motors on B and C). ``reversed``: the encoder counts against the drive;
        ``km``: this motor's gain instead of ``km``.
    battery_v : float
        The battery voltage the brick reports.
    events : list of dict, optional
        ``{"t": virtual s, "kind": "SIGINT" | "SIGTERM" | "garble" | "key", "port": "B"}``
        (``key``: the brick's keys read pressed from then on).
    km, tm_s : float
        The motors' speed gain (deg/s per %) and time constant (s).

    Returns
    -------
    BrickRun
    """
    wd = Path(workdir).resolve()  # the program runs there: its own paths must not be relative
    wd.mkdir(parents=True, exist_ok=True)
    motors = motors or {"B": {}, "C": {}}
    root = fake_sysfs(wd / "sys", {p: m.get("driver", "lego-ev3-l-motor")
                                   for p, m in motors.items()}, battery_v=battery_v)
    argv, env = fake_brick_command(program, wd, root, motors, events=events, args=args, km=km,
                                   tm_s=tm_s, python=python)
    proc = subprocess.run(argv, cwd=wd, env=env, capture_output=True, text=True,
                          timeout=timeout_s)
    rec = json.loads((wd / "_brick.json").read_text()) if (wd / "_brick.json").exists() \
        else {"motors": {}, "log": [], "now_s": float("nan")}
    return BrickRun(proc.returncode, proc.stdout, proc.stderr, rec["motors"], rec["log"],
                    rec["now_s"], wd)


C_DRIVER = r'''
/* SIL driver of the generated controller core: reads "K" then K lines "angle_left angle_right"
 * on stdin and prints "command_left command_right u_left u_right" per sample (%.17g). */
#include <stdio.h>

#include "controller.h"

int main(void)
{
    long k, n;
    ev3_ctrl c[2];
    double held[2] = {0.0, 0.0};
    int w;
    if (scanf("%ld", &n) != 1)
        return 1;
    ev3_ctrl_init(&c[0]);
    ev3_ctrl_init(&c[1]);
    for (k = 0; k < n; k++) {
        double a[2], u[2], cmd[2], ref;
        if (scanf("%lf %lf", &a[0], &a[1]) != 2)
            return 1;
        ref = ev3_reference(k);
        for (w = 0; w < 2; w++) {
            cmd[w] = ev3_ctrl_update(&c[w], ref, a[w], 0.0, &u[w]);
            if (EV3_DELAY) {
                double next = cmd[w];
                cmd[w] = held[w];
                held[w] = next;
            }
        }
        printf("%.17g %.17g %.17g %.17g %.17g\n", cmd[0], cmd[1], u[0], u[1], ref);
    }
    return 0;
}
'''


def find_c_compiler() -> str | None:
    """Return a C compiler on PATH (``$CC``, gcc, cc, clang) or None."""
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def run_c_core(c_dir: str | Path, angles_deg: np.ndarray, *, cc: str | None = None,
               cflags: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """Compile the C core of ``c_dir`` with :data:`C_DRIVER` and run it on replayed angles.

    Returns ``{"command": (K, 2), "u": (K, 2), "ref": (K,)}``.
    """
    from ev3drive.export.c_target import CFLAGS

    cc = cc or find_c_compiler()
    if cc is None:
        raise Ev3DriveError("no C compiler found (set CC)")
    d = Path(c_dir)
    (d / "_sil_driver.c").write_text(C_DRIVER.lstrip("\n"))
    exe = d / "_sil_driver"
    build = subprocess.run([cc, *(cflags or CFLAGS), "-o", str(exe), str(d / "_sil_driver.c"),
                            str(d / "controller.c"), "-lm"], capture_output=True, text=True)
    if build.returncode != 0:
        raise Ev3DriveError(f"compiling the C core failed:\n{build.stderr[-3000:]}")
    a = np.asarray(angles_deg)
    stdin = f"{a.shape[0]}\n" + "".join(f"{int(x)} {int(y)}\n" for x, y in a)
    run = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, timeout=60)
    if run.returncode != 0:
        raise Ev3DriveError(f"the C core driver failed ({run.returncode}): {run.stderr}")
    out = np.array([[float(v) for v in ln.split()] for ln in run.stdout.splitlines()])
    return {"command": out[:, 0:2], "u": out[:, 2:4], "ref": out[:, 4]}
