"""A rosbag2 writer that splits a bag into numbered MCAP files, as rosbag2 does (ROS-free).

``<bag>/<bag>_0.mcap``, ``<bag>_1.mcap``, ...: a file is closed (with its
summary, so it is a complete MCAP file) and the next one started before a
message once the file reached ``max_bytes`` (counting what its close will add:
the pending chunk, its message index and the summary) or would span
``max_duration_ns``.  With zstd the pending chunk counts uncompressed, so
compressed files come out smaller than the limit.  Every file repeats the schemas and channels (with the
offered QoS), so each one reads on its own; ``metadata.yaml``, written at
close, lists them all, so rosbags' ``AnyReader`` reads the bag as one.
Built on rosbags' ``Writer`` and its MCAP storage (pinned version), whose
file name and chunk buffer it relies on.
"""

from __future__ import annotations

from dataclasses import dataclass
from io import StringIO
from pathlib import Path

from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter
from ruamel.yaml import YAML


@dataclass(frozen=True)
class SplitPolicy:
    max_bytes: int = 0  # 0: no size limit
    max_duration_ns: int = 0  # 0: no duration limit

    def __post_init__(self):
        if self.max_bytes < 0 or self.max_duration_ns < 0:
            raise ValueError(f"split limits must be >= 0 (0: none), got {self.max_bytes} bytes, "
                             f"{self.max_duration_ns} ns")

    @property
    def active(self) -> bool:
        return self.max_bytes > 0 or self.max_duration_ns > 0


@dataclass
class FileInfo:
    """One file of a split bag, as metadata.yaml lists it."""

    name: str
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    count: int = 0

    def add(self, timestamp_ns: int) -> None:
        self.start_ns, self.end_ns = min(self.start_ns, timestamp_ns), max(self.end_ns, timestamp_ns)
        self.count += 1

    def entry(self) -> dict:
        start = self.start_ns if self.count else 0
        return {"path": self.name, "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": max(0, self.end_ns - start)}, "message_count": self.count}


class _Slot:
    """Stands for a directory to rosbags' MCAP storage, which writes ``<dir>/<dir name>.mcap``."""

    def __init__(self, directory: Path, stem: str):
        self.directory, self.name = directory, stem

    def __truediv__(self, other: str) -> Path:
        return self.directory / other


def _yaml_text(data) -> str:
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    stream = StringIO()
    yaml.dump(data, stream)
    return stream.getvalue()


class SplitWriter(Writer):
    """rosbags' ``Writer`` (version 9, MCAP) writing numbered files split by ``policy``."""

    def __init__(self, path: str | Path, policy: SplitPolicy):
        super().__init__(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.policy = policy
        self.files: list[FileInfo] = []
        self._qos_text: dict[int, str] = {}  # connection id -> its offered QoS as the storage stores it
        self._overhead = 0  # bytes the file's close adds besides chunk indexes (metadata, schemas, channels)

    @property
    def file_path(self) -> Path:
        """The file being written."""
        return self.path / self.files[-1].name

    def open(self) -> None:
        try:
            self.path.mkdir(mode=0o755, parents=True)
        except FileExistsError:
            raise WriterError(f"{self.path} exists already, not overwriting.") from None
        self._start_file()

    def _start_file(self) -> None:
        stem = f"{self.path.name}_{len(self.files)}"
        self.files.append(FileInfo(f"{stem}.mcap"))
        self.storage = McapWriter(_Slot(self.path, stem), self.compression_mode)
        added = set()
        for connection in self.connections:  # every file describes every topic
            if connection.msgtype not in added:
                self.storage.add_msgtype(connection)
                added.add(connection.msgtype)
            self.storage.add_connection(connection, self._qos_text[connection.id])
        self._estimate_overhead()

    def add_connection(self, topic: str, msgtype: str, **kwargs):
        connection = super().add_connection(topic, msgtype, **kwargs)
        profiles = dump_qos_v9(list(connection.ext.offered_qos_profiles))
        self._qos_text[connection.id] = _yaml_text(profiles).strip() if profiles else "[]"
        self._estimate_overhead()
        return connection

    def _estimate_overhead(self) -> None:
        """The summary records repeat the schemas and channels, and the file ends with the bag's metadata."""
        schemas = sum(len(s.name) + len(s.encoding) + len(s.data) + 30 for s in self.storage.schemas)
        channels = sum(len(c.topic) + len(c.metadata) + 40 for c in self.storage.channels)
        self._overhead = len(_yaml_text(self._information(self.files[-1:]))) + schemas + channels + 400

    def _file_size(self) -> int:
        """What the file will hold if closed now."""
        storage = self.storage
        pending = sum(len(offsets) for offsets in storage.chunk.msgs.values())
        return storage.bio.tell() + storage.chunk.bio.tell() + 16 * pending + 100 * (len(storage.chunks) + 1) \
            + self._overhead

    def _split_due(self, timestamp_ns: int) -> bool:
        current = self.files[-1]
        if not current.count:
            return False
        if self.policy.max_bytes and self._file_size() >= self.policy.max_bytes:
            return True
        return bool(self.policy.max_duration_ns and timestamp_ns - current.start_ns >= self.policy.max_duration_ns)

    def write(self, connection, timestamp: int, data) -> None:
        if self.storage is not None and self._split_due(timestamp):
            self._finish_file()
            self._start_file()
        super().write(connection, timestamp, data)
        self.files[-1].add(timestamp)

    def _finish_file(self) -> None:
        storage, self.storage = self.storage, None
        storage.close(self.version, _yaml_text(self._information(self.files[-1:])).strip())

    def _information(self, files: list[FileInfo] | None = None) -> dict:
        """metadata.yaml's content for ``files`` (default: all); each file's own metadata record lists
        only itself, so it reads as a bag on its own and later files do not grow with the bag."""
        files = self.files if files is None else files
        count = sum(self.counts.values())
        start = self.min_timestamp if count else 0
        return {
            "version": self.version,
            "storage_identifier": "mcap",
            "relative_file_paths": [f.name for f in files],
            "duration": {"nanoseconds": max(0, self.max_timestamp - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": c.topic, "type": c.msgtype,
                                    "serialization_format": c.ext.serialization_format,
                                    "offered_qos_profiles": dump_qos_v9(c.ext.offered_qos_profiles),
                                    "type_description_hash": c.digest},
                 "message_count": self.counts[c.id]}
                for c in self.connections if isinstance(c.ext, ConnectionExtRosbag2)],
            "compression_format": "",  # zstd chunks are the storage's own (MCAP), as rosbag2 records them
            "compression_mode": "",
            "files": [f.entry() for f in files],
            "custom_data": self.custom_data or None,
            "ros_distro": "rosbags",
        }

    def close(self) -> None:
        """Finish the last file and write metadata.yaml listing every file."""
        assert self.storage is not None
        self._finish_file()
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(_yaml_text({"rosbag2_bagfile_information": self._information()}), "utf8")
        tmp.replace(self.metapath)
