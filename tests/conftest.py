import os
import signal

# Ctrl-C as from a terminal: a suite started in the background of a script inherits SIGINT ignored,
# and so would every node it starts (the signal tests need the node to see it)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# one BLAS thread, as the launcher runs the nodes: the net's small factorizations run faster
# single-threaded, and threads waiting on each other on a busy 2-core machine cost minutes
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture
def scene_dir() -> Path:
    return SCENES


@pytest.fixture(autouse=True)
def _no_process_outlives_its_test():
    yield
    from ros_helpers import Process

    Process.kill_leftovers()


@pytest.fixture(scope="session", autouse=True)
def _no_stale_fast_dds_shared_memory():
    """Stale Fast DDS files (from processes killed earlier, on purpose or not) slow discovery down."""
    from rads.shm import remove_stale_fast_dds_files

    remove_stale_fast_dds_files()
    yield
    remove_stale_fast_dds_files()
