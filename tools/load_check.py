#!/usr/bin/env python3
"""Run the test suite several times in a row beside busy loops: a suite that passes only on an idle
machine does not pass.

Usage::

    python3 tools/load_check.py [--runs 3] [--hogs 2] [pytest options]

Starts ``--hogs`` processes spinning on the CPU (``python -c "while True: pass"``), runs
``python3 tools/dev.py test`` (the README's test command) ``--runs`` times one after another, stops
the busy loops, and prints each run's status and duration.  Exit status 0 only when every run passed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3, help="suite runs one after another (default 3)")
    parser.add_argument("--hogs", type=int, default=2, help="busy loops beside them (default 2: both cores)")
    args, pytest_args = parser.parse_known_args(argv)
    if args.runs < 1 or args.hogs < 0:
        parser.error("--runs must be >= 1 and --hogs >= 0")
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.hogs)]
    results = []
    try:
        for run in range(1, args.runs + 1):
            print(f"[load-check] run {run}/{args.runs} beside {args.hogs} busy loops", flush=True)
            started = time.monotonic()
            status = subprocess.call([sys.executable, str(ROOT / "tools" / "dev.py"), "test", *pytest_args], cwd=ROOT)
            results.append((run, status, time.monotonic() - started))
            print(f"[load-check] run {run}: {'passed' if status == 0 else f'FAILED (status {status})'} in "
                  f"{results[-1][2]:.0f} s", flush=True)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    print("\n| run | result | wall s |\n|---|---|---|")
    for run, status, seconds in results:
        print(f"| {run} | {'passed' if status == 0 else f'failed ({status})'} | {seconds:.0f} |")
    return 0 if all(status == 0 for _, status, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
