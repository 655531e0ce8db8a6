"""Generated C (C99) for ev3dev's sysfs tacho-motor interface.

Files: ``controller.h``/``controller.c`` (the hardware-free controller core: coefficient arrays
as exact hexadecimal literals, the direct-form difference equation, rounding, saturation, the
synchronisation layer, the reference and the test signal), ``ev3_sysfs.h`` (motor lookup by
port address and type, ``run-direct``, ``duty_cycle_sp``, ``position``, the battery, the brick
buttons, the clock, the signals that stop the motors), ``control_loop.c``, ``ident_test.c`` and
a ``Makefile``.

The programs keep the ev3dev2 programs' contract (:mod:`ev3drive.export.python_targets`) in
the same arithmetic and order: the log columns of
:data:`~ev3drive.export.program_core.CONTROL_COLUMNS` and its end line, the skip to the first
grid sample not yet begun after a late one, the abort guard, the battery check, the button and
the countdown; under :mod:`ev3drive.export.sil_c` the two write the same rows.
"""

from __future__ import annotations

from string import Template

from ev3drive.export.program_core import (
    CONTROL_COLUMNS,
    IDENT_COLUMNS,
    PROBE_LOG,
    battery_every,
    header_comment,
    loop_programs,
)
from ev3drive.export.spec import PHASE_EPS, ExportSpec, c_float

__all__ = ["c_programs", "CFLAGS"]

#: The flags the SIL test compiles with (and the generated Makefile uses).
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


def _comment(spec: ExportSpec, what: str) -> str:
    body = header_comment(spec, what, " * ")
    return "/*\n" + body + "\n */"


_H = Template('''\
$comment
#ifndef EV3DRIVE_CONTROLLER_H
#define EV3DRIVE_CONTROLLER_H

#define EV3_NB $nb /* numerator coefficients */
#define EV3_NA $na /* denominator coefficients */
#define EV3_NF $nf /* reference feedforward coefficients (0: none) */
#define EV3_NH $nh /* history length max(NB, NA, NF) */
#define EV3_INPUT_ERROR $input_error /* 1: x = ref - angle; 0: x = ref */
#define EV3_DELAY $delay /* 1: the command computed at t_k is applied at t_{k+1} */
#ifndef EV3_N_STEPS
#define EV3_N_STEPS $n_steps /* control run: EV3_N_STEPS + 1 samples */
#endif
#ifndef EV3_IDENT_N_STEPS
#define EV3_IDENT_N_STEPS $ident_n_steps /* identification test */
#endif
#define EV3_LEFT_PORT '$left'
#define EV3_RIGHT_PORT '$right'
/* the abort guard: |error| above EV3_ABORT_ERROR deg, or |command| at or above
 * EV3_ABORT_COMMAND %, for EV3_ABORT_AFTER s of the Ts grid on either wheel (0: that bound
 * off) */
#define EV3_ABORT_ERROR $abort_error
#define EV3_ABORT_COMMAND $abort_command
#define EV3_ABORT_AFTER $abort_after
#define EV3_BATTERY_EVERY $battery_every /* samples between battery readings in the log */
/* the motors' driver_name ($motor; "": any tacho motor) */
#define EV3_MOTOR_DRIVER "$motor_driver"
#define EV3_LEFT_INVERSED $left_inversed /* 1: the motor is mounted mirrored */
#define EV3_RIGHT_INVERSED $right_inversed
#ifndef EV3_START_DELAY_S
#define EV3_START_DELAY_S $start_delay /* countdown before the motors move, s */
#endif
#define EV3_MIN_BATTERY_V $min_battery /* refuse to start below this, V (0: no check) */
#define EV3_START_BUTTON $start_button /* 1: wait for a press of a brick button first */

extern const double EV3_TS; /* s */
extern const double EV3_NUM[EV3_NB];
extern const double EV3_DEN[EV3_NA];
extern const double EV3_FF[]; /* EV3_NF entries used (one placeholder when EV3_NF is 0) */
extern const double EV3_AW_BETA; /* back-calculation anti-windup weight, 0: none */
extern const double EV3_LIM;
extern const double EV3_SYNC_KP; /* synchronisation layer, %/deg (0 and 0: off) */
extern const double EV3_SYNC_KI; /* %/(deg s) */

/* One wheel's controller state: input, output and reference histories, newest first. */
typedef struct {
    double in[EV3_NH];
    double out[EV3_NH];
    double ref[EV3_NH];
} ev3_ctrl;

/* The synchronisation layer's state: the integral of e_left - e_right, deg s. */
typedef struct {
    double total;
} ev3_sync;

void ev3_ctrl_init(ev3_ctrl *c);
/* Advance one sample on input x, reference r (for the feedforward) and v, the
 * synchronisation layer's share; return the unrounded output u. */
double ev3_ctrl_step(ev3_ctrl *c, double x, double r, double v);
/* Form the input from ref and the measured angle (deg), step with the synchronisation
 * layer's share v (0: none); store u, return the command. */
double ev3_ctrl_update(ev3_ctrl *c, double ref, double angle, double v, double *u);
void ev3_sync_init(ev3_sync *s);
/* The synchronisation layer's v at sample k (kprev: the previous sample run, -1 at the
 * start): added to the left wheel's output and taken from the right's. */
double ev3_sync_update(ev3_sync *s, double ref, double angle_left, double angle_right, long k,
                       long kprev);
double ev3_round_half_away(double x);
double ev3_saturate(double x);
/* The angle reference at sample k (t = k * EV3_TS), deg. */
double ev3_reference(long k);
/* The identification test's command at sample k (square wave, rounded, saturated), %. */
double ev3_test_command(long k);

#endif
''')

_C = Template('''\
$comment
#include <math.h>

#include "controller.h"

const double EV3_TS = $ts; /* $ts_dec */
const double EV3_NUM[EV3_NB] = {$num}; /* $num_dec */
const double EV3_DEN[EV3_NA] = {$den}; /* $den_dec */
const double EV3_FF[] = {$ff}; /* $ff_dec */
const double EV3_AW_BETA = $aw_beta; /* $aw_beta_dec */
const double EV3_LIM = $lim;
const double EV3_SYNC_KP = $sync_kp; /* $sync_kp_dec */
const double EV3_SYNC_KI = $sync_ki; /* $sync_ki_dec */

/* the reference: ev3drive.model.signals' code (0 zero, 1 step, 2 ramp, 3 square, 4
 * triangle), amplitude, frequency, start and hold (from REF_HOLD on, the value at REF_HOLD) */
static const int REF_CODE = $ref_code; /* $ref_kind */
static const double REF_AMP = $ref_amp; /* $ref_amp_dec */
static const double REF_FREQ = $ref_freq; /* Hz, $ref_freq_dec */
static const double REF_START = $ref_start; /* s, $ref_start_dec */
static const double REF_HOLD = $ref_hold; /* s, $ref_hold_dec */
static const double TEST_AMP = $test_amp; /* %, $test_amp_dec */
static const double TEST_FREQ = $test_freq; /* Hz, $test_freq_dec */
static const double PHASE_EPS = $phase_eps; /* 1e-9 periods */

void ev3_ctrl_init(ev3_ctrl *c)
{
    int i;
    for (i = 0; i < EV3_NH; i++) {
        c->in[i] = 0.0;
        c->out[i] = 0.0;
        c->ref[i] = 0.0;
    }
}

double ev3_ctrl_step(ev3_ctrl *c, double x, double r, double v)
{
    int i;
    double acc, u_c, u;
    for (i = EV3_NH - 1; i > 0; i--) {
        c->in[i] = c->in[i - 1];
        c->out[i] = c->out[i - 1];
        c->ref[i] = c->ref[i - 1];
    }
    c->in[0] = x;
    c->ref[0] = r;
    acc = 0.0;
    for (i = 0; i < EV3_NB; i++)
        acc += EV3_NUM[i] * c->in[i];
    for (i = 0; i < EV3_NF; i++)
        acc += EV3_FF[i] * c->ref[i];
    for (i = 1; i < EV3_NA; i++)
        acc -= EV3_DEN[i] * c->out[i];
    u_c = acc / EV3_DEN[0];
    u = u_c + v;
    /* back-calculation anti-windup: the recursion keeps what the saturation let through */
    c->out[0] = u_c + EV3_AW_BETA * (ev3_saturate(u) - u);
    return u;
}

double ev3_round_half_away(double x)
{
    /* exact for every double (floor(|x| + 0.5) rounds 0.49999999999999994 up): the operations
     * of ev3drive.model.controllers.round_half_away */
    double a = fabs(x), f = fmod(a, 1.0), r = a - f;
    if (f >= 0.5)
        r += 1.0;
    return copysign(r, x);
}

double ev3_saturate(double x)
{
    double y = (-EV3_LIM > x) ? -EV3_LIM : x; /* max(x, -LIM) */
    return (EV3_LIM < y) ? EV3_LIM : y;       /* min(y, LIM) */
}

double ev3_ctrl_update(ev3_ctrl *c, double ref, double angle, double v, double *u)
{
    double x = EV3_INPUT_ERROR ? ref - angle : ref;
    *u = ev3_ctrl_step(c, x, ref, v);
    return ev3_saturate(ev3_round_half_away(*u));
}

void ev3_sync_init(ev3_sync *s)
{
    s->total = 0.0;
}

double ev3_sync_update(ev3_sync *s, double ref, double angle_left, double angle_right, long k,
                       long kprev)
{
    double e_d, dt;
    if (EV3_SYNC_KP == 0.0 && EV3_SYNC_KI == 0.0)
        return 0.0;
    e_d = (ref - angle_left) - (ref - angle_right);
    /* the time since the last sample: Ts, or the skipped grid samples' time after a late
     * one (the simulator's schedule interval) */
    dt = (kprev < 0 || k - kprev == 1) ? EV3_TS : (double)k * EV3_TS - (double)kprev * EV3_TS;
    s->total += e_d * dt;
    return EV3_SYNC_KP * e_d + EV3_SYNC_KI * s->total;
}

/* ev3drive.model.signals.signal_value, operation for operation (tau and freq are never
 * negative, so fmod is Python's %) */
static double ev3_signal_value(int code, double amp, double freq, double start, double t,
                               double hold)
{
    double tau, phase;
    if (t > hold)
        t = hold;
    if (code == 0 || t < start)
        return 0.0;
    tau = t - start;
    if (code == 1)
        return amp;
    if (code == 2)
        return amp * tau;
    if (code == 3) {
        phase = fmod(tau * freq + PHASE_EPS, 1.0);
        return phase < 0.5 ? amp : -amp;
    }
    phase = fmod(tau * freq, 1.0);
    if (phase < 0.5)
        return amp * phase / freq;
    return amp * (1.0 - phase) / freq;
}

double ev3_reference(long k)
{
    return ev3_signal_value(REF_CODE, REF_AMP, REF_FREQ, REF_START, (double)k * EV3_TS,
                            REF_HOLD);
}

double ev3_test_command(long k)
{
    double v = ev3_signal_value(3, TEST_AMP, TEST_FREQ, 0.0, (double)k * EV3_TS, INFINITY);
    return ev3_saturate(ev3_round_half_away(v));
}
''')

_SYSFS = Template('''\
/* ev3dev sysfs tacho-motor access, generated by ev3drive $version.
 * A motor is /sys/class/tacho-motor/motorN; its "address" names the port (ev3-ports:outB).
 * Compile with -DEV3_SYSFS_ROOT='"/some/dir"' to point it elsewhere. */
#ifndef EV3DRIVE_SYSFS_H
#define EV3DRIVE_SYSFS_H

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <linux/input.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#ifndef EV3_SYSFS_ROOT
#define EV3_SYSFS_ROOT "/sys/class/tacho-motor"
#endif

#ifndef EV3_BATTERY_FILE
#define EV3_BATTERY_FILE "/sys/class/power_supply/lego-ev3-battery/voltage_now"
#endif

/* The brick's buttons (Linux input events), as python-ev3dev2's Button reads them. */
#ifndef EV3_BUTTON_DEVICE
#define EV3_BUTTON_DEVICE "/dev/input/by-path/platform-gpio_keys-event"
#endif

/* The signal that asked the program to stop (SIGINT: Ctrl-C, SIGTERM: a kill, SIGHUP: the SSH
 * session dropped), 0 while none did: the loop ends at the next sample and stops the motors. */
static volatile sig_atomic_t ev3_signal = 0;

static void ev3_on_signal(int sig)
{
    ev3_signal = sig;
}

static void ev3_catch_signals(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = ev3_on_signal; /* no SA_RESTART: a sleep returns at once */
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGHUP, &sa, NULL);
}

typedef struct {
    char dir[512];
    int duty_fd;
    int pos_fd;
} ev3_motor; /* positions count from 0 at ev3_open_both (it writes position = 0) */

static int ev3_write_attr(const char *dir, const char *attr, const char *value)
{
    char path[600];
    int fd;
    ssize_t n;
    snprintf(path, sizeof path, "%s/%s", dir, attr);
    fd = open(path, O_WRONLY | O_TRUNC);
    if (fd < 0)
        return -1;
    n = write(fd, value, strlen(value));
    close(fd);
    return n < 0 ? -1 : 0;
}

/* The first line of the attribute `attr` of the motor in `dir` ("" when unreadable). */
static void ev3_read_attr(const char *dir, const char *attr, char *out, size_t n)
{
    char path[600];
    FILE *f;
    snprintf(path, sizeof path, "%s/%s", dir, attr);
    f = fopen(path, "r");
    if (f == NULL || fgets(out, (int)n, f) == NULL)
        out[0] = 0;
    if (f != NULL)
        fclose(f);
    out[strcspn(out, "\\r\\n")] = 0;
}

/* Find the tacho motor on output port `port` ('A'..'D') and open duty_cycle_sp and position:
 * 0, -1 (none there) or -2 (not the motor type the program was exported for). */
static int ev3_motor_open(ev3_motor *m, char port)
{
    DIR *d = opendir(EV3_SYSFS_ROOT);
    struct dirent *e;
    char path[600], addr[64], driver[64];
    if (d == NULL)
        return -1;
    while ((e = readdir(d)) != NULL) {
        FILE *f;
        size_t len;
        if (strncmp(e->d_name, "motor", 5) != 0)
            continue;
        snprintf(m->dir, sizeof m->dir, "%s/%s", EV3_SYSFS_ROOT, e->d_name);
        snprintf(path, sizeof path, "%s/address", m->dir);
        f = fopen(path, "r");
        if (f == NULL)
            continue;
        if (fgets(addr, sizeof addr, f) == NULL)
            addr[0] = 0;
        fclose(f);
        len = strcspn(addr, "\\r\\n");
        addr[len] = 0;
        if (len >= 4 && addr[len - 1] == port && strncmp(addr + len - 4, "out", 3) == 0) {
            closedir(d);
            ev3_read_attr(m->dir, "driver_name", driver, sizeof driver);
            if (EV3_MOTOR_DRIVER[0] && strcmp(driver, EV3_MOTOR_DRIVER) != 0) {
                fprintf(stderr, "the motor on port %c is %s, not %s: export with --motor auto "
                        "or the motor's type\\n", port, driver[0] ? driver : "of no known type",
                        EV3_MOTOR_DRIVER);
                return -2;
            }
            snprintf(path, sizeof path, "%s/duty_cycle_sp", m->dir);
            m->duty_fd = open(path, O_WRONLY);
            snprintf(path, sizeof path, "%s/position", m->dir);
            m->pos_fd = open(path, O_RDONLY);
            return (m->duty_fd < 0 || m->pos_fd < 0) ? -1 : 0;
        }
    }
    closedir(d);
    return -1;
}

static long ev3_motor_position(ev3_motor *m)
{
    char buf[32];
    ssize_t n = pread(m->pos_fd, buf, sizeof buf - 1, 0);
    if (n <= 0)
        return 0;
    buf[n] = 0;
    return strtol(buf, NULL, 10);
}

static void ev3_motor_duty(ev3_motor *m, int duty)
{
    char buf[16];
    int n = snprintf(buf, sizeof buf, "%d", duty);
    if (pwrite(m->duty_fd, buf, (size_t)n, 0) < 0)
        perror("duty_cycle_sp");
}

/* CLOCK_MONOTONIC in s: the whole nanosecond count, divided once (exact until 2^53 ns, 104
 * days of uptime), so a time is one rounding of the clock's count. */
static double ev3_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)((long long)ts.tv_sec * 1000000000LL + (long long)ts.tv_nsec) / 1e9;
}

/* Sleep until the CLOCK_MONOTONIC instant t, s, rounded to the nanosecond (a signal ends the
 * sleep). */
static void ev3_sleep_until(double t)
{
    struct timespec ts;
    long long ns = llround(t * 1e9);
    ts.tv_sec = (time_t)(ns / 1000000000LL);
    ts.tv_nsec = (long)(ns % 1000000000LL);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0) {
        if (ev3_signal)
            return;
    }
}

/* The battery's voltage, V (ev3dev reports microvolts), or -1 when it cannot be read. */
static double ev3_battery_v(void)
{
    FILE *f = fopen(EV3_BATTERY_FILE, "r");
    long uv = 0;
    int ok;
    if (f == NULL)
        return -1.0;
    ok = fscanf(f, "%ld", &uv) == 1;
    fclose(f);
    return ok ? (double)uv / 1e6 : -1.0; /* python-ev3dev2's measured_volts */
}

/* One of the keys python-ev3dev2's wait_for_bump takes: up, down, left, right, enter. */
static int ev3_is_start_key(int code)
{
    return code == KEY_UP || code == KEY_DOWN || code == KEY_LEFT || code == KEY_RIGHT
           || code == KEY_ENTER;
}

/* Wait for a press and release of a brick button (0), or fail (-1: no button device, the
 * device ended, or a signal). */
static int ev3_wait_button(const char *what)
{
    struct input_event ev;
    int pressed = -1, fd = open(EV3_BUTTON_DEVICE, O_RDONLY);
    if (fd < 0) {
        fprintf(stderr, "%s: the brick buttons cannot be read (%s): export with "
                "--start-delay instead of --start-button (not starting)\\n", what,
                EV3_BUTTON_DEVICE);
        return -1;
    }
    fprintf(stderr, "%s: press a brick button to start\\n", what);
    for (;;) {
        ssize_t n = read(fd, &ev, sizeof ev);
        if (n < 0 && errno == EINTR && !ev3_signal)
            continue;
        if (n != (ssize_t)sizeof ev)
            break;
        if (ev.type != EV_KEY || !ev3_is_start_key(ev.code))
            continue;
        if (ev.value == 1) {
            pressed = ev.code;
        } else if (ev.value == 0 && ev.code == pressed) {
            close(fd);
            return 0;
        }
    }
    close(fd);
    if (!ev3_signal)
        fprintf(stderr, "%s: the brick buttons (%s) ended before a press and release (not "
                "starting)\\n", what, EV3_BUTTON_DEVICE);
    return -1;
}

/* Before the motors move: the battery check, the button (if asked for), then the countdown
 * (a signal ends each). */
static int ev3_start(const char *what, double *volts)
{
    double v = ev3_battery_v(), left_s = EV3_START_DELAY_S;
    *volts = v < 0.0 ? NAN : v;
    if (v < 0.0 && EV3_MIN_BATTERY_V > 0.0) {
        fprintf(stderr, "%s: the battery voltage cannot be read (%s): export with "
                "--min-battery 0 to run without the check (not starting)\\n", what,
                EV3_BATTERY_FILE);
        return -1;
    }
    if (EV3_MIN_BATTERY_V > 0.0 && v >= 0.0 && v < EV3_MIN_BATTERY_V) {
        fprintf(stderr, "%s: the battery reads %.2f V, below %.2f V: charge it (not "
                "starting)\\n", what, v, EV3_MIN_BATTERY_V);
        return -1;
    }
    if (v >= 0.0)
        fprintf(stderr, "%s: battery %.2f V\\n", what, v);
    if (EV3_START_BUTTON && ev3_wait_button(what) != 0)
        return -1;
    while (left_s > 0.0 && !ev3_signal) {
        double step = left_s >= 1.0 ? 1.0 : left_s;
        fprintf(stderr, "%s: starting in %g s (Ctrl-C to cancel)\\n", what, left_s);
        ev3_sleep_until(ev3_now() + step);
        left_s -= step;
    }
    return ev3_signal ? -1 : 0;
}

static int ev3_open_both(ev3_motor *left, ev3_motor *right)
{
    int l = ev3_motor_open(left, EV3_LEFT_PORT), r;
    r = l ? l : ev3_motor_open(right, EV3_RIGHT_PORT);
    if (l == -1 || r == -1)
        fprintf(stderr, "no tacho motor on port %c under %s\\n", l ? EV3_LEFT_PORT :
                EV3_RIGHT_PORT, EV3_SYSFS_ROOT);
    if (l || r)
        return -1;
    ev3_motor_duty(left, 0);
    ev3_motor_duty(right, 0);
    ev3_write_attr(left->dir, "polarity", EV3_LEFT_INVERSED ? "inversed" : "normal");
    ev3_write_attr(right->dir, "polarity", EV3_RIGHT_INVERSED ? "inversed" : "normal");
    ev3_write_attr(left->dir, "position", "0");
    ev3_write_attr(right->dir, "position", "0");
    ev3_write_attr(left->dir, "command", "run-direct");
    ev3_write_attr(right->dir, "command", "run-direct");
    return 0;
}

/* Stop first, then a duty of 0 for good measure (the Python programs' order). */
static void ev3_stop_both(ev3_motor *left, ev3_motor *right)
{
    ev3_write_attr(left->dir, "command", "stop");
    ev3_write_attr(right->dir, "command", "stop");
    ev3_motor_duty(left, 0);
    ev3_motor_duty(right, 0);
}

/* Every program's start: the signals caught, the log opened with its header, the battery,
 * button and countdown, the motors opened. The log, or NULL (the log says why, *code is the
 * exit status). */
static FILE *ev3_begin(const char *what, const char *path, const char *columns, ev3_motor *m,
                       double *volts, int *code)
{
    FILE *f;
    ev3_catch_signals();
    f = fopen(path, "w");
    *code = 1;
    if (f == NULL) {
        perror(path);
        return NULL;
    }
    fprintf(f, "%s\\n", columns);
    fflush(f);
    if (ev3_start(what, volts) != 0) {
        fprintf(f, "# end: %s before the start\\n", ev3_signal ? "interrupted" : "refused");
        fclose(f);
        *code = ev3_signal ? 128 + (int)ev3_signal : 1;
        return NULL;
    }
    if (ev3_open_both(&m[0], &m[1]) != 0) {
        fprintf(f, "# end: error: the motors are missing or of another type\\n");
        fclose(f);
        return NULL;
    }
    return f;
}

#endif
''')

_CONTROL = Template('''\
$comment
#define _POSIX_C_SOURCE 200809L
#include <math.h>

#include "controller.h"
#include "ev3_sysfs.h"

/* $purpose
 *
 * Control loop: both wheels follow the reference. Writes $log_name (or argv[1]) as it runs,
 * a row a sample, in the columns of the Python programs' log: the sample index k on the Ts
 * grid, time and period in s (the actual start of the sample and the time since the previous
 * one), reference, controller output u, command and angle per wheel, overrun (grid samples
 * skipped after this one: 0 on time) and the battery voltage. After a late sample the loop
 * goes on with the first grid sample not yet begun (it never catches up in a burst). The
 * motors stop however the run ends (its last sample, an abort, SIGINT, SIGTERM or SIGHUP), and
 * the log's last line says how it ended. */

/* The abort guard: since[bound][wheel] is when that bound was first passed (-1: it is not). */
static int ev3_guard(double since[2][2], long k, double t, const double err[2],
                     const double cmd[2], char *why, size_t n)
{
    int w, b;
    for (w = 0; w < 2; w++) {
        int beyond[2];
        beyond[0] = EV3_ABORT_ERROR > 0.0 && fabs(err[w]) > EV3_ABORT_ERROR;
        beyond[1] = EV3_ABORT_COMMAND > 0.0 && fabs(cmd[w]) >= EV3_ABORT_COMMAND;
        for (b = 0; b < 2; b++) {
            const char *side = w ? "right" : "left";
            if (!beyond[b]) {
                since[b][w] = -1.0;
                continue;
            }
            if (since[b][w] < 0.0)
                since[b][w] = t;
            if (t - since[b][w] < EV3_ABORT_AFTER)
                continue;
            if (b == 0)
                snprintf(why, n, "at sample %ld (t = %.3f s): |error| of the %s wheel above %g "
                         "deg for %g s (now %.0f deg: a runaway, a stall, or a motor counting "
                         "against its drive)", k, t, side, EV3_ABORT_ERROR, EV3_ABORT_AFTER,
                         err[w]);
            else
                snprintf(why, n, "at sample %ld (t = %.3f s): |command| of the %s wheel at or "
                         "above %g %% for %g s (a stall or a runaway)", k, t, side,
                         EV3_ABORT_COMMAND, EV3_ABORT_AFTER);
            return 1;
        }
    }
    return 0;
}

int main(int argc, char **argv)
{
    const char *path = argc > 1 ? argv[1] : "$log_name";
    ev3_motor m[2];
    ev3_ctrl c[2];
    ev3_sync sync;
    double held[2] = {0.0, 0.0}, since[2][2] = {{-1.0, -1.0}, {-1.0, -1.0}}, t0, prev = 0.0;
    double volts;
    long k = 0, kprev = -1, rows = 0, skipped = 0;
    int w, code, aborted = 0;
    char why[400];
    FILE *f;
    f = ev3_begin("control", path, "$columns", m, &volts, &code);
    if (f == NULL)
        return code;
    for (w = 0; w < 2; w++)
        ev3_ctrl_init(&c[w]);
    ev3_sync_init(&sync);
    t0 = ev3_now();
    /* the arithmetic and its order are the ev3dev2 program's, so the two log the same rows */
    while (k <= EV3_N_STEPS && !ev3_signal && !aborted) {
        double deadline = t0 + (double)k * EV3_TS, start, done, ref, v, u[2], cmds[2], err[2];
        long angle[2], nxt;
        if (ev3_now() < deadline)
            ev3_sleep_until(deadline);
        if (ev3_signal)
            break;
        start = ev3_now() - t0;
        for (w = 0; w < 2; w++)
            angle[w] = ev3_motor_position(&m[w]);
        ref = $reference;
        v = ev3_sync_update(&sync, ref, (double)angle[0], (double)angle[1], k, kprev);
        for (w = 0; w < 2; w++) {
            double cmd = ev3_ctrl_update(&c[w], ref, (double)angle[w], w ? -v : v, &u[w]);
            if (EV3_DELAY) {
                double next = cmd;
                cmd = held[w];
                held[w] = next;
            }
            cmds[w] = cmd;
        }
        for (w = 0; w < 2; w++)
            ev3_motor_duty(&m[w], (int)cmds[w]);
        if (k % EV3_BATTERY_EVERY == 0) {
            volts = ev3_battery_v();
            if (volts < 0.0)
                volts = NAN;
        }
        done = ev3_now() - t0;
        nxt = k + 1;
        if (done > (double)nxt * EV3_TS) { /* late: on to the first grid sample not yet begun */
            nxt = (long)(done / EV3_TS);
            if ((double)nxt * EV3_TS < done)
                nxt += 1;
        }
        skipped += nxt - k - 1;
        fprintf(f, "%ld,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d,%ld,%ld,%ld,%.17g\\n", k,
                start, rows ? start - prev : 0.0, ref, ref, u[0], u[1], (int)cmds[0],
                (int)cmds[1], angle[0], angle[1], nxt - k - 1, volts);
        fflush(f); /* an interrupted run keeps its log */
        rows++;
        for (w = 0; w < 2; w++)
            err[w] = ref - (double)angle[w];
        aborted = ev3_guard(since, k, (double)k * EV3_TS, err, cmds, why, sizeof why);
        prev = start;
        kprev = k;
        k = nxt;
    }
    ev3_stop_both(&m[0], &m[1]);
    if (ev3_signal) {
        fprintf(f, "# end: interrupted (signal %d) after %ld samples\\n", (int)ev3_signal, rows);
        fclose(f);
        printf("interrupted (signal %d) after %ld samples\\n", (int)ev3_signal, rows);
        fprintf(stderr, "control: interrupted (signal %d); motors stopped, log in %s\\n",
                (int)ev3_signal, path);
        return 128 + (int)ev3_signal;
    }
    if (aborted) {
        fprintf(f, "# end: aborted: %s\\n", why);
        fclose(f);
        printf("aborted: %s\\n", why);
        fprintf(stderr, "control: aborted; motors stopped, log in %s\\n", path);
        return 1;
    }
    fprintf(f, "# end: completed: %ld samples, %ld skipped after overruns, written to %s\\n",
            rows, skipped, path);
    fclose(f);
    printf("completed: %ld samples, %ld skipped after overruns, written to %s\\n", rows, skipped,
           path);
    return 0;
}
''')

_IDENT = Template('''\
$comment
#define _POSIX_C_SOURCE 200809L
#include "controller.h"
#include "ev3_sysfs.h"

/* Identification test: square wave on both motors. Writes ident.csv (or argv[1]) as it runs,
 * a row a sample: time in s, command % and angles deg, which `ev3drive identify --log
 * ident.csv` reads. The motors stop however the test ends, and the log's last line says how it
 * ended. */

int main(int argc, char **argv)
{
    const char *path = argc > 1 ? argv[1] : "ident.csv";
    ev3_motor m[2];
    double t0, volts;
    long k, n = 0;
    int w, code;
    FILE *f;
    f = ev3_begin("ident", path, "$columns", m, &volts, &code);
    if (f == NULL)
        return code;
    t0 = ev3_now();
    for (k = 0; k <= EV3_IDENT_N_STEPS && !ev3_signal; k++) {
        double deadline = t0 + (double)k * EV3_TS, start;
        long angle[2];
        int cmd;
        if (ev3_now() < deadline)
            ev3_sleep_until(deadline);
        if (ev3_signal)
            break;
        start = ev3_now() - t0;
        for (w = 0; w < 2; w++)
            angle[w] = ev3_motor_position(&m[w]);
        cmd = (int)ev3_test_command(k);
        for (w = 0; w < 2; w++)
            ev3_motor_duty(&m[w], cmd);
        fprintf(f, "%.17g,%d,%d,%ld,%ld\\n", start, cmd, cmd, angle[0], angle[1]);
        fflush(f); /* an interrupted test keeps its log */
        n++;
    }
    ev3_stop_both(&m[0], &m[1]);
    if (ev3_signal) {
        fprintf(f, "# end: interrupted (signal %d) after %ld samples\\n", (int)ev3_signal, n);
        fclose(f);
        fprintf(stderr, "ident: interrupted (signal %d); motors stopped, %ld samples in %s\\n",
                (int)ev3_signal, n, path);
        return 128 + (int)ev3_signal;
    }
    fprintf(f, "# end: completed: %ld samples written to %s\\n", n, path);
    fclose(f);
    printf("completed: %ld samples written to %s\\n", n, path);
    return 0;
}
''')

_MAKEFILE = Template('''\
# generated by ev3drive $version; on the brick: make && ./ident_test && ./control_loop
# (./loop_probe measures the loop time, the wheels held still)
CC ?= gcc
CFLAGS ?= $cflags

all: control_loop ident_test loop_probe

control_loop: control_loop.c controller.c controller.h ev3_sysfs.h
\t$$(CC) $$(CFLAGS) -o $$@ control_loop.c controller.c -lm

loop_probe: loop_probe.c controller.c controller.h ev3_sysfs.h
\t$$(CC) $$(CFLAGS) -o $$@ loop_probe.c controller.c -lm

ident_test: ident_test.c controller.c controller.h ev3_sysfs.h
\t$$(CC) $$(CFLAGS) -o $$@ ident_test.c controller.c -lm

clean:
\trm -f control_loop ident_test loop_probe

.PHONY: all clean
''')


def _cols(names: tuple[str, ...]) -> str:
    return ",".join(f"{n}_s" if n in ("time", "period") else n for n in names)


def c_programs(spec: ExportSpec) -> dict[str, str]:
    """The C target's files, name -> text."""
    import math

    c = spec.controller
    ref, test = spec.reference, spec.test_signal
    comment = _comment(spec, "C controller core")
    consts = dict(
        nb=len(c.num), na=len(c.den), nf=len(c.ff_num),
        nh=max(len(c.num), len(c.den), len(c.ff_num)),
        input_error=1 if c.input == "error" else 0, delay=spec.delay_samples,
        n_steps=spec.n_steps, ident_n_steps=spec.ident_n_steps,
        left=spec.left_port, right=spec.right_port,
        abort_error=c_float(spec.abort_error_deg),
        abort_command=c_float(spec.abort_command), abort_after=c_float(spec.abort_after_s),
        battery_every=battery_every(spec), start_button=int(spec.start_button),
        motor=spec.motor, motor_driver={"large": "lego-ev3-l-motor",
                                        "medium": "lego-ev3-m-motor"}.get(spec.motor, ""),
        left_inversed=int(spec.left_polarity == "inversed"),
        right_inversed=int(spec.right_polarity == "inversed"),
        start_delay=c_float(spec.start_delay_s), min_battery=c_float(spec.min_battery_v),
    )
    core = dict(
        ts=c_float(spec.lab.ts_s), ts_dec=repr(spec.lab.ts_s),
        num=", ".join(c_float(v) for v in c.num), num_dec=" ".join(repr(v) for v in c.num),
        den=", ".join(c_float(v) for v in c.den), den_dec=" ".join(repr(v) for v in c.den),
        # C has no empty arrays: a placeholder 0.0 when there is no feedforward (NF = 0)
        ff=", ".join(c_float(v) for v in c.ff_num) or "0.0",
        ff_dec=" ".join(repr(v) for v in c.ff_num) or "no feedforward",
        aw_beta=c_float(c.aw_beta), aw_beta_dec=repr(c.aw_beta),
        lim=c_float(spec.command_limit_pct), ref_code=ref.code, ref_kind=ref.kind,
        ref_amp=c_float(ref.amplitude), ref_amp_dec=repr(ref.amplitude),
        ref_freq=c_float(ref.freq_hz), ref_freq_dec=repr(ref.freq_hz),
        ref_start=c_float(ref.start_s), ref_start_dec=repr(ref.start_s),
        ref_hold=c_float(ref.hold_s) if math.isfinite(ref.hold_s) else "INFINITY",
        ref_hold_dec=repr(ref.hold_s),
        test_amp=c_float(test.amplitude), test_amp_dec=repr(test.amplitude),
        test_freq=c_float(test.freq_hz), test_freq_dec=repr(test.freq_hz),
        phase_eps=c_float(PHASE_EPS),
        sync_kp=c_float(spec.sync_kp), sync_kp_dec=repr(spec.sync_kp),
        sync_ki=c_float(spec.sync_ki), sync_ki_dec=repr(spec.sync_ki),
    )
    return {
        "controller.h": _H.substitute(comment=comment, **consts),
        "controller.c": _C.substitute(comment=comment, **core),
        "ev3_sysfs.h": _SYSFS.substitute(version=spec.version),
        **{f"{stem}.c": _CONTROL.substitute(
            comment=_comment(s, "C control loop (ev3dev sysfs)"
                             + (" (loop-time probe)" if log == PROBE_LOG else "")),
            columns=_cols(CONTROL_COLUMNS), log_name=log,
            purpose=why.replace("\n", "\n * "),
            # the probe holds still: its reference is 0 (controller.c has the run's)
            reference="0.0" if log == PROBE_LOG else "ev3_reference(k)")
           for stem, s, log, why in loop_programs(spec)},
        "ident_test.c": _IDENT.substitute(
            comment=_comment(spec, "C identification test (ev3dev sysfs)"),
            columns=_cols(IDENT_COLUMNS)),
        "Makefile": _MAKEFILE.substitute(version=spec.version, cflags=" ".join(CFLAGS)),
    }
