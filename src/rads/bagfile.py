"""Writing rosbag2 bags (MCAP storage, metadata version 9) with rosbags (ROS-free).

MCAP is append-only: ``flush`` writes the pending chunk, so after a crash or a
full disk every message up to the last flush stays readable from the file.

Connections are added when a topic's first message arrives, with the QoS its
publishers offered.  A bag is never overwritten.  The run's scene and
parameters go into the bag twice: as a first message on ``/rads/run_info``
(std_msgs/String, JSON; survives a killed recorder) and as custom metadata
(``rads.scene``, ``rads.run``; written at close).

Long recordings: ``split`` closes the file and starts the next one at a size or
duration (``rads.bag_split``: ``<bag>_0.mcap``, ``<bag>_1.mcap``, ...), and
``compression="zstd"`` compresses each MCAP chunk.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from rosbags.interfaces import Qos
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_typestore

from .bag_split import SplitPolicy, SplitWriter

RUN_INFO_TOPIC = "/rads/run_info"
COMPRESSIONS = ("", "zstd")
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class RecorderError(RuntimeError):
    """The bag cannot be created or written (exists already, disk full, I/O error)."""


class BagRecorder:
    def __init__(self, path: str | Path, run_info: dict, scene_text: str = "", defer_run_info: bool = False,
                 split: SplitPolicy = SplitPolicy(), compression: str = ""):
        """``defer_run_info``: stamp the run info with the first message's time instead of
        ``run_info["start_ns"]`` (a recorder on /clock time knows no bag time before that).
        ``split``: numbered files at a size or duration; ``compression``: "" or "zstd" (MCAP chunks)."""
        if compression not in COMPRESSIONS:
            raise RecorderError(f"compression {compression!r}: must be one of {COMPRESSIONS}")
        self.path = Path(path)
        if self.path.exists():
            raise RecorderError(f"{self.path}: exists already; a bag is never overwritten")
        if not self.path.parent.is_dir():
            raise RecorderError(f"{self.path.parent}: no such directory for the bag")
        try:
            self._writer = SplitWriter(self.path, split) if split.active else \
                Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            if compression:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            self._writer.set_custom_data("rads.run", json.dumps(run_info, sort_keys=True))
            if scene_text:
                self._writer.set_custom_data("rads.scene", scene_text)
            self._writer.open()
        except (WriterError, OSError) as error:
            raise RecorderError(f"{self.path}: cannot create bag: {error}") from None
        self._connections = {}
        self.counts: dict[str, int] = {}
        self.closed = False
        info = TYPESTORE.types["std_msgs/msg/String"](data=json.dumps({**run_info, "scene": scene_text}))
        self._run_info = bytes(TYPESTORE.serialize_cdr(info, "std_msgs/msg/String"))
        if not defer_run_info:
            self._write_run_info(run_info["start_ns"])

    def _write_run_info(self, timestamp_ns: int) -> None:
        data, self._run_info = self._run_info, None
        self.write(RUN_INFO_TOPIC, "std_msgs/msg/String", timestamp_ns, data)

    def write(self, topic: str, msgtype: str, timestamp_ns: int, data: bytes, qos: Sequence[Qos] = ()) -> None:
        """Append one serialized (CDR) message; raises ``RecorderError`` on any I/O failure."""
        if self.closed:
            raise RecorderError(f"{self.path}: bag is closed")
        if self._run_info is not None and topic != RUN_INFO_TOPIC:
            self._write_run_info(timestamp_ns)
        try:
            connection = self._connections.get(topic)
            if connection is None:
                connection = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                                         offered_qos_profiles=list(qos))
                self._connections[topic] = connection
            self._writer.write(connection, timestamp_ns, data)
        except OSError as error:
            raise RecorderError(f"{self.path}: write failed after {sum(self.counts.values())} messages: "
                                f"{error.strerror or error}") from None
        self.counts[topic] = self.counts.get(topic, 0) + 1

    @property
    def files(self) -> list[str]:
        """The bag's storage files so far (several when split)."""
        if isinstance(self._writer, SplitWriter):
            return [f.name for f in self._writer.files]
        return [f"{self.path.name}.mcap"]

    def flush(self) -> None:
        """Write the pending MCAP chunk to disk now.

        rosbags closes a chunk only at 1 MiB, so a killed recorder would lose
        seconds of data; flushing once a second bounds the loss to that second.
        """
        storage = getattr(self._writer, "storage", None)
        if self.closed or storage is None or not hasattr(storage, "close_chunk"):
            return
        try:
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        except OSError as error:
            raise RecorderError(f"{self.path}: write failed after {sum(self.counts.values())} messages: "
                                f"{error.strerror or error}") from None

    def close(self) -> None:
        """Finish the bag (summary, metadata.yaml); safe to call twice; raises on I/O failure."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.close()
        except OSError as error:
            raise RecorderError(f"{self.path}: closing failed ({error.strerror or error}); messages written "
                                f"before the failure remain readable from the MCAP file") from None
