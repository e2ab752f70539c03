"""Recording failures: a full disk and a killed recorder lose nothing already written."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
from mcap.stream_reader import StreamReader
from mcap.records import Message

from conftest import SCENES
from ros_helpers import fresh_domain_id, rads_process, ros_env, started_pids
from rads.bagfile import BagRecorder, RecorderError

BALL = str(SCENES / "lattice_11x15_ball.yaml")


def streamed_messages(mcap_file: Path) -> int:
    """Messages readable from an MCAP file without its summary (as after a crash)."""
    count = 0
    with open(mcap_file, "rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                count += isinstance(record, Message)
        except Exception:  # noqa: BLE001 - a torn last record ends the readable part
            pass
    return count


@contextlib.contextmanager
def small_filesystem(path: Path, size_kib: int):
    """A real, tiny tmpfs mounted at ``path`` (needs root, which this machine's test runs have)."""
    path.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_kib}k", "tmpfs", str(path)], check=True)
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def test_bag_recorder_core_refuses_existing_paths_and_reports_io_errors(tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(RecorderError, match="exists already"):
        BagRecorder(tmp_path / "taken", {"start_ns": 0})
    with pytest.raises(RecorderError, match="no such directory"):
        BagRecorder(tmp_path / "missing" / "bag", {"start_ns": 0})
    recorder = BagRecorder(tmp_path / "bag", {"start_ns": 1}, "name: x\n")
    recorder.close()
    recorder.close()  # idempotent
    with pytest.raises(RecorderError, match="closed"):
        recorder.write("/x", "std_msgs/msg/String", 2, b"")


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")
def test_full_disk_stops_the_recorder_with_a_clear_error_and_keeps_what_was_written(tmp_path):
    env = ros_env(tmp_path, fresh_domain_id())
    with small_filesystem(tmp_path / "small", 256) as disk:
        bag = disk / "bag"
        run = rads_process(["launch", BALL, "--sim", "--record", str(bag), "--duration", "25"], env)
        run.wait_for(r"\[rads_recorder\].*write failed after (\d+) messages: No space left on device", timeout=60)
        code = run.finish(sig=signal.SIGINT, timeout=60)
        assert code == 1, run.output()
        assert "failed nodes: rads_recorder (exited with status 1)" in run.output()
        written = int(re.search(r"write failed after (\d+) messages", run.output()).group(1))
        (mcap_file,) = bag.glob("*.mcap")
        recovered = streamed_messages(mcap_file)
        # MCAP writes whole chunks: what reached the disk before it filled stays readable
        assert 0 < recovered <= written


def test_killed_recorder_leaves_a_readable_mcap_file(tmp_path):
    env = ros_env(tmp_path, fresh_domain_id())
    bag = tmp_path / "bag"
    run = rads_process(["launch", BALL, "--sim", "--record", str(bag)], env)
    run.wait_for(r"recording \d+ topics", timeout=30)
    deadline = time.monotonic() + 30
    flushed = 0
    while flushed <= 100:  # wait until the recorder has flushed real traffic, however long discovery took
        assert time.monotonic() < deadline, run.output()
        time.sleep(0.5)
        files = list(bag.glob("*.mcap"))
        flushed = streamed_messages(files[0]) if files else 0
    os.kill(started_pids(run.output())["rads_recorder"], signal.SIGKILL)
    run.wait_for(r"node rads_recorder killed by SIGKILL unexpectedly", timeout=10)
    run.finish(sig=signal.SIGINT)
    assert not (bag / "metadata.yaml").exists()  # written at close, which never came
    (mcap_file,) = bag.glob("*.mcap")
    assert streamed_messages(mcap_file) >= flushed  # what was flushed before the kill survives it
