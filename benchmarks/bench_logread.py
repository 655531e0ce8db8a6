"""Reading a long log: peak memory and time of :func:`ev3drive.ident.logs.read_log`.

    PYTHONPATH=src python benchmarks/bench_logread.py

A Pybricks-style log (``time_ms, command, angle_left, angle_right``: a square wave on a motor
that follows it) of about 50 MB is written to a temporary folder, then read in a child process.
The child's peak resident memory (``ru_maxrss``) is compared with a child that only imports the
same modules, so the row gives what the reading itself needs. The target: the reading needs at
most five times the file's size, and reads it within 60 s. The result alone holds about twice
the file here (the time, then the command and the angle of each wheel, 8 bytes a number, for
lines of about 22 characters); the text and the cells of the whole file are never held, only
those of one block. Returns the row for ``run.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

#: Size of the log written, bytes (about; a few MB under the 256 MB limit of a log is typical
#: of an hour at 1 kHz).
LOG_BYTES = 50 << 20
#: The target: the reading's extra peak memory over the imports, as a multiple of the file.
TARGET_RATIO = 5.0
TARGET_TIME_S = 60.0

_CHILD = """
import resource, sys, time
import numpy
import ev3drive.ident.logs as logs
t0 = time.perf_counter()
if sys.argv[1] != "-":
    data = logs.read_log(sys.argv[1])
    n = data.n_samples
else:
    n = 0
dt = time.perf_counter() - t0
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, dt, n)
"""


def write_log(path: Path, size: int = LOG_BYTES) -> int:
    """Write a square-wave test of about ``size`` bytes; return its number of rows."""
    rows_per_block = 100_000
    written = rows = 0
    angle = 0.0
    with open(path, "w", encoding="utf-8") as f:
        f.write("time_ms, command, angle_left, angle_right\n")
        while written < size:
            k = np.arange(rows, rows + rows_per_block)
            cmd = np.where((k // 300) % 2 == 0, 30, -30)
            ang = angle + np.cumsum(cmd * 0.07)
            angle = float(ang[-1])
            text = "".join(f"{10 * i}, {c}, {a:.0f}, {a + 1:.0f}\n"
                           for i, c, a in zip(k.tolist(), cmd.tolist(), ang.tolist(),
                                              strict=True))
            f.write(text)
            written += len(text)
            rows += rows_per_block
    return rows


def _child(arg: str) -> tuple[float, float, int]:
    out = subprocess.run([sys.executable, "-c", _CHILD, arg], capture_output=True, text=True,
                         check=True, env=os.environ.copy()).stdout.split()
    return float(out[0]) / 1024, float(out[1]), int(out[2])  # ru_maxrss is in kB on Linux


def main() -> dict[str, Any]:
    """Write the log, read it in a child process, print and return the row."""
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "long_log.txt"
        rows = write_log(log)
        file_mb = log.stat().st_size / 2**20
        base_mb, _, _ = _child("-")
        t0 = time.perf_counter()
        peak_mb, read_s, n = _child(str(log))
        wall = time.perf_counter() - t0
    extra = peak_mb - base_mb
    ratio = extra / file_mb
    ok = ratio <= TARGET_RATIO and read_s <= TARGET_TIME_S and n == rows
    print(f"log {file_mb:.1f} MB, {rows:,} rows: peak {peak_mb:.0f} MB (imports {base_mb:.0f} "
          f"MB), the reading {extra:.0f} MB = {ratio:.2f} x the file (target <= "
          f"{TARGET_RATIO:g}); read in {read_s:.1f} s (child {wall:.1f} s; target <= "
          f"{TARGET_TIME_S:g} s): {'met' if ok else 'missed'}")
    return {"case": "read_log of a 50 MB log", "file_mb": file_mb, "rows": rows,
            "peak_rss_mb": peak_mb, "imports_rss_mb": base_mb, "reading_mb": extra,
            "reading_x_file": ratio, "read_s": read_s,
            "target_reading_x_file": TARGET_RATIO, "target_read_s": TARGET_TIME_S,
            "status": "ok" if ok else "FAIL"}


if __name__ == "__main__":
    main()
