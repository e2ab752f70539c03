#!/usr/bin/env python3
"""Set up the checkout's virtual environment (``.venv/``) and run a job in it.

Usage::

    python3 tools/dev.py bench [rads bench options]   # the simulated bench (main job)
    python3 tools/dev.py test  [pytest options]       # the test suite
    python3 tools/dev.py rads  [rads arguments]       # any rads command

The environment is created when missing and reused otherwise; the project
(with its pinned dependencies) is reinstalled only when ``pyproject.toml``
changed since the last install.  Needs nothing but Python 3.11.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"
STAMP = VENV / ".rads-install-stamp"


def _venv_python() -> Path:
    return VENV / "bin" / "python"


def _requirements_digest() -> str:
    return hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()


def ensure_environment() -> Path:
    """Create ``.venv`` if needed and install the project into it; return its python."""
    if sys.version_info[:2] != (3, 11):
        sys.exit(f"tools/dev.py: Python 3.11 is required, this is {sys.version.split()[0]}")
    if not _venv_python().exists():
        print(f"[dev] creating virtual environment in {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    digest = _requirements_digest()
    if not STAMP.exists() or STAMP.read_text() != digest:
        print("[dev] installing the project and its pinned dependencies", flush=True)
        pip = [str(_venv_python()), "-m", "pip", "--disable-pip-version-check"]
        subprocess.run([*pip, "install", "-q", "--upgrade", "pip"], check=True)
        subprocess.run([*pip, "install", "-q", "-e", f"{ROOT}[test]"], check=True)
        STAMP.write_text(digest)
    return _venv_python()


def main(argv: list[str]) -> int:
    if not argv or argv[0] in {"-h", "--help"}:
        print(__doc__)
        return 0 if argv else 2
    job, rest = argv[0], argv[1:]
    python = ensure_environment()
    env = dict(os.environ)
    env.setdefault("ROS_LOG_DIR", str(ROOT / ".venv" / "ros_log"))
    if job == "test":
        # two workers, each taking tests from the other once its own run out: the stack tests run
        # on simulated time in lockstep, so a busy neighbour slows them without changing them
        chosen = any(a.startswith(("-n", "--numprocesses")) for a in rest)
        parallel = [] if chosen else ["-n", "2", "--dist", "worksteal"]
        command = [str(python), "-m", "pytest", "-q", *parallel, *rest]
    elif job == "bench":
        command = [str(python), "-m", "rads.cli", "bench", *rest]
    elif job == "rads":
        command = [str(python), "-m", "rads.cli", *rest]
    else:
        print(f"tools/dev.py: unknown job {job!r} (expected bench, test or rads)", file=sys.stderr)
        return 2
    return subprocess.call(command, cwd=ROOT, env=env)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
