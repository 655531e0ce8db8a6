"""Run a command with busy processes beside it, as on a loaded 2-core CI machine.

``make test-busy`` runs ``make test`` this way: a test that passes only on an idle machine (a
race, a sleep standing for synchronisation, a wall-clock limit) fails here. The busy processes
spin on the CPU at normal priority and end with this script (they watch their parent).

Usage::

    python tools/busy.py [--loops N] -- COMMAND [ARG ...]

The exit status is the command's.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

_SPIN = """
import os, sys
parent = int(sys.argv[1])
n = 0
while True:
    n += 1
    if n % 2_000_000 == 0 and os.getppid() != parent:  # the script is gone: stop spinning
        break
"""


def main(argv: list[str] | None = None) -> int:
    """Start the busy loops, run the command, stop the loops; return the command's status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loops", type=int, default=2, help="busy processes (default 2)")
    parser.add_argument("command", nargs=argparse.REMAINDER)
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command given")
    import os

    loops = [subprocess.Popen([sys.executable, "-c", _SPIN, str(os.getpid())])
             for _ in range(max(0, args.loops))]
    print(f"busy.py: {len(loops)} busy processes beside: {' '.join(command)}", file=sys.stderr)
    try:
        return subprocess.call(command)
    finally:
        for p in loops:
            p.kill()
            p.wait()


if __name__ == "__main__":
    sys.exit(main())
