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
