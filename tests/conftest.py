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
def _clean_fast_dds_shared_memory():
    """Nodes killed on purpose leave Fast DDS shared-memory files; remove the stale ones at the end."""
    yield
    import subprocess
    import sys

    tool = Path(sys.executable).parent / "fastdds"
    if tool.exists():
        subprocess.run([str(tool), "shm", "clean"], capture_output=True, timeout=60)
