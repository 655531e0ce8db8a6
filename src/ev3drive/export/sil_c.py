"""Software in the loop for the whole C programs: the generated program, unchanged, linked
against a stand-in of the brick's clock and motors.

:func:`run_c_program` builds ``control_loop.c`` (or ``ident_test.c``) as the generated
``Makefile`` does, plus
:data:`C_BRICK` and the linker's ``--wrap`` of ``clock_gettime``, ``clock_nanosleep``,
``open``, ``close``, ``pread``, ``pwrite`` and ``write``. The program finds its motors in a
fake sysfs tree (:func:`ev3drive.export.sil.fake_sysfs`) and reads the battery there; the
wrapped calls give it the virtual clock of the Python stand-ins (integer nanoseconds: a sleep
advances it, nothing really sleeps, each encoder read costs the given virtual time) and replay
encoder angles (the n-th read of a port's ``position`` returns the n-th angle, counted from the
last ``position = 0``); every ``duty_cycle_sp`` write and the ``stop`` command are recorded
against the sample they belong to. That is :func:`ev3drive.export.sil.run_python_program`'s
loop, so the C program and the ev3dev2 program given the same angles and read costs must write
the same log rows.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np

from ev3drive.errors import Ev3DriveError
from ev3drive.export.sil import SilRun, fake_sysfs, find_c_compiler, sil_run

__all__ = ["C_BRICK", "WRAPPED", "run_c_program"]

#: The C library calls the stand-in replaces (``-Wl,--wrap=NAME``).
WRAPPED = ("clock_gettime", "clock_nanosleep", "open", "close", "pread", "pwrite", "write")

C_BRICK = r'''
/* SIL stand-in of the brick for the generated C control loop (linked with -Wl,--wrap=...):
 * the virtual clock, replayed encoder angles and the record of the motors' writes. The
 * configuration file (SIL_C_CONFIG): "B C" (ports), then the number of read costs and the
 * costs in ns, then K and K lines "angle_left angle_right"; the record goes to SIL_C_RECORD. */
#define _POSIX_C_SOURCE 200809L
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>

#define MAX_FD 4096
#define MAX_WRITES 1000000

enum { NONE, POS_READ, POS_WRITE, DUTY, COMMAND };

static long long now_ns;
static char ports[2];
static long n_angles, *angles[2], reads[2], offset[2], n_reads, n_costs;
static long long *costs;
static int kind[MAX_FD], fd_port[MAX_FD];
static long n_writes, w_reads[MAX_WRITES], w_value[MAX_WRITES]; /* value 1000: "stop" */
static int w_port[MAX_WRITES];
static int loaded;

int __real_clock_gettime(clockid_t clk, struct timespec *ts);
int __real_clock_nanosleep(clockid_t clk, int flags, const struct timespec *req,
                           struct timespec *rem);
int __real_open(const char *path, int flags, ...);
int __real_close(int fd);
ssize_t __real_pread(int fd, void *buf, size_t n, off_t off);
ssize_t __real_pwrite(int fd, const void *buf, size_t n, off_t off);
ssize_t __real_write(int fd, const void *buf, size_t n);

static void fail(const char *what)
{
    fprintf(stderr, "SIL: %s\n", what);
    exit(3);
}

static void dump(void)
{
    FILE *f = fopen(getenv("SIL_C_RECORD"), "w");
    long i;
    int w;
    if (f == NULL)
        return;
    fprintf(f, "now %lld\n", now_ns);
    for (w = 0; w < 2; w++)
        fprintf(f, "reads %c %ld\n", ports[w], reads[w]);
    for (i = 0; i < n_writes; i++)
        fprintf(f, "write %c %ld %ld\n", ports[w_port[i]], w_reads[i], w_value[i]);
    fclose(f);
}

static void load(void)
{
    FILE *f;
    long i;
    if (loaded)
        return;
    loaded = 1;
    f = fopen(getenv("SIL_C_CONFIG"), "r");
    if (f == NULL || fscanf(f, " %c %c %ld", &ports[0], &ports[1], &n_costs) != 3)
        fail("cannot read SIL_C_CONFIG");
    costs = calloc((size_t)n_costs + 1, sizeof *costs);
    for (i = 0; i < n_costs; i++)
        if (fscanf(f, "%lld", &costs[i]) != 1)
            fail("bad read costs");
    if (fscanf(f, "%ld", &n_angles) != 1)
        fail("bad angle count");
    angles[0] = calloc((size_t)n_angles + 1, sizeof(long));
    angles[1] = calloc((size_t)n_angles + 1, sizeof(long));
    for (i = 0; i < n_angles; i++)
        if (fscanf(f, "%ld %ld", &angles[0][i], &angles[1][i]) != 2)
            fail("bad angles");
    fclose(f);
    atexit(dump);
}

static long peek(int w)
{
    long n = reads[w] < n_angles ? reads[w] : n_angles - 1;
    return n >= 0 ? angles[w][n] : 0;
}

/* Which motor a sysfs attribute belongs to: the port letter its folder's "address" ends with. */
static int port_of(const char *path)
{
    char addr[600], buf[64];
    const char *slash = strrchr(path, '/');
    FILE *f;
    size_t len;
    int w;
    if (slash == NULL || (size_t)(slash - path) > 500)
        return -1;
    snprintf(addr, sizeof addr, "%.*s/address", (int)(slash - path), path);
    f = fopen(addr, "r");
    if (f == NULL)
        return -1;
    if (fgets(buf, sizeof buf, f) == NULL)
        buf[0] = 0;
    fclose(f);
    len = strcspn(buf, "\r\n");
    for (w = 0; w < 2; w++)
        if (len > 0 && buf[len - 1] == ports[w])
            return w;
    return -1;
}

static int ends_with(const char *s, const char *tail)
{
    size_t a = strlen(s), b = strlen(tail);
    return a >= b && strcmp(s + a - b, tail) == 0;
}

static void record(int w, long value)
{
    if (n_writes >= MAX_WRITES)
        fail("too many motor writes");
    w_port[n_writes] = w;
    w_reads[n_writes] = reads[w];
    w_value[n_writes] = value;
    n_writes++;
}

int __wrap_clock_gettime(clockid_t clk, struct timespec *ts)
{
    if (clk != CLOCK_MONOTONIC)
        return __real_clock_gettime(clk, ts);
    ts->tv_sec = (time_t)(now_ns / 1000000000LL);
    ts->tv_nsec = (long)(now_ns % 1000000000LL);
    return 0;
}

int __wrap_clock_nanosleep(clockid_t clk, int flags, const struct timespec *req,
                           struct timespec *rem)
{
    long long t;
    if (clk != CLOCK_MONOTONIC || flags != TIMER_ABSTIME)
        return __real_clock_nanosleep(clk, flags, req, rem);
    t = (long long)req->tv_sec * 1000000000LL + (long long)req->tv_nsec;
    if (t > now_ns)
        now_ns = t;
    return 0;
}

int __wrap_open(const char *path, int flags, ...)
{
    int fd, w, mode = 0;
    if (flags & O_CREAT) {
        va_list ap;
        va_start(ap, flags);
        mode = va_arg(ap, int);
        va_end(ap);
    }
    load();
    fd = __real_open(path, flags, mode);
    if (fd < 0 || fd >= MAX_FD)
        return fd;
    kind[fd] = NONE;
    w = port_of(path);
    if (w < 0)
        return fd;
    fd_port[fd] = w;
    if (ends_with(path, "/position")) {
        kind[fd] = (flags & O_ACCMODE) == O_RDONLY ? POS_READ : POS_WRITE;
        if (kind[fd] == POS_WRITE) /* position = 0: count from the angle the motor is at */
            offset[w] = -peek(w);
    } else if (ends_with(path, "/duty_cycle_sp")) {
        kind[fd] = DUTY;
    } else if (ends_with(path, "/command")) {
        kind[fd] = COMMAND;
    }
    return fd;
}

int __wrap_close(int fd)
{
    if (fd >= 0 && fd < MAX_FD)
        kind[fd] = NONE;
    return __real_close(fd);
}

ssize_t __wrap_pread(int fd, void *buf, size_t n, off_t off)
{
    int w, len;
    char msg[120];
    if (fd < 0 || fd >= MAX_FD || kind[fd] != POS_READ)
        return __real_pread(fd, buf, n, off);
    w = fd_port[fd];
    if (reads[w] >= n_angles) {
        snprintf(msg, sizeof msg, "port %c read %ld times, only %ld angles to replay", ports[w],
                 reads[w] + 1, n_angles);
        fail(msg);
    }
    len = snprintf((char *)buf, n, "%ld\n", angles[w][reads[w]] + offset[w]);
    reads[w]++;
    now_ns += n_costs ? costs[n_reads % n_costs] : 0;
    n_reads++;
    return len;
}

ssize_t __wrap_pwrite(int fd, const void *buf, size_t n, off_t off)
{
    if (fd >= 0 && fd < MAX_FD && kind[fd] == DUTY) {
        char text[32];
        size_t m = n < sizeof text - 1 ? n : sizeof text - 1;
        memcpy(text, buf, m);
        text[m] = 0;
        record(fd_port[fd], strtol(text, NULL, 10));
    }
    return __real_pwrite(fd, buf, n, off);
}

ssize_t __wrap_write(int fd, const void *buf, size_t n)
{
    if (fd >= 0 && fd < MAX_FD && kind[fd] == COMMAND && n >= 4
        && memcmp(buf, "stop", 4) == 0)
        record(fd_port[fd], 1000);
    return __real_write(fd, buf, n);
}
'''

_STOP = 1000  # the record's code of the stop command


def run_c_program(c_dir: str | Path, angles_deg: np.ndarray, workdir: str | Path, *,
                  ports: tuple[str, str] = ("B", "C"), read_cost_s: float = 0.0,
                  read_costs_s: tuple[float, ...] = (), battery_v: float = 8.0,
                  defines: tuple[str, ...] = (), program: str = "control_loop",
                  cc: str | None = None, timeout_s: float = 120.0) -> tuple[SilRun, int]:
    """Build one of the C target's programs against :data:`C_BRICK` and run it on replayed
    encoder angles, as :func:`ev3drive.export.sil.run_python_program` runs a Python program.

    Parameters
    ----------
    c_dir : path
        The C target's folder (``ev3drive export --target c``).
    angles_deg : ndarray, shape (K, 2)
        Integer encoder angles of the left and right wheel, one row per sample.
    workdir : path
        Created if needed; the program runs there and writes its log (``control.csv``,
        ``ident.csv``) there; the fake sysfs tree is ``workdir / "sys"``.
    ports : (str, str)
        Ports of the left and right motor.
    read_cost_s, read_costs_s : float, tuple of float
        Virtual time of each angle read (``read_costs_s``: each read in turn, cycled), as
        :func:`~ev3drive.export.sil.run_python_program` takes them.
    battery_v : float
        The battery voltage of the fake tree.
    defines : tuple of str
        More ``-D`` options (``EV3_START_DELAY_S=0.0``).
    program : str
        ``control_loop`` or ``ident_test``.

    Returns
    -------
    (SilRun, int)
        What the program did, and its exit status.

    Raises
    ------
    Ev3DriveError
        If there is no C compiler or the build fails.
    """
    from ev3drive.export.c_target import CFLAGS

    cc = cc or find_c_compiler()
    if cc is None:
        raise Ev3DriveError("no C compiler found (set CC)")
    d = Path(c_dir).resolve()
    wd = Path(workdir).resolve()
    wd.mkdir(parents=True, exist_ok=True)
    root = fake_sysfs(wd / "sys", {p: "lego-ev3-l-motor" for p in ports}, battery_v=battery_v)
    (wd / "_sil_brick.c").write_text(C_BRICK.lstrip("\n"))
    exe = wd / program
    flags = [*CFLAGS, "-U_FORTIFY_SOURCE", f'-DEV3_SYSFS_ROOT="{root / "tacho-motor"}"',
             f'-DEV3_BATTERY_FILE="{root / "power_supply/lego-ev3-battery/voltage_now"}"',
             *(f"-D{x}" for x in defines)]
    build = subprocess.run([cc, *flags, "-o", str(exe), str(d / f"{program}.c"),
                            str(d / "controller.c"), str(wd / "_sil_brick.c"), "-lm",
                            "-Wl," + ",".join(f"--wrap={n}" for n in WRAPPED)],
                           capture_output=True, text=True)
    if build.returncode != 0:
        raise Ev3DriveError(f"building the C {program} failed:\n{build.stderr[-3000:]}")
    a = np.asarray(angles_deg)
    costs = [round(c * 1e9) for c in read_costs_s] if read_costs_s else (
        [round(read_cost_s * 1e9)] if read_cost_s else [])
    (wd / "_sil_c.txt").write_text(
        f"{ports[0]} {ports[1]}\n{len(costs)} {' '.join(str(c) for c in costs)}\n"
        f"{a.shape[0]}\n" + "".join(f"{int(x)} {int(y)}\n" for x, y in a))
    env = {**os.environ, "SIL_C_CONFIG": str(wd / "_sil_c.txt"),
           "SIL_C_RECORD": str(wd / "_record.txt")}
    proc = subprocess.run([str(exe)], cwd=wd, env=env,
                          capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode == 3 or not (wd / "_record.txt").exists():
        raise Ev3DriveError(f"the C {program} failed in the loop ({proc.returncode}):\n"
                            f"{proc.stderr[-3000:]}")
    rec: dict = {"reads": {}, "writes": {}}
    for line in (wd / "_record.txt").read_text().splitlines():
        f = line.split()
        if f[0] == "reads":
            rec["reads"][f[1]] = int(f[2])
        elif f[0] == "write":
            value = int(f[3])
            rec["writes"].setdefault(f[1], []).append(
                (int(f[2]), "stop" if value == _STOP else value))
        else:
            rec["now_s"] = int(f[1]) / 1e9
    (wd / "_record.json").write_text(json.dumps(rec))
    return sil_run(rec, ports, proc.stdout, wd), proc.returncode
