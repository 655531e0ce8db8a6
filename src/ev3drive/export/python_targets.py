"""Generated Python programs for the brick: Pybricks MicroPython and ev3dev2 (CPython 3.5).

Each target gets three self-contained files: ``ident_test.py`` (the square-wave test that logs a
CSV ``ev3drive identify --log`` reads), ``control_loop.py`` (the controller at Ts with the
simulator's int8 rounding and saturation, loop-time measurement and a full log) and
``loop_probe.py`` (the control loop holding still, to measure the loop time). Each program is the
controller core of :mod:`ev3drive.export.program_core`, the target's common part (motors,
battery, start, how a program ends: one ``main`` per target) and its own ``run``. The code
avoids f-strings and annotations: Pybricks 2.x runs MicroPython 1.11-era syntax and
ev3dev-stretch ships Python 3.5.
"""

from __future__ import annotations

from string import Template

from ev3drive.export.program_core import (
    CONTROL_COLUMNS,
    END_MARK,
    IDENT_COLUMNS,
    PROBE_LOG,
    battery_every,
    core_source,
    header_comment,
    loop_programs,
)
from ev3drive.export.spec import ExportSpec, py_float

# the shared parts are importable from here too, as before they had their module
__all__ = ["core_source", "pybricks_programs", "ev3dev_programs", "ev3dev_live_program",
           "header_comment",
           "CONTROL_COLUMNS", "IDENT_COLUMNS", "END_MARK", "PROBE_LOG"]


def _ts_ms(spec: ExportSpec) -> int:
    from ev3drive.errors import ParameterError

    ms = spec.lab.ts_s * 1000.0
    if abs(ms - round(ms)) > 1e-9 or round(ms) < 1:
        raise ParameterError("--Ts", spec.lab.ts_s, "must be a whole number of milliseconds for "
                             "the pybricks target (StopWatch counts ms)")
    return round(ms)


#: How every program ends, on either target and however it stops (completed, aborted, an error,
#: an interrupt): the motors stop, the log gets its end line, and the status is printed. Each
#: target's ``main`` composes it with that target's exit handling.
_FINISH = '''

def finish(fh, motors, status):
    stop_all(motors)
    if fh is not None:
        fh.write("$end_mark%s\\n" % status)
        fh.close()
    print(status)
'''

_PYB_COMMON = '''
N_STEPS = $n_steps
TS_MS = $ts_ms
COLUMNS = $columns
DIRECTIONS = ($left_dir, $right_dir)  # polarity left $left_pol, right $right_pol
START_DELAY_S = $start_delay
START_BUTTON = $start_button
MIN_BATTERY_V = $min_battery
BATTERY_EVERY = $battery_every  # samples between battery readings


def open_motors():
    # Pybricks' Motor drives a large or a medium motor alike ($motor requested)
    return (Motor(Port.$left, DIRECTIONS[0]), Motor(Port.$right, DIRECTIONS[1]))


def battery_v(brick):
    return brick.battery.voltage() / 1000.0


def wait_for_start(brick):
    volts = battery_v(brick)
    print("battery %.2f V" % volts)
    if MIN_BATTERY_V > 0 and volts < MIN_BATTERY_V:
        raise Abort("battery %.2f V below %g V: charge it (Km falls with the voltage)"
                    % (volts, MIN_BATTERY_V))
    if START_BUTTON:
        print("press a brick button to start")
        while not brick.buttons.pressed():
            wait(10)
        while brick.buttons.pressed():
            wait(10)
    left_s = START_DELAY_S
    while left_s > 0:
        print("starting in %g s" % left_s)
        step = 1.0 if left_s >= 1.0 else left_s
        wait(int(step * 1000))
        left_s -= step
    return volts


def stop_all(motors):
    for m in motors:
        try:
            m.stop()
            m.dc(0)
        except Exception:
            pass
''' + _FINISH + '''

def main(run, path):
    motors = ()
    fh = open(path, "w")
    fh.write(", ".join(COLUMNS) + "\\n")
    status = "error"
    try:
        brick = EV3Brick()
        motors = open_motors()
        status = run(fh, brick, motors)
    except Abort as exc:
        status = "aborted: %s" % exc
    except KeyboardInterrupt:
        status = "interrupted (KeyboardInterrupt)"
    except SystemExit:
        status = "interrupted (SystemExit)"
    except Exception as exc:
        status = "error: %r" % (exc,)
        finish(fh, motors, status)
        raise
    finish(fh, motors, status)
'''

_PYB_IDENT = Template('''\
#!/usr/bin/env pybricks-micropython
"""
$header

Identification test: square wave of TEST_AMP % at TEST_FREQ Hz on both motors for
N_STEPS * TS s. Writes ident.csv (time in ms, command %, angles deg; a row as it comes),
which `ev3drive identify --log ident.csv` reads. The motors stop on every exit.
"""
import math

from pybricks.ev3devices import Motor
from pybricks.hubs import EV3Brick
from pybricks.parameters import Direction, Port
from pybricks.tools import StopWatch, wait

$core
$common

def run(fh, brick, motors):
    left, right = motors
    wait_for_start(brick)
    left.reset_angle(0)
    right.reset_angle(0)
    watch = StopWatch()
    n = 0
    for k in range(N_STEPS + 1):
        deadline = k * TS_MS
        now = watch.time()
        if now < deadline:
            wait(deadline - now)
        start = watch.time()
        a_left = left.angle()
        a_right = right.angle()
        cmd = int(test_command(k))
        left.dc(cmd)
        right.dc(cmd)
        fh.write(", ".join(str(v) for v in (start, cmd, cmd, a_left, a_right)) + "\\n")
        fh.flush()
        n += 1
    return "completed: %d samples written to ident.csv" % n


main(run, "ident.csv")
''')

_PYB_CONTROL = Template('''\
#!/usr/bin/env pybricks-micropython
"""
$header

$purpose

Control loop: both wheels follow the reference for N_STEPS * TS s. Writes $log_name, a row as
it comes: the sample index k on the Ts grid, time and period in ms (the actual start of the
sample and the time since the previous one), reference, controller output u, command, measured
angle per wheel, overrun (grid samples skipped after this one: 0 on time) and the battery
voltage. The last line says how the run ended. The motors stop on every exit.
"""
import math

from pybricks.ev3devices import Motor
from pybricks.hubs import EV3Brick
from pybricks.parameters import Direction, Port
from pybricks.tools import StopWatch, wait

$core
$common

def run(fh, brick, motors):
    left, right = motors
    volts = wait_for_start(brick)
    left.reset_angle(0)
    right.reset_angle(0)
    ctrl = (Controller(), Controller())
    sync = Sync()
    guard = Guard()
    held = [0.0, 0.0]
    rows = 0
    skipped = 0
    prev = 0
    k = 0
    kprev = -1
    watch = StopWatch()
    while k <= N_STEPS:
        deadline = k * TS_MS
        now = watch.time()
        if now < deadline:
            wait(deadline - now)
        start = watch.time()
        angles = (left.angle(), right.angle())
        ref = reference(k)
        v = sync.update(ref, angles, k, kprev)
        us = [0.0, 0.0]
        cmds = [0.0, 0.0]
        for w in (0, 1):
            u, cmd = ctrl[w].update(ref, angles[w], v if w == 0 else -v)
            if DELAY:
                cmd, held[w] = held[w], cmd
            us[w] = u
            cmds[w] = cmd
        left.dc(int(cmds[0]))
        right.dc(int(cmds[1]))
        if k % BATTERY_EVERY == 0:
            volts = battery_v(brick)
        done = watch.time()
        nxt = k + 1
        if done > nxt * TS_MS:  # late: on to the first grid sample not yet begun
            nxt = (done + TS_MS - 1) // TS_MS
        skipped += nxt - k - 1
        log_row(fh, (k, start, start - prev if rows else 0, ref, ref, us[0], us[1],
                     int(cmds[0]), int(cmds[1]), angles[0], angles[1], nxt - k - 1, volts))
        rows += 1
        reason = guard.check(k * TS, (ref - angles[0], ref - angles[1]), cmds)
        if reason is not None:
            raise Abort("at sample %d (t = %.3f s): %s" % (k, k * TS, reason))
        prev = start
        kprev = k
        k = nxt
    return "completed: %d samples, %d skipped after overruns, written to $log_name" % (
        rows, skipped)


main(run, "$log_name")
''')


_EV3DEV_COMMON = '''
N_STEPS = $n_steps
COLUMNS = $columns
MOTOR = "$motor"  # large, medium or auto (any tacho motor)
POLARITY = ("$left_pol", "$right_pol")
START_DELAY_S = $start_delay
START_BUTTON = $start_button
MIN_BATTERY_V = $min_battery
BATTERY_EVERY = $battery_every  # samples between battery readings


class Stopped(Exception):
    """SIGTERM or SIGHUP (a kill, or the SSH session closing)."""


def _on_signal(signum, frame):
    raise Stopped("signal %d" % signum)


def open_motor(address, polarity):
    if MOTOR == "large":
        m = LargeMotor(address)
    elif MOTOR == "medium":
        m = MediumMotor(address)
    else:
        m = Motor(address)
    m.polarity = polarity
    return m


def battery_v(power):
    if power is None:
        return float("nan")
    return power.measured_volts


def open_power():
    try:
        return PowerSupply()
    except Exception:
        if MIN_BATTERY_V > 0:
            raise Abort("no battery reading (power_supply): export with --min-battery 0 to "
                        "run without the check")
        return None


def wait_for_start(power):
    volts = battery_v(power)
    print("battery %.2f V" % volts)
    if MIN_BATTERY_V > 0 and not volts >= MIN_BATTERY_V:
        raise Abort("battery %.2f V below %g V: charge it (Km falls with the voltage)"
                    % (volts, MIN_BATTERY_V))
    if START_BUTTON:
        from ev3dev2.button import Button

        print("press a brick button to start")
        Button().wait_for_bump(["up", "down", "left", "right", "enter"])
    left_s = START_DELAY_S
    while left_s > 0:
        print("starting in %g s" % left_s)
        step = 1.0 if left_s >= 1.0 else left_s
        time.sleep(step)
        left_s -= step
    return volts


def stop_all(motors):
    for m in motors:
        try:
            m.stop()
            m.duty_cycle_sp = 0
        except Exception:
            pass
''' + _FINISH + '''

def main(run, default_path):
    path = sys.argv[1] if len(sys.argv) > 1 else default_path
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _on_signal)
    motors = []
    fh = open(path, "w")
    fh.write(",".join(COLUMNS) + "\\n")
    fh.flush()
    status = "error"
    code = 0
    try:
        motors.append(open_motor($out_left, POLARITY[0]))
        motors.append(open_motor($out_right, POLARITY[1]))
        status = run(fh, open_power(), motors, path)
    except Abort as exc:
        status, code = "aborted: %s" % exc, 1
    except KeyboardInterrupt:
        status, code = "interrupted (SIGINT, Ctrl-C)", 130
    except Stopped as exc:
        status, code = "interrupted (%s)" % exc, 143
    except BaseException as exc:
        finish(fh, motors, "error: %r" % (exc,))
        raise
    finish(fh, motors, status)
    sys.exit(code)
'''

_EV3DEV_IDENT = Template('''\
#!/usr/bin/env python3
"""
$header

Identification test: square wave of TEST_AMP % at TEST_FREQ Hz on both motors for
N_STEPS * TS s. Writes ident.csv (time in s, command %, angles deg; a row as it comes; or the
path given as the first argument), which `ev3drive identify --log ident.csv` reads. The motors
stop on every exit (end, error, Ctrl-C, SIGTERM, SIGHUP).
"""
import math
import signal
import sys
import time

from ev3dev2.motor import LargeMotor, MediumMotor, Motor, $out_left, $out_right
from ev3dev2.power import PowerSupply

$core
$common

def run(fh, power, motors, path):
    left, right = motors
    wait_for_start(power)
    for m in motors:
        m.position = 0
        m.duty_cycle_sp = 0
        m.run_direct()
    n = 0
    t0 = time.monotonic()
    for k in range(N_STEPS + 1):
        deadline = t0 + k * TS
        now = time.monotonic()
        if now < deadline:
            time.sleep(deadline - now)
        start = time.monotonic() - t0
        a_left = left.position
        a_right = right.position
        cmd = int(test_command(k))
        left.duty_cycle_sp = cmd
        right.duty_cycle_sp = cmd
        log_row(fh, (start, cmd, cmd, a_left, a_right))
        n += 1
    return "completed: %d samples written to %s" % (n, path)


main(run, "ident.csv")
''')

_EV3DEV_CONTROL = Template('''\
#!/usr/bin/env python3
"""
$header

$purpose

Control loop: both wheels follow the reference for N_STEPS * TS s. Writes $log_name (or the
path given as the first argument), a row as it comes: the sample index k on the Ts grid, time
and period in s (the actual start of the sample and the time since the previous one),
reference, controller output u, command, measured angle per wheel, overrun (grid samples
skipped after this one: 0 on time) and the battery voltage. The last line says how the run
ended. The motors stop on every exit (end, abort, error, Ctrl-C, SIGTERM, SIGHUP).
"""
import math
import signal
import sys
import time

from ev3dev2.motor import LargeMotor, MediumMotor, Motor, $out_left, $out_right
from ev3dev2.power import PowerSupply

$core
$common$live_code

def run(fh, power, motors, path):
    left, right = motors
    volts = wait_for_start(power)
    for m in motors:
        m.position = 0
        m.duty_cycle_sp = 0
        m.run_direct()
    ctrl = (Controller(), Controller())
    sync = Sync()
    guard = Guard()$live_init
    held = [0.0, 0.0]
    rows = 0
    skipped = 0
    prev = 0.0
    k = 0
    kprev = -1
    t0 = time.monotonic()
    while k <= N_STEPS:
        deadline = t0 + k * TS
        now = time.monotonic()
        if now < deadline:
            time.sleep(deadline - now)
        start = time.monotonic() - t0$live_poll
        angles = (left.position, right.position)
        ref = reference(k)
        v = sync.update(ref, angles, k, kprev)
        us = [0.0, 0.0]
        cmds = [0.0, 0.0]
        for w in (0, 1):
            u, cmd = ctrl[w].update(ref, angles[w], v if w == 0 else -v)
            if DELAY:
                cmd, held[w] = held[w], cmd
            us[w] = u
            cmds[w] = cmd
        left.duty_cycle_sp = int(cmds[0])
        right.duty_cycle_sp = int(cmds[1])
        if k % BATTERY_EVERY == 0:
            volts = battery_v(power)
        done = time.monotonic() - t0
        nxt = k + 1
        if done > nxt * TS:  # late: on to the first grid sample not yet begun
            nxt = int(done / TS)
            if nxt * TS < done:
                nxt += 1
        skipped += nxt - k - 1
        log_row(fh, (k, start, start - prev if rows else 0.0, ref, ref, us[0], us[1],
                     int(cmds[0]), int(cmds[1]), angles[0], angles[1], nxt - k - 1, volts))
        rows += 1
        reason = guard.check(k * TS, (ref - angles[0], ref - angles[1]), cmds)
        if reason is not None:
            raise Abort("at sample %d (t = %.3f s): %s" % (k, k * TS, reason))
        prev = start
        kprev = k
        k = nxt
    return "completed: %d samples, %d skipped after overruns, written to %s" % (
        rows, skipped, path)


main(run, "$log_name")
''')


#: The control loop's live-tuning hooks, empty in the exported programs (see
#: :func:`ev3dev_live_program`).
_NO_LIVE = {"live_code": "", "live_init": "", "live_poll": ""}

_EV3DEV_LIVE = Template('''

# ---- live tuning: parameter lines on standard input, applied at a sample boundary ----
import os
import select

LIVE_TIMEOUT_S = $timeout  # s of the brick's clock without a line from the host: stop
KC_RANGE = $kc_range  # the certified Kc range, %/deg (None: not checked here): outside, override
LIVE_MAX_TAPS = $max_taps  # coefficients per polynomial a change may bring
LIVE_MAX_LINE = $max_line  # bytes a line may hold: past it, the line is dropped to its end


def _hex_list(text):
    if text == "":
        return ()
    return tuple(float.fromhex(v) for v in text.split(","))


def open_keys():
    """The brick's keys (None where there are none: then only the host can stop the run)."""
    try:
        from ev3dev2.button import Button

        return Button()
    except Exception:
        return None


class Live:
    """The host's lines, read without blocking at the start of each sample.

    h [K]: a heartbeat (the host has seen row K); set SEQ kc=X num=X,.. den=X,.. [ff=X,..]
    [aw=X] [override] (hex floats): new coefficients from this sample on; stop: stop now.
    No line for LIVE_TIMEOUT_S of the brick's clock: the link is gone, the motors stop. A
    change that is malformed or outside KC_RANGE (without override) is refused and the loop
    keeps the last good values.
    """

    def __init__(self, ctrls):
        self.ctrls = ctrls
        self.fd = sys.stdin.fileno()
        self.buf = b""
        self.dropping = False  # inside a line longer than LIVE_MAX_LINE: skip to its end
        self.eof = False
        self.heard = None
        self.keys = open_keys()
        print("live: ready; Kc range %s; link timeout %g s; brick keys %s"
              % ("%r to %r" % KC_RANGE if KC_RANGE is not None else "not checked here",
                 LIVE_TIMEOUT_S, "stop the run" if self.keys is not None else "not found"))

    def _lines(self):
        lines = []
        for _ in range(16):  # at most 64 kB a sample: a flooding host cannot hold the loop
            if self.eof or not select.select([self.fd], [], [], 0)[0]:
                break
            data = os.read(self.fd, 4096)
            if not data:
                self.eof = True  # the host closed its side: the timeout runs from here
                break
            done = (self.buf + data).split(b"\\n")
            self.buf = done.pop()
            if self.dropping and done:
                done.pop(0)  # the end of the line too long to keep
                self.dropping = False
            lines.extend(done)
            if len(self.buf) > LIVE_MAX_LINE:  # no newline in sight: keep no more of it
                if not self.dropping:
                    print("live: refused a line of more than %d bytes; dropped up to its "
                          "end" % LIVE_MAX_LINE)
                self.buf = b""
                self.dropping = True
        return lines

    def poll(self, now, k):
        """Take the host's lines at the start of sample k (brick time now, s)."""
        if self.heard is None:
            self.heard = now
        for line in self._lines():
            self.heard = now
            self.line(line.decode("utf-8", "replace").strip(), k)
        if self.keys is not None and self.keys.any():
            raise Abort("stopped by a brick key at sample %d" % k)
        if now - self.heard > LIVE_TIMEOUT_S:
            raise Abort("link lost: nothing from the host since t = %r s, more than %g s, "
                        "at sample %d" % (self.heard, LIVE_TIMEOUT_S, k))

    def line(self, text, k):
        words = text.split()
        if not words or words[0] == "h":
            return
        if words[0] == "stop":
            raise Abort("stopped from the host at sample %d" % k)
        if words[0] != "set" or len(words) < 2:
            print("live: refused %r at sample %d: not a live command" % (text[:60], k))
            return
        try:
            new = self.parse(words[2:])
        except ValueError as exc:
            print("live: set %s refused at sample %d: %s; keeping the last good values"
                  % (words[1][:20], k, exc))
            return
        self.apply(new)
        print("live: set %s applied at sample %d: Kc %r%s"
              % (words[1][:20], k, new["kc"], " (override)" if new["override"] else ""))

    def parse(self, words):
        got = {"override": False, "ff": (), "aw": 0.0}
        for w in words:
            if w == "override":
                got["override"] = True
                continue
            key, eq, val = w.partition("=")
            if not eq or key not in ("kc", "num", "den", "ff", "aw"):
                raise ValueError("unknown field %r" % w[:30])
            got[key] = float.fromhex(val) if key in ("kc", "aw") else _hex_list(val)
        for key in ("kc", "num", "den"):
            if key not in got:
                raise ValueError("no %s" % key)
        taps = (got["num"], got["den"], got["ff"])
        if not all(math.isfinite(v) for t in taps for v in t) or not all(
                math.isfinite(got[key]) for key in ("kc", "aw")):
            raise ValueError("a value is not finite")
        if not got["num"] or not got["den"] or got["den"][0] == 0.0:
            raise ValueError("num and den need a coefficient each, den[0] not 0")
        if max(len(t) for t in taps) > LIVE_MAX_TAPS:
            raise ValueError("more than %d coefficients" % LIVE_MAX_TAPS)
        if KC_RANGE is not None and not got["override"] and not (
                KC_RANGE[0] <= got["kc"] <= KC_RANGE[1]):
            raise ValueError("Kc %r is outside the certified range %r to %r (override to run "
                             "it anyway)" % (got["kc"], KC_RANGE[0], KC_RANGE[1]))
        return got

    def apply(self, new):
        global NUM, DEN, FF, NB, NA, NF, NH, AW_BETA
        NUM, DEN, FF, AW_BETA = new["num"], new["den"], new["ff"], new["aw"]
        NB, NA, NF = len(NUM), len(DEN), len(FF)
        nh = max(NB, NA, NF)
        if nh > NH:  # longer polynomials: the histories grow, their past kept
            for c in self.ctrls:
                for h in (c.hin, c.hout, c.href):
                    h.extend([0.0] * (nh - NH))
            NH = nh
# ---- end of live tuning ---------------------------------------------------------------
''')

#: What the live program says it is for (its docstring).
_LIVE_PURPOSE = (
    "LIVE TUNING: the lab's control loop, taking new coefficients from the host (ev3drive's\n"
    "studio) on standard input at a sample boundary; it stops the motors when the host is\n"
    "silent for LIVE_TIMEOUT_S, when the host says stop, or when a brick key is pressed.")

#: Most coefficients a live change may bring per polynomial (a PID with its filter has 3).
LIVE_MAX_TAPS = 16
#: Longest line the live program keeps (a change of LIVE_MAX_TAPS taps per polynomial in hex
#: floats is about 1.2 kB); the input buffer never holds more.
LIVE_MAX_LINE = 4096


def ev3dev_live_program(spec: ExportSpec, kc_range: tuple[float, float] | None,
                        timeout_s: float) -> str:
    """The ev3dev2 control loop with live tuning (``live_loop.py``).

    The exported ``control_loop.py`` with three hooks: at the start of every sample it reads
    the host's lines without blocking (heartbeats, new coefficients, stop), applies a change
    from that sample on, refuses one outside ``kc_range`` unless the line says ``override``,
    stops on a brick key, and ends the run (motors stopped) once no line has come for
    ``timeout_s`` s of the brick's clock. The line protocol is in the program's ``Live``.

    Parameters
    ----------
    spec : ExportSpec
        A feedback controller on the angle error (``controller.input == "error"``).
    kc_range : (float, float) or None
        The certified Kc range, %/deg (None: the brick does not check the gain; a controller
        family's changes, certified by the host).
    timeout_s : float
        How long the brick runs on the last good values without hearing the host, s.

    Raises
    ------
    ParameterError
        For an open-loop controller, an empty or non-finite range, or a timeout not > 0.
    """
    import math

    from ev3drive.errors import ParameterError

    if spec.controller.input != "error":
        raise ParameterError("--controller", "open-loop", "live tuning changes a feedback "
                             "controller on the angle error: use closed-loop")
    lo, hi = (float(v) for v in kc_range) if kc_range is not None else (0.0, 0.0)
    if kc_range is not None and not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ParameterError("kc_range", f"{lo!r} to {hi!r}", "must be a finite range of "
                             "positive gains, low to high")
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ParameterError("timeout", timeout_s, "must be a positive number of seconds")
    out = dict(out_left=f"OUTPUT_{spec.left_port}", out_right=f"OUTPUT_{spec.right_port}")
    common = Template(_EV3DEV_COMMON).substitute(
        n_steps=spec.n_steps, columns=_columns(CONTROL_COLUMNS, "s"), **out, **_safety(spec))
    code = _EV3DEV_LIVE.substitute(
        timeout=py_float(timeout_s), max_taps=LIVE_MAX_TAPS, max_line=LIVE_MAX_LINE,
        kc_range="None" if kc_range is None else f"({py_float(lo)}, {py_float(hi)})")
    return _EV3DEV_CONTROL.substitute(
        header=header_comment(spec, "ev3dev2 control loop (live tuning)", ""),
        core=core_source(spec), common=common, log_name="live.csv", purpose=_LIVE_PURPOSE,
        live_code=code.rstrip("\n"), live_init="\n    live = Live(ctrl)",
        live_poll="\n        live.poll(start, k)", **out)


def _columns(names: tuple[str, ...], time_unit: str) -> str:
    cols = [f"{n}_{time_unit}" if n in ("time", "period") else n for n in names]
    return "(" + ", ".join(f'"{n}"' for n in cols) + ")"


def _safety(spec: ExportSpec) -> dict[str, object]:
    return dict(start_delay=py_float(spec.start_delay_s), start_button=spec.start_button,
                min_battery=py_float(spec.min_battery_v), motor=spec.motor,
                battery_every=battery_every(spec),
                left_pol=spec.left_polarity, right_pol=spec.right_polarity,
                end_mark=END_MARK)


def _loop_files(spec: ExportSpec, ext: str) -> list[tuple[str, ExportSpec, str, str]]:
    return [(stem + ext, s, log, why) for stem, s, log, why in loop_programs(spec)]


def pybricks_programs(spec: ExportSpec) -> dict[str, str]:
    """``{"ident_test.py", "control_loop.py", "loop_probe.py"}`` for Pybricks MicroPython."""
    ts_ms = _ts_ms(spec)
    dirs = {"normal": "Direction.CLOCKWISE", "inversed": "Direction.COUNTERCLOCKWISE"}
    files = {}
    runs = [("ident_test.py", spec, "ident.csv", "", _PYB_IDENT, spec.ident_n_steps,
             "Pybricks identification test")]
    runs += [(name, s, log, why, _PYB_CONTROL, s.n_steps,
              "Pybricks control loop" + (" (loop-time probe)" if log == PROBE_LOG else ""))
             for name, s, log, why in _loop_files(spec, ".py")]
    for name, s, log, why, tmpl, n, what in runs:
        cols = IDENT_COLUMNS if name == "ident_test.py" else CONTROL_COLUMNS
        common = Template(_PYB_COMMON).substitute(
            n_steps=n, ts_ms=ts_ms, columns=_columns(cols, "ms"), left=s.left_port,
            right=s.right_port, left_dir=dirs[s.left_polarity],
            right_dir=dirs[s.right_polarity], **_safety(s))
        files[name] = tmpl.substitute(header=header_comment(s, what, ""), core=core_source(s),
                                      common=common, log_name=log, purpose=why)
    return files


def ev3dev_programs(spec: ExportSpec) -> dict[str, str]:
    """``{"ident_test.py", "control_loop.py", "loop_probe.py"}`` for ev3dev2 Python."""
    out = dict(out_left=f"OUTPUT_{spec.left_port}", out_right=f"OUTPUT_{spec.right_port}")
    files = {}
    runs = [("ident_test.py", spec, "ident.csv", "", _EV3DEV_IDENT, spec.ident_n_steps,
             "ev3dev2 identification test")]
    runs += [(name, s, log, why, _EV3DEV_CONTROL, s.n_steps,
              "ev3dev2 control loop" + (" (loop-time probe)" if log == PROBE_LOG else ""))
             for name, s, log, why in _loop_files(spec, ".py")]
    for name, s, log, why, tmpl, n, what in runs:
        cols = IDENT_COLUMNS if name == "ident_test.py" else CONTROL_COLUMNS
        common = Template(_EV3DEV_COMMON).substitute(
            n_steps=n, columns=_columns(cols, "s"), **out, **_safety(s))
        files[name] = tmpl.substitute(header=header_comment(s, what, ""), core=core_source(s),
                                      common=common, log_name=log, purpose=why, **out,
                                      **_NO_LIVE)
    return files
