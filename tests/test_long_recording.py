"""Long recordings: bags split into numbered MCAP files by size or duration, zstd chunks, read back whole."""

from __future__ import annotations

import re
import signal
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from ros_helpers import fresh_domain_id, numbered_commands, rads_process, ros_env, wait_until
from rads.bag_split import SplitPolicy
from rads.bag_tools import format_info
from rads.bagfile import RUN_INFO_TOPIC, TYPESTORE, BagRecorder, RecorderError
from rads_model.ros_support import COMMAND_TOPIC

STRING = "std_msgs/msg/String"


def numbered(k: int, padding: int = 0) -> bytes:
    message = TYPESTORE.types[STRING](data=f"{k} " + "x" * padding)
    return bytes(TYPESTORE.serialize_cdr(message, STRING))


def rosbags_messages(bag: Path) -> list[tuple[str, int, object]]:
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def mcap_files(bag: Path) -> list[Path]:
    """The bag's files in metadata.yaml's order (which must be every file in the directory)."""
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    names = info["relative_file_paths"]
    assert sorted(names) == sorted(p.name for p in bag.glob("*.mcap"))
    assert [f["path"] for f in info["files"]] == names
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"]
    return [bag / name for name in names]


def mcap_messages(path: Path) -> tuple[list[tuple[str, int, object]], set[str]]:
    """(topic, log time, decoded message) of one file through the mcap library, and its chunk compressions."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0  # a complete file: summary, footer
        for channel in summary.channels.values():
            assert "offered_qos_profiles" in channel.metadata
        messages = [(channel.topic, m.log_time, decoded) for _s, channel, m, decoded in reader.iter_decoded_messages()]
        return messages, {index.compression for index in summary.chunk_indexes}


def test_a_bag_split_by_size_and_by_duration_reads_back_whole(tmp_path):
    run_info = {"start_ns": 10**18}
    by_size = BagRecorder(tmp_path / "by_size", run_info, "name: x\n", split=SplitPolicy(max_bytes=8_000))
    by_time = BagRecorder(tmp_path / "by_time", run_info, split=SplitPolicy(max_duration_ns=500_000_000),
                          compression="zstd")
    for k in range(1000):
        stamp = 10**18 + 10_000_000 * k + 1  # 100 Hz for 10 s, from just after the run info
        for recorder in (by_size, by_time):
            recorder.write("/n", STRING, stamp, numbered(k, k % 5 * 40))
            if k % 100 == 99:
                recorder.flush()  # as the recorder node does once a second
    for recorder in (by_size, by_time):
        recorder.close()
    assert by_size.files[0] == "by_size_0.mcap" and len(by_size.files) >= 10
    assert by_time.files == [f"by_time_{i}.mcap" for i in range(20)]  # 10 s in 0.5 s files
    for bag in (tmp_path / "by_size", tmp_path / "by_time"):
        messages = rosbags_messages(bag)
        assert messages[0][0] == RUN_INFO_TOPIC
        assert [int(m.data.split()[0]) for topic, _, m in messages if topic == "/n"] == list(range(1000))
        files = mcap_files(bag)
        per_file = []
        for path in files:
            file_messages, compressions = mcap_messages(path)
            assert compressions == ({"zstd"} if bag.name == "by_time" else {""})
            per_file.append([int(m.data.split()[0]) for topic, _, m in file_messages if topic == "/n"])
        joined = [k for ks in per_file for k in ks]
        assert joined == list(range(1000)), "every message in exactly one file, in order: none lost at a split"
        assert "messages  1001" in format_info(bag)
    for path in mcap_files(tmp_path / "by_size")[:-1]:
        assert path.stat().st_size < 8_000 + 2_000  # the limit, one message and the file's summary
    with AnyReader([tmp_path / "by_time"], default_typestore=TYPESTORE) as reader:
        times = [t for c, t, _ in reader.messages() if c.topic == "/n"]
    spans = []
    for path in mcap_files(tmp_path / "by_time"):
        stamps = [t for topic, t, _ in mcap_messages(path)[0] if topic == "/n"]
        spans.append(max(stamps) - min(stamps))
    assert max(spans) < 500_000_000 and len(times) == 1000
    # the whole bag's metadata still carries the run's custom data
    info = yaml.safe_load((tmp_path / "by_size" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"]["rads.scene"] == "name: x\n" and info["storage_identifier"] == "mcap"


def test_compression_is_checked_and_shrinks_the_file(tmp_path):
    with pytest.raises(RecorderError, match="compression 'lz4'"):
        BagRecorder(tmp_path / "bad", {"start_ns": 1}, compression="lz4")
    sizes = {}
    for compression in ("", "zstd"):
        recorder = BagRecorder(tmp_path / f"bag{compression}", {"start_ns": 1}, compression=compression)
        for k in range(2000):
            recorder.write("/n", STRING, 2 + k, numbered(k, 100))
        recorder.close()
        (path,) = (tmp_path / f"bag{compression}").glob("*.mcap")
        sizes[compression] = path.stat().st_size
        assert [int(m.data.split()[0]) for t, _, m in mcap_messages(path)[0] if t == "/n"] == list(range(2000))
    assert sizes["zstd"] < sizes[""] / 5


def test_rads_record_splits_and_compresses_a_live_topic_losing_nothing(tmp_path):
    """Two recorders of the same 100 Hz publisher: split by size (topics before the bag) and zstd split by time."""
    env = ros_env(tmp_path, fresh_domain_id())
    split_bag, zstd_bag = tmp_path / "split", tmp_path / "zstd"
    recorders = [rads_process(["record", "--topics", COMMAND_TOPIC, str(split_bag), "--max-bag-size", "20000"], env),
                 rads_process(["record", str(zstd_bag), "--topics", COMMAND_TOPIC, "--compression", "zstd",
                               "--max-bag-duration", "1"], env)]
    for recorder in recorders:
        recorder.wait_for(r"recording 1 topics", timeout=60)
    publisher = numbered_commands(env, 100.0)
    # files appear as recorded data fills them: 3 of 20 kB, and 4 one-second files (the fifth opened)
    wait_until(lambda: len(list(split_bag.glob("*.mcap"))) >= 4 and len(list(zstd_bag.glob("*.mcap"))) >= 5, 90,
               "split files")
    publisher.finish(sig=signal.SIGINT, timeout=30)
    sent = [int(k) for k in re.findall(r"^sent (\d+) ", publisher.output(), re.M)]
    for recorder in recorders:
        assert recorder.finish(sig=signal.SIGINT, timeout=60) == 0, recorder.output()
    for bag, files in ((split_bag, 3), (zstd_bag, 4)):
        ks = [int(m.position[0]) for topic, _, m in rosbags_messages(bag) if topic == COMMAND_TOPIC]
        # gap-free from the first message discovery let through to the last one sent (the publisher may
        # be interrupted between a publish and its "sent" line)
        assert ks == list(range(ks[0], ks[-1] + 1)) and ks[-1] >= sent[-1], (bag, ks[:3], ks[-3:], sent[-1])
        paths = mcap_files(bag)
        assert len(paths) >= files, paths
        joined = []
        for path in paths:
            messages, compressions = mcap_messages(path)
            assert compressions <= ({"zstd"} if bag == zstd_bag else {""})
            joined += [int(m.position[0]) for topic, _, m in messages if topic == COMMAND_TOPIC]
        assert joined == ks
    assert re.search(rf"bag {split_bag}: \d+ messages .* in \d+ files", recorders[0].output())
