"""Foxglove: the bridge over the WebSocket protocol (in process and on a launched stack), the layout,
bag playback to Foxglove, and the recorder's bags as Foxglove reads MCAP files."""

from __future__ import annotations

import json
import re
import signal
import threading

import numpy as np
import pytest

from conftest import SCENES
from foxglove_client import collect
from ros_helpers import flushed_messages, fresh_domain_id, interrupt, rads_process, ros_env, wait_until
from rads.bagfile import TYPESTORE
from rads.foxglove_bridge import BridgeError, BridgeOptions, FoxgloveBridge, advertise_all
from rads.foxglove_layout import SHIPPED_LAYOUT, layout_json, plotted_servos
from rads.foxglove_scene import SCENE_TOPIC, SceneStyle, grid_triangles
from rads_model.scene import load_scene

BALL = SCENES / "lattice_11x15_ball.yaml"
STATE = "/rads/servo/state"
COMMAND = "/rads/servo/command"
SURFACE = "/rads/model/surface"
TRACKED = "/rads/ball/position"
SERVER_LINE = r"Foxglove WebSocket server on (ws://127\.0\.0\.1:\d+)"
Types = TYPESTORE.types


def point_stamped(x: float, y: float, z: float, frame: str = "rads_lattice") -> bytes:
    header = Types["std_msgs/msg/Header"](stamp=Types["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id=frame)
    point = Types["geometry_msgs/msg/Point"](x=x, y=y, z=z)
    message = Types["geometry_msgs/msg/PointStamped"](header=header, point=point)
    return bytes(TYPESTORE.serialize_cdr(message, "geometry_msgs/msg/PointStamped"))


# ---------------------------------------------------------------- the core, in process

def test_grid_triangles_cover_every_square_once_facing_up():
    rows, cols = 4, 6
    triangles = grid_triangles(rows, cols)
    assert triangles.shape == (2 * (rows - 1) * (cols - 1), 3)
    y, x = np.mgrid[0:rows, 0:cols]
    points = np.stack([x.ravel(), y.ravel(), np.zeros(rows * cols)], axis=-1).astype(float)
    a, b, c = (points[triangles[:, k]] for k in range(3))
    normals = np.cross(b - a, c - a)
    assert (normals[:, 2] == 1).all()  # each half a unit square, counter-clockwise seen from above (z up)
    # the two triangles of a square share its diagonal and together use its four corners
    squares = {}
    for triangle in triangles:
        corner = (points[triangle][:, :2].min(axis=0)).astype(int)
        squares.setdefault(tuple(corner), set()).update(triangle.tolist())
    assert len(squares) == (rows - 1) * (cols - 1)
    for (cx, cy), used in squares.items():
        assert used == {cy * cols + cx, cy * cols + cx + 1, (cy + 1) * cols + cx, (cy + 1) * cols + cx + 1}


def test_bridge_serves_ros_messages_and_the_tracked_ball_as_a_sphere_on_demand():
    bridge = FoxgloveBridge(BridgeOptions(port=0, scene=SceneStyle(ball_radius_m=0.025),
                                          topic_whitelist=("/rads/.*",)))
    try:
        problems = advertise_all(bridge, [(TRACKED, "geometry_msgs/msg/PointStamped"),
                                          ("/rosout", "rcl_interfaces/msg/Log"),
                                          ("/rads/unknown", "no_pkg/msg/Nothing")])
        assert set(bridge.msgtypes) == {TRACKED}  # /rosout is not whitelisted, the unknown type is reported
        assert list(problems) == ["/rads/unknown"] and "no_pkg/msg/Nothing" in problems["/rads/unknown"]
        assert bridge.wanted_topics() == set()  # nobody watches: nothing to subscribe to
        raw = point_stamped(0.31, 0.22, 0.045)
        sent = threading.Event()

        def feed():  # publish until the client has subscribed and got its messages
            while not sent.wait(0.05):
                if TRACKED in bridge.wanted_topics():
                    bridge.publish(TRACKED, raw, 1_234_567_890)
        feeder = threading.Thread(target=feed)
        feeder.start()
        try:
            session = collect(bridge.url, {TRACKED: 1, SCENE_TOPIC: 1}, timeout_s=20)
        finally:
            sent.set()
            feeder.join()
    finally:
        bridge.close()
    assert session.server_info["name"] == "rads"
    channel = session.channels[TRACKED]
    assert (channel["schemaName"], channel["encoding"], channel["schemaEncoding"]) == \
        ("geometry_msgs/msg/PointStamped", "cdr", "ros2msg")
    got = session.received[TRACKED][0]
    assert got.payload == raw and got.log_time_ns == 1_234_567_890
    assert (got.message.point.x, got.message.point.y, got.message.point.z) == (0.31, 0.22, 0.045)
    assert got.message.header.frame_id == "rads_lattice"
    update = session.received[SCENE_TOPIC][0].message
    (entity,) = update.entities
    assert entity.id == "ball_tracked" and entity.frame_id == "rads_lattice"
    assert (entity.timestamp.seconds, entity.timestamp.nanos) == (5, 7)
    assert entity.lifetime.ToNanoseconds() == 500_000_000  # a lost ball disappears
    (sphere,) = entity.spheres
    assert (sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z) == (0.31, 0.22, 0.045)
    assert (sphere.size.x, sphere.size.y, sphere.size.z) == (0.05, 0.05, 0.05)


def test_bridge_options_and_a_taken_port_are_reported():
    with pytest.raises(BridgeError, match="port must be an integer in 0..65535"):
        BridgeOptions(port=70000)
    with pytest.raises(BridgeError, match=r"'\(' is not a regular expression"):
        BridgeOptions(topic_whitelist=("(",))
    first = FoxgloveBridge(BridgeOptions(port=0))
    try:
        with pytest.raises(BridgeError, match=f"127.0.0.1:{first.port}: .*Address already in use"):
            FoxgloveBridge(BridgeOptions(port=first.port))
    finally:
        first.close()


# ---------------------------------------------------------------- the layout

def test_shipped_layout_is_the_ball_bench_layout_with_its_panels():
    text = SHIPPED_LAYOUT.read_text()
    assert text == layout_json(load_scene(BALL)), "regenerate: python -m rads.foxglove_layout --out " \
                                                  "tools/foxglove_layout.json"
    layout = json.loads(text)
    panels = {}

    def walk(node):
        if node["type"] == "panel":
            panels[node["panelType"]] = node["config"]
        for item in node.get("items", []):
            walk(item["content"])
    walk(layout["content"])
    assert set(panels) == {"ThreeDee", "Plot", "DiagnosticsSummary"}
    assert set(panels["ThreeDee"]["topics"]) == {SURFACE, SCENE_TOPIC}
    assert panels["ThreeDee"]["followTf"] == "rads_lattice"
    assert panels["DiagnosticsSummary"]["topicToRender"] == "/diagnostics"
    values = [series["value"] for series in panels["Plot"]["paths"]]
    # command and state of the first servo of each of the bench's three rows (actuators 0, 3, 6)
    assert values == [f"{topic}.position[{i}]" for i in (0, 3, 6) for topic in (COMMAND, STATE)]


# ---------------------------------------------------------------- a launched stack, its bag, its playback

@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """The simulated bench launched with --foxglove and a recording; a client watching it."""
    tmp = tmp_path_factory.mktemp("foxglove")
    env = ros_env(tmp, fresh_domain_id())
    bag = tmp / "bag"
    launch = rads_process(["launch", str(BALL), "--sim", "--no-camera", "--foxglove-port", "0",
                           "--record", str(bag)], env)
    try:
        url = launch.wait_for(SERVER_LINE, timeout=60).group(1)
        session = collect(url, {STATE: 20, COMMAND: 20, SURFACE: 8, SCENE_TOPIC: 8}, timeout_s=60)
        # the recorder matches the publishers in its own time: until its flushed file holds a few
        # seconds of state and surface, the bag would be too short to play
        wait_until(lambda: len(flushed_messages(bag).get(SURFACE, ())) >= 30, 60, "30 surfaces in the bag")
    except AssertionError as error:
        raise AssertionError(f"{error}\nlaunch output:\n{launch.output()}") from None
    finally:
        code = interrupt(launch)  # Ctrl-C: the launcher stops the nodes, the recorder last
    assert code == 0, launch.output()
    return {"session": session, "bag": bag, "env": env, "output": launch.output()}


def test_live_stack_topics_decode_as_ros2_messages(live_run):
    session = live_run["session"]
    scene = load_scene(BALL)
    names = [a.name for a in scene.actuators]
    for topic, msgtype in ((STATE, "sensor_msgs/msg/JointState"), (COMMAND, "sensor_msgs/msg/JointState"),
                           (SURFACE, "sensor_msgs/msg/PointCloud2")):
        channel = session.channels[topic]
        assert (channel["schemaName"], channel["encoding"], channel["schemaEncoding"]) == (msgtype, "cdr", "ros2msg")
    for topic in (STATE, COMMAND):
        for got in session.received[topic]:
            assert list(got.message.name) == names
            positions = np.array(got.message.position)
            assert np.isfinite(positions).all()
            assert (np.degrees(positions) >= scene.cell.angle_min_deg - 1e-6).all()
            assert (np.degrees(positions) <= scene.cell.angle_max_deg + 1e-6).all()
    # the layout's plot indices are where those servos are in the messages
    for name, index in plotted_servos(scene):
        assert session.received[STATE][0].message.name[index] == name
    # the wave moves the servos while the client watches
    commanded = np.array([got.message.position for got in session.received[COMMAND]])
    assert np.ptp(commanded, axis=0).max() > 1e-3
    # log times are receive times: increasing, near the messages' own stamps
    for topic in (STATE, COMMAND):
        times = [got.log_time_ns for got in session.received[topic]]
        assert times == sorted(times)
        for got in session.received[topic]:
            stamp = got.message.header.stamp.sec * 10**9 + got.message.header.stamp.nanosec
            assert 0 <= got.log_time_ns - stamp < 2 * 10**9
    for got in session.received[SURFACE]:
        cloud = got.message
        assert cloud.header.frame_id == "rads_lattice"
        assert cloud.width * cloud.height == scene.lattice.rows * scene.lattice.cols
        assert [f.name for f in cloud.fields][:3] == ["x", "y", "z"]


def test_live_scene_mesh_is_the_surface_cloud(live_run):
    session = live_run["session"]
    scene = load_scene(BALL)
    clouds = {got.log_time_ns: got.message for got in session.received[SURFACE]}
    matched = 0
    balls = 0
    for got in session.received[SCENE_TOPIC]:
        entities = {entity.id: entity for entity in got.message.entities}
        assert set(entities) <= {"surface", "ball_model", "ball_tracked"}, entities.keys()
        if "ball_model" in entities:  # the model's ball, a sphere of the scene's radius
            (sphere,) = entities["ball_model"].spheres
            assert sphere.size.x == pytest.approx(2 * scene.ball.radius_mm * 1e-3)
            balls += 1
        if "surface" not in entities:
            continue
        entity = entities["surface"]
        assert entity.frame_id == "rads_lattice"
        (mesh,) = entity.triangles
        assert len(mesh.points) == scene.lattice.rows * scene.lattice.cols == len(mesh.colors)
        assert len(mesh.indices) == 3 * 2 * (scene.lattice.rows - 1) * (scene.lattice.cols - 1)
        cloud = clouds.get(got.log_time_ns)  # the same message, forwarded at the same time
        if cloud is None:
            continue
        matched += 1
        step = cloud.point_step // 4
        xyz = np.frombuffer(bytes(cloud.data), dtype="<f4").reshape(-1, step)[:, :3]
        np.testing.assert_array_equal(np.array([(p.x, p.y, p.z) for p in mesh.points]), xyz.astype(float))
    assert matched >= 1, "no scene update with the log time of a forwarded surface"
    assert balls >= 1, "no scene update drew the model's ball"


def test_recorded_bag_is_an_mcap_file_foxglove_opens_as_it_is(live_run):
    """Read with the ``mcap`` reader (not rosbags, which wrote it): profile ros2, ros2msg schemas, cdr
    messages, and every channel's first message decodes with its own schema."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = sorted(live_run["bag"].glob("*.mcap"))
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        assert {schema.encoding for schema in summary.schemas.values()} == {"ros2msg"}
        assert {channel.message_encoding for channel in summary.channels.values()} == {"cdr"}
        topics = {channel.topic: summary.schemas[channel.schema_id].name for channel in summary.channels.values()}
        assert topics[STATE] == "sensor_msgs/msg/JointState" and topics[SURFACE] == "sensor_msgs/msg/PointCloud2"
        first = {}
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            first.setdefault(channel.topic, decoded)
    assert set(first) == set(topics)
    assert list(first[STATE].name) == [a.name for a in load_scene(BALL).actuators]
    assert json.loads(first["/rads/run_info"].data)["scene_name"] == "lattice_11x15_ball"


def test_bag_play_serves_the_recorded_bytes_to_foxglove(live_run, tmp_path):
    from rosbags.highlevel import AnyReader

    with AnyReader([live_run["bag"]], default_typestore=TYPESTORE) as reader:
        recorded = {bytes(raw) for connection, _t, raw in reader.messages() if connection.topic == STATE}
        span_s = (reader.end_time - reader.start_time) * 1e-9
    player = rads_process(["bag", "play", str(live_run["bag"]), "--topics", STATE, SURFACE, "--foxglove-port", "0",
                           "--start", f"{max(0.0, span_s - 3):.1f}", "--loop"], live_run["env"])
    url = player.wait_for(SERVER_LINE, timeout=60).group(1)
    session = collect(url, {STATE: 10, SCENE_TOPIC: 2}, timeout_s=30)
    assert player.finish(sig=signal.SIGINT, timeout=30) == 0, player.output()
    assert set(session.channels) == {STATE, SURFACE, SCENE_TOPIC}  # what is played, and the scene
    for got in session.received[STATE]:
        assert got.payload in recorded  # forwarded as recorded, byte for byte
    # the scene in the bag's run info gives the mesh its lattice shape
    (entity,) = session.received[SCENE_TOPIC][0].message.entities
    assert entity.id == "surface" and len(entity.triangles[0].points) == 11 * 15
    forwarded = re.search(r"forwarded (\d+) messages \(([^)]*)\)", player.output())
    assert forwarded and int(forwarded.group(1)) >= 10, player.output()
