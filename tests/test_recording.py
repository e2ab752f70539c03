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
from mcap.records import Channel, Message, Schema

from conftest import SCENES
from ros_helpers import (NOBODY, directory_owned_by, fresh_domain_id, node_process, numbered_commands, rads_process,
                         ros_env)
from rads.bagfile import TYPESTORE, BagRecorder, RecorderError
from rads_model.ros_support import COMMAND_TOPIC

BALL = str(SCENES / "lattice_11x15_ball.yaml")


def header_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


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


#: The recorder's flush period in the kill test (its default).
FLUSH_S = 1.0
#: Command rate of the test publisher.
RATE_HZ = 100.0
#: The kill comes this long before the next flush is due: the worst moment, the most unflushed data.
KILL_LEAD_S = 0.1
#: Allowance on top of the flush period: delivery latency (publish to the recorder's callback) plus the
#: flush timer's lateness on a busy machine.  Both are a few ms here, tens of ms with a core kept busy;
#: 0.3 s covers them with room and stays well under the period, so a recorder that flushed half as often
#: (losing up to 2 s) fails: killed 0.1 s before its flush is due it would have lost 1.9 s > 1.3 s.
MARGIN_S = 0.3


def recovered_messages(mcap_file: Path) -> list[tuple[str, int, object]]:
    """(topic, log time ns, decoded message) readable from an MCAP file without its summary.

    The stream reader walks the records up to a torn end; rosbags' Jazzy type store decodes the CDR.
    """
    schemas, channels, messages = {}, {}, []
    with open(mcap_file, "rb") as stream:
        try:
            for record in StreamReader(stream, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas[record.schema_id])
                elif isinstance(record, Message):
                    topic, msgtype = channels[record.channel_id]
                    messages.append((topic, record.log_time, TYPESTORE.deserialize_cdr(record.data, msgtype)))
        except Exception:  # noqa: BLE001 - a torn last record ends the readable part
            pass
    return messages


def numbered(recovered) -> list:
    """The test publisher's commands (joint ``k``, position k) among recovered messages."""
    return [m for topic, _, m in recovered if topic == COMMAND_TOPIC and list(m.name) == ["k"]]


@pytest.mark.parametrize("user", ["invoking_user", "nobody"])
def test_killed_recorder_loses_at_most_its_flush_period(user):
    """SIGKILL at the worst moment (just before a flush is due) loses at most flush_period_s.

    Also with the recorder (and the publisher: Fast DDS shared memory does not deliver between
    two users) unprivileged, writing into a directory it owns: the tests run as root, and nothing
    in the flush path may rely on that.
    """
    if user == "nobody" and os.geteuid() != 0:
        pytest.skip("already unprivileged: the other case is the non-root run")
    uid = NOBODY if user == "nobody" else None
    with directory_owned_by(uid) as home:
        env = {**ros_env(home, fresh_domain_id()), "HOME": str(home), "ROS_HOME": str(home / "ros")}
        bag = home / "bag"
        recorder = node_process("rads.recorder", env, f"bag:={bag}", f"topics:=[{COMMAND_TOPIC}]",
                                f"flush_period_s:={FLUSH_S}", user=uid)
        recorder.wait_for(r"recording 1 topics", timeout=30)
        (mcap_file,) = bag.glob("*.mcap")
        if uid is not None:
            assert mcap_file.stat().st_uid == uid and os.stat(home / "ros_log").st_uid == uid
        publisher = numbered_commands(env, RATE_HZ, user=uid)
        size, live_k, kill_at = mcap_file.stat().st_size, None, None
        give_up = time.monotonic() + 60
        while kill_at is None or time.monotonic() < kill_at:
            assert time.monotonic() < give_up, "the recorder never flushed our messages:\n" + recorder.output() \
                + "\n" + publisher.output()
            grown = mcap_file.stat().st_size  # the file grows only at a flush: a chunk closes by itself at 1 MiB
            if grown != size:
                size, now = grown, time.monotonic()
                if live_k is None:
                    ours = numbered(recovered_messages(mcap_file))
                    if ours:  # discovery is over: from here on what is sent reaches the recorder at once
                        live_k = int(ours[0].position[0])
                elif kill_at is None:  # a flush of live traffic; the next ones follow every FLUSH_S
                    kill_at = now + 3 * FLUSH_S - KILL_LEAD_S  # two more flushes: over a period at stake
            time.sleep(0.005)
        killed_ns = time.time_ns()
        os.kill(recorder.popen.pid, signal.SIGKILL)
        assert recorder.finish(timeout=10) == -signal.SIGKILL
        publisher.finish(sig=signal.SIGINT, timeout=30)  # its output is complete once it has ended
        assert not (bag / "metadata.yaml").exists()  # written at close, which never came
        recovered = recovered_messages(mcap_file)
    sent = {int(k): int(stamp) for k, stamp in re.findall(r"^sent (\d+) (\d+)$", publisher.output(), re.M)}
    assert recovered[0][0] == "/rads/run_info"
    ours = numbered(recovered)
    assert len(ours) == sum(topic == COMMAND_TOPIC for topic, _, _ in recovered)  # nothing else on the topic
    ks = [int(m.position[0]) for m in ours]
    assert ks == list(range(ks[0], ks[0] + len(ks))), "the flushed part is one gap-free run"
    assert ks[0] <= live_k and all(header_ns(m) == sent[int(m.position[0])] for m in ours)
    latency_ms = max((t - header_ns(m)) / 1e6 for topic, t, m in recovered if topic == COMMAND_TOPIC)
    cutoff_ns = killed_ns - int((FLUSH_S + MARGIN_S) * 1e9)
    must_have = [k for k in sorted(sent) if k >= ks[0] and sent[k] < cutoff_ns]
    assert sent[must_have[-1]] - sent[must_have[0]] >= FLUSH_S * 1e9  # more than a period of traffic at stake
    lost_s = (killed_ns - sent[ks[-1]]) / 1e9
    assert ks[-1] >= must_have[-1], (f"messages up to {(killed_ns - sent[must_have[-1]]) / 1e9:.3f} s before "
                                     f"the kill must survive it; the bag ends {lost_s:.3f} s before it "
                                     f"(largest delivery latency {latency_ms:.1f} ms)")
