"""Generated C (C99) for ev3dev's sysfs tacho-motor interface.

Files: ``controller.h``/``controller.c`` (the hardware-free controller core: coefficient arrays
as exact hexadecimal literals, the direct-form difference equation, rounding, saturation, the
reference and the test signal), ``ev3_sysfs.h`` (motor lookup by port address, ``run-direct``,
``duty_cycle_sp``, ``position``), ``control_loop.c``, ``ident_test.c`` and a ``Makefile``.
"""

from __future__ import annotations

from string import Template

from ev3drive.export.program_core import IDENT_COLUMNS, header_comment
from ev3drive.export.spec import PHASE_EPS, ExportSpec, c_float

__all__ = ["c_programs", "CFLAGS", "C_CONTROL_COLUMNS"]

#: The C control loop's columns (it logs neither the sample index nor the battery yet).
C_CONTROL_COLUMNS = ("time", "period", "ref_left_deg", "ref_right_deg",
                     "controller_left_pct", "controller_right_pct",
                     "command_left_pct", "command_right_pct",
                     "angle_left_deg", "angle_right_deg", "overrun")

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
 * EV3_ABORT_COMMAND %, for EV3_ABORT_STEPS samples in a row (0: that bound off) */
#define EV3_ABORT_ERROR $abort_error
#define EV3_ABORT_COMMAND $abort_command
#define EV3_ABORT_STEPS $abort_steps
#define EV3_LEFT_INVERSED $left_inversed /* 1: the motor is mounted mirrored */
#define EV3_RIGHT_INVERSED $right_inversed
#ifndef EV3_START_DELAY_S
#define EV3_START_DELAY_S $start_delay /* countdown before the motors move, s */
#endif
#define EV3_MIN_BATTERY_V $min_battery /* refuse to start below this, V (0: no check) */

extern const double EV3_TS; /* s */
extern const double EV3_NUM[EV3_NB];
extern const double EV3_DEN[EV3_NA];
extern const double EV3_FF[]; /* EV3_NF entries used (one placeholder when EV3_NF is 0) */
extern const double EV3_AW_BETA; /* back-calculation anti-windup weight, 0: none */
extern const double EV3_LIM;

/* One wheel's controller state: input, output and reference histories, newest first. */
typedef struct {
    double in[EV3_NH];
    double out[EV3_NH];
    double ref[EV3_NH];
} ev3_ctrl;

void ev3_ctrl_init(ev3_ctrl *c);
/* Advance one sample on input x and reference r (for the feedforward); return the unrounded
 * output u. */
double ev3_ctrl_step(ev3_ctrl *c, double x, double r);
/* Form the input from ref and the measured angle (deg), step; store u, return the command. */
double ev3_ctrl_update(ev3_ctrl *c, double ref, double angle, double *u);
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

static const int REF_RAMP = $ref_ramp; /* 1: ramp REF_AMP * t; 0: triangle */
static const double REF_AMP = $ref_amp; /* $ref_amp_dec */
static const double REF_FREQ = $ref_freq; /* Hz, $ref_freq_dec */
static const double REF_START = $ref_start;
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

double ev3_ctrl_step(ev3_ctrl *c, double x, double r)
{
    int i;
    double acc, u;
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
    u = acc / EV3_DEN[0];
    /* back-calculation anti-windup: the recursion keeps what the saturation let through */
    c->out[0] = u + EV3_AW_BETA * (ev3_saturate(u) - u);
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

double ev3_ctrl_update(ev3_ctrl *c, double ref, double angle, double *u)
{
    double x = EV3_INPUT_ERROR ? ref - angle : ref;
    *u = ev3_ctrl_step(c, x, ref);
    return ev3_saturate(ev3_round_half_away(*u));
}

double ev3_reference(long k)
{
    double t = (double)k * EV3_TS, tau, phase;
    if (t < REF_START)
        return 0.0;
    tau = t - REF_START;
    if (REF_RAMP)
        return REF_AMP * tau;
    phase = fmod(tau * REF_FREQ, 1.0);
    if (phase < 0.5)
        return REF_AMP * phase / REF_FREQ;
    return REF_AMP * (1.0 - phase) / REF_FREQ;
}

double ev3_test_command(long k)
{
    double t = (double)k * EV3_TS;
    double phase = fmod(t * TEST_FREQ + PHASE_EPS, 1.0);
    double v = phase < 0.5 ? TEST_AMP : -TEST_AMP;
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
#include <fcntl.h>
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
} ev3_motor;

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

/* Find the tacho motor on output port `port` ('A'..'D'); open duty_cycle_sp and position. */
static int ev3_motor_open(ev3_motor *m, char port)
{
    DIR *d = opendir(EV3_SYSFS_ROOT);
    struct dirent *e;
    char path[600], addr[64];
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

static double ev3_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Sleep until t0 + offset_s (absolute CLOCK_MONOTONIC deadline). */
static void ev3_sleep_until(double t0, double offset_s)
{
    struct timespec ts;
    double t = t0 + offset_s;
    ts.tv_sec = (time_t)t;
    ts.tv_nsec = (long)((t - (double)ts.tv_sec) * 1e9);
    if (ts.tv_nsec >= 1000000000L) {
        ts.tv_sec += 1;
        ts.tv_nsec -= 1000000000L;
    }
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
    return ok ? (double)uv * 1e-6 : -1.0;
}

/* Before the motors move: the battery check, then the countdown (a signal ends it). */
static int ev3_start(const char *what)
{
    double v = ev3_battery_v();
    if (v < 0.0) {
        fprintf(stderr, "%s: note: the battery voltage cannot be read (%s)\\n", what,
                EV3_BATTERY_FILE);
    } else if (EV3_MIN_BATTERY_V > 0.0 && v < EV3_MIN_BATTERY_V) {
        fprintf(stderr, "%s: the battery reads %.2f V, below %.2f V: charge it (not "
                "starting)\\n", what, v, EV3_MIN_BATTERY_V);
        return -1;
    }
    if (EV3_START_DELAY_S > 0.0) {
        fprintf(stderr, "%s: starting in %g s (Ctrl-C to cancel)\\n", what, EV3_START_DELAY_S);
        ev3_sleep_until(ev3_now(), EV3_START_DELAY_S);
    }
    return ev3_signal ? -1 : 0;
}

static int ev3_open_both(ev3_motor *left, ev3_motor *right)
{
    if (ev3_motor_open(left, EV3_LEFT_PORT) != 0 || ev3_motor_open(right, EV3_RIGHT_PORT) != 0) {
        fprintf(stderr, "no tacho motor on port %c and %c under %s\\n", EV3_LEFT_PORT,
                EV3_RIGHT_PORT, EV3_SYSFS_ROOT);
        return -1;
    }
    ev3_motor_duty(left, 0);
    ev3_motor_duty(right, 0);
    ev3_write_attr(left->dir, "polarity", EV3_LEFT_INVERSED ? "inversed" : "normal");
    ev3_write_attr(right->dir, "polarity", EV3_RIGHT_INVERSED ? "inversed" : "normal");
    ev3_write_attr(left->dir, "command", "run-direct");
    ev3_write_attr(right->dir, "command", "run-direct");
    return 0;
}

static void ev3_stop_both(ev3_motor *left, ev3_motor *right)
{
    ev3_motor_duty(left, 0);
    ev3_motor_duty(right, 0);
    ev3_write_attr(left->dir, "command", "stop");
    ev3_write_attr(right->dir, "command", "stop");
}

#endif
''')

_CONTROL = Template('''\
$comment
#define _POSIX_C_SOURCE 200809L
#include <math.h>

#include "controller.h"
#include "ev3_sysfs.h"

/* Control loop: both wheels follow the reference. Writes control.csv (or argv[1]) as it runs,
 * a row a sample: time and period in s (actual start of each sample, time since the previous
 * one), reference, u, command and angle per wheel, and overrun = 1 when the sample's work ended
 * after the next sample's deadline. The motors stop however the run ends (its last sample, an
 * abort, SIGINT, SIGTERM or SIGHUP), and the log's last line says how it ended. */

static int ev3_abort_count(double value, double bound, int *count)
{
    if (bound > 0.0 && value >= bound)
        return ++*count >= EV3_ABORT_STEPS;
    *count = 0;
    return 0;
}

int main(int argc, char **argv)
{
    const char *path = argc > 1 ? argv[1] : "control.csv";
    ev3_motor m[2];
    ev3_ctrl c[2];
    double held[2] = {0.0, 0.0}, t0, prev = 0.0;
    long k, a0[2], overruns = 0, samples = 0;
    int w, late, over_err[2] = {0, 0}, over_cmd[2] = {0, 0};
    const char *abort_why = NULL;
    FILE *f;
    ev3_catch_signals();
    f = fopen(path, "w");
    if (f == NULL) {
        perror(path);
        return 1;
    }
    fprintf(f, "$columns\\n");
    fflush(f);
    if (ev3_start("control") != 0) {
        fprintf(f, "# end: %s before the start\\n", ev3_signal ? "interrupted" : "refused");
        fclose(f);
        return ev3_signal ? 128 + (int)ev3_signal : 1;
    }
    if (ev3_open_both(&m[0], &m[1]) != 0) {
        fprintf(f, "# end: error: no motors\\n");
        fclose(f);
        return 1;
    }
    for (w = 0; w < 2; w++) {
        ev3_ctrl_init(&c[w]);
        a0[w] = ev3_motor_position(&m[w]);
    }
    t0 = ev3_now();
    for (k = 0; k <= EV3_N_STEPS && !ev3_signal && abort_why == NULL; k++) {
        double deadline = (double)k * EV3_TS, start, ref, u[2], cmds[2];
        long angle[2];
        if (ev3_now() - t0 < deadline)
            ev3_sleep_until(t0, deadline);
        if (ev3_signal)
            break;
        start = ev3_now() - t0;
        for (w = 0; w < 2; w++)
            angle[w] = ev3_motor_position(&m[w]) - a0[w];
        ref = ev3_reference(k);
        for (w = 0; w < 2; w++) {
            double cmd = ev3_ctrl_update(&c[w], ref, (double)angle[w], &u[w]);
            if (EV3_DELAY) {
                double next = cmd;
                cmd = held[w];
                held[w] = next;
            }
            cmds[w] = cmd;
            ev3_motor_duty(&m[w], (int)cmd);
            /* the first bound to trip is the reason given */
            if (EV3_INPUT_ERROR && ev3_abort_count(fabs(ref - (double)angle[w]),
                                                   EV3_ABORT_ERROR, &over_err[w])
                && abort_why == NULL)
                abort_why = w ? "right |error| stayed above the bound" :
                                "left |error| stayed above the bound";
            if (ev3_abort_count(fabs(cmd), EV3_ABORT_COMMAND, &over_cmd[w])
                && abort_why == NULL)
                abort_why = w ? "right |command| stayed at the bound" :
                                "left |command| stayed at the bound";
        }
        late = (ev3_now() - t0 > deadline + EV3_TS) ? 1 : 0;
        overruns += late;
        fprintf(f, "%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d,%d,%ld,%ld,%d\\n", start,
                k ? start - prev : 0.0, ref, ref, u[0], u[1], (int)cmds[0], (int)cmds[1],
                angle[0], angle[1], late);
        fflush(f); /* an interrupted run keeps its log */
        prev = start;
        samples++;
    }
    ev3_stop_both(&m[0], &m[1]);
    if (ev3_signal) {
        fprintf(f, "# end: interrupted (signal %d) after %ld samples\\n", (int)ev3_signal,
                samples);
    } else if (abort_why != NULL) {
        fprintf(f, "# end: aborted: %s after %ld samples\\n", abort_why, samples);
    } else {
        fprintf(f, "# end: completed %ld samples, %ld overruns\\n", samples, overruns);
    }
    fclose(f);
    if (ev3_signal) {
        fprintf(stderr, "control: interrupted (signal %d); motors stopped, log in %s\\n",
                (int)ev3_signal, path);
        return 128 + (int)ev3_signal;
    }
    if (abort_why != NULL) {
        fprintf(stderr, "control: aborted: %s; motors stopped, log in %s\\n", abort_why, path);
        return 1;
    }
    printf("control: %ld samples, %ld overruns, written to %s\\n", samples, overruns, path);
    return 0;
}
''')

_IDENT = Template('''\
$comment
#define _POSIX_C_SOURCE 200809L
#include "controller.h"
#include "ev3_sysfs.h"

/* Identification test: square wave on both motors. Writes ident.csv (or argv[1]) with time in
 * s, command % and angles deg, which `ev3drive identify --log ident.csv` reads. */

typedef struct {
    double t;
    int cmd;
    long angle[2];
} row_t;

static row_t rows[EV3_IDENT_N_STEPS + 1];

int main(int argc, char **argv)
{
    const char *path = argc > 1 ? argv[1] : "ident.csv";
    ev3_motor m[2];
    double t0;
    long k, a0[2];
    int w;
    FILE *f;
    long n;
    ev3_catch_signals();
    if (ev3_start("ident") != 0)
        return ev3_signal ? 128 + (int)ev3_signal : 1;
    if (ev3_open_both(&m[0], &m[1]) != 0)
        return 1;
    for (w = 0; w < 2; w++)
        a0[w] = ev3_motor_position(&m[w]);
    t0 = ev3_now();
    for (k = 0; k <= EV3_IDENT_N_STEPS && !ev3_signal; k++) {
        double deadline = (double)k * EV3_TS;
        row_t *r = &rows[k];
        if (ev3_now() - t0 < deadline)
            ev3_sleep_until(t0, deadline);
        if (ev3_signal)
            break;
        r->t = ev3_now() - t0;
        for (w = 0; w < 2; w++)
            r->angle[w] = ev3_motor_position(&m[w]) - a0[w];
        r->cmd = (int)ev3_test_command(k);
        for (w = 0; w < 2; w++)
            ev3_motor_duty(&m[w], r->cmd);
    }
    ev3_stop_both(&m[0], &m[1]);
    f = fopen(path, "w");
    if (f == NULL) {
        perror(path);
        return 1;
    }
    n = k; /* the samples run (fewer when a signal stopped the test) */
    fprintf(f, "$columns\\n");
    for (k = 0; k < n; k++)
        fprintf(f, "%.17g,%d,%d,%ld,%ld\\n", rows[k].t, rows[k].cmd, rows[k].cmd,
                rows[k].angle[0], rows[k].angle[1]);
    fclose(f);
    if (ev3_signal) {
        fprintf(stderr, "ident: interrupted (signal %d); motors stopped, %ld samples in %s\\n",
                (int)ev3_signal, n, path);
        return 128 + (int)ev3_signal;
    }
    printf("ident: %ld samples written to %s\\n", n, path);
    return 0;
}
''')

_MAKEFILE = Template('''\
# generated by ev3drive $version; on the brick: make && ./ident_test && ./control_loop
CC ?= gcc
CFLAGS ?= $cflags

all: control_loop ident_test

control_loop: control_loop.c controller.c controller.h ev3_sysfs.h
\t$$(CC) $$(CFLAGS) -o $$@ control_loop.c controller.c -lm

ident_test: ident_test.c controller.c controller.h ev3_sysfs.h
\t$$(CC) $$(CFLAGS) -o $$@ ident_test.c controller.c -lm

clean:
\trm -f control_loop ident_test

.PHONY: all clean
''')


def _cols(names: tuple[str, ...]) -> str:
    return ",".join(f"{n}_s" if n in ("time", "period") else n for n in names)


def c_programs(spec: ExportSpec) -> dict[str, str]:
    """The C target's files, name -> text."""
    import math

    from ev3drive.errors import ParameterError

    c = spec.controller
    ref, test = spec.reference, spec.test_signal
    # what the C programs do not carry yet is refused, never dropped
    if spec.sync_kp or spec.sync_ki:
        raise ParameterError("--sync", spec.sync_kp, "the c target has no synchronisation "
                             "layer yet: export it for pybricks or ev3dev")
    if spec.start_button:
        raise ParameterError("--start-button", True, "the c target reads no brick button yet: "
                             "use --start-delay, or export for pybricks or ev3dev")
    if ref.kind not in ("triangle", "ramp") or math.isfinite(ref.hold_s):
        raise ParameterError("signals.reference_left", ref.kind, "the c target runs a "
                             "triangle or a ramp without a hold: export this reference for "
                             "pybricks or ev3dev")
    comment = _comment(spec, "C controller core")
    consts = dict(
        nb=len(c.num), na=len(c.den), nf=len(c.ff_num),
        nh=max(len(c.num), len(c.den), len(c.ff_num)),
        input_error=1 if c.input == "error" else 0, delay=spec.delay_samples,
        n_steps=spec.n_steps, ident_n_steps=spec.ident_n_steps,
        left=spec.left_port, right=spec.right_port,
        abort_error=c_float(spec.abort_error_deg),
        abort_command=c_float(spec.command_limit_pct if spec.abort_command_pct is None
                              else spec.abort_command_pct),
        abort_steps=max(1, math.ceil(spec.abort_after_s / spec.lab.ts_s - 1e-9)),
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
        lim=c_float(spec.command_limit_pct), ref_ramp=1 if ref.kind == "ramp" else 0,
        ref_amp=c_float(ref.amplitude), ref_amp_dec=repr(ref.amplitude),
        ref_freq=c_float(ref.freq_hz), ref_freq_dec=repr(ref.freq_hz),
        ref_start=c_float(ref.start_s),
        test_amp=c_float(test.amplitude), test_amp_dec=repr(test.amplitude),
        test_freq=c_float(test.freq_hz), test_freq_dec=repr(test.freq_hz),
        phase_eps=c_float(PHASE_EPS),
    )
    return {
        "controller.h": _H.substitute(comment=comment, **consts),
        "controller.c": _C.substitute(comment=comment, **core),
        "ev3_sysfs.h": _SYSFS.substitute(version=spec.version),
        "control_loop.c": _CONTROL.substitute(
            comment=_comment(spec, "C control loop (ev3dev sysfs)"),
            columns=_cols(C_CONTROL_COLUMNS)),
        "ident_test.c": _IDENT.substitute(
            comment=_comment(spec, "C identification test (ev3dev sysfs)"),
            columns=_cols(IDENT_COLUMNS)),
        "Makefile": _MAKEFILE.substitute(version=spec.version, cflags=" ".join(CFLAGS)),
    }
