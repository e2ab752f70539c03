"""A Foxglove WebSocket protocol client for tests, decoding with decoders independent of the stack.

It speaks the protocol as Foxglove does (``websockets``): reads ``serverInfo``
and ``advertise``, subscribes to channels by topic, and takes binary
``messageData`` frames (opcode 1, subscription id u32, log time u64, payload).
ROS channels (``cdr`` with a ``ros2msg`` schema) are decoded with
``mcap_ros2``'s decoder built from the advertised schema text, protobuf
channels with ``protobuf`` from the advertised FileDescriptorSet (base64).
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from dataclasses import dataclass, field

import websockets

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


@dataclass
class Received:
    log_time_ns: int
    payload: bytes
    message: object  # decoded


@dataclass
class Session:
    server_info: dict = field(default_factory=dict)
    channels: dict[str, dict] = field(default_factory=dict)  # topic -> advertised channel
    received: dict[str, list[Received]] = field(default_factory=dict)


def ros2_decoder(channel: dict):
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    assert channel["encoding"] == "cdr" and channel["schemaEncoding"] == "ros2msg", channel
    schema = Schema(id=1, name=channel["schemaName"], encoding="ros2msg", data=channel["schema"].encode())
    return DecoderFactory().decoder_for("cdr", schema)


def protobuf_decoder(channel: dict):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf", channel
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))
    return cls.FromString


def decoder_for(channel: dict):
    return ros2_decoder(channel) if channel["encoding"] == "cdr" else protobuf_decoder(channel)


async def _collect(url: str, wanted: dict[str, int], timeout_s: float, connect_s: float) -> Session:
    session = Session()
    end = time.monotonic() + connect_s
    while True:
        try:
            socket = await websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except OSError:
            assert time.monotonic() < end, f"no Foxglove server at {url} within {connect_s} s"
            await asyncio.sleep(0.2)
    subscriptions, decoders = {}, {}
    end = time.monotonic() + timeout_s

    def done() -> bool:
        return all(len(session.received.get(t, ())) >= n for t, n in wanted.items())

    async with socket:
        while not done():
            left = end - time.monotonic()
            assert left > 0, (f"within {timeout_s} s got only "
                              f"{ {t: len(r) for t, r in session.received.items()} } of {wanted}; "
                              f"advertised {sorted(session.channels)}")
            try:
                frame = await asyncio.wait_for(socket.recv(), left)
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, str):
                message = json.loads(frame)
                if message["op"] == "serverInfo":
                    session.server_info = message
                elif message["op"] == "advertise":
                    for channel in message["channels"]:
                        session.channels[channel["topic"]] = channel
                        if channel["topic"] in wanted and channel["topic"] not in subscriptions.values():
                            sid = len(subscriptions) + 1
                            subscriptions[sid] = channel["topic"]
                            decoders[channel["topic"]] = decoder_for(channel)
                            await socket.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": sid, "channelId": channel["id"]}]}))
                continue
            assert frame[0] == MESSAGE_DATA, f"unexpected binary opcode {frame[0]}"
            sid, log_time = struct.unpack_from("<IQ", frame, 1)
            topic, payload = subscriptions[sid], bytes(frame[13:])
            session.received.setdefault(topic, []).append(Received(log_time, payload, decoders[topic](payload)))
    return session


def collect(url: str, wanted: dict[str, int], timeout_s: float = 30.0, connect_s: float = 30.0) -> Session:
    """Connect, subscribe to the ``wanted`` topics as they are advertised, and return once each has
    delivered at least its count of messages (AssertionError after ``timeout_s``)."""
    return asyncio.run(_collect(url, wanted, timeout_s, connect_s))
