"""``rads bag play``: re-publish a recorded bag with its timing and QoS, optionally with /clock.

The schedule is ``rads.bag_play``'s; this module is its rclpy side: one
publisher per played topic with the QoS its publishers offered when it was
recorded (reliability, durability, deadline, lifespan, liveliness; history
keep-last ``--qos-depth``, as discovery does not carry the depth), and
``/clock`` (rosgraph_msgs/Clock, reliable, depth 1) with ``--clock``.
"""

from __future__ import annotations

import sys
import time

from .cli_common import non_negative_float, positive_float
from .foxglove_options import add_foxglove_options, foxglove_port

#: rosbag2 publishes /clock at 40 Hz by default; the stack's nodes run at 100 Hz.
DEFAULT_CLOCK_HZ = 100.0
#: A recorded duration this long or longer is rclpy's "infinite" (the DDS default).
_INFINITE_NS = 2**63 - 1 - 1_000_000_000


def _duration(qos_time):
    from rclpy.duration import Duration

    ns = int(qos_time.sec) * 1_000_000_000 + int(qos_time.nsec)
    return Duration() if ns >= _INFINITE_NS or ns <= 0 else Duration(nanoseconds=ns)


def playback_qos(recorded, depth: int):
    """(rclpy QoSProfile, note or None) from the offered profiles recorded for one topic.

    All recorded publishers agreeing: their policies; none recorded or disagreeing: the ROS
    default (reliable, volatile), with a note saying so (``ros2 bag play`` does the same).
    """
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy)

    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth)
    if not recorded:
        return profile, "no offered QoS recorded: reliable, volatile"
    policies = {(q.reliability.value, q.durability.value, q.liveliness.value) for q in recorded}
    if len(policies) > 1:
        return profile, "its recorded publishers offered different QoS: reliable, volatile"
    first = recorded[0]
    # a policy discovery reported as unknown or system default keeps the ROS default
    if first.reliability.value in (ReliabilityPolicy.RELIABLE.value, ReliabilityPolicy.BEST_EFFORT.value):
        profile.reliability = ReliabilityPolicy(first.reliability.value)
    if first.durability.value in (DurabilityPolicy.TRANSIENT_LOCAL.value, DurabilityPolicy.VOLATILE.value):
        profile.durability = DurabilityPolicy(first.durability.value)
    if first.liveliness.value in (LivelinessPolicy.AUTOMATIC.value, LivelinessPolicy.MANUAL_BY_TOPIC.value):
        profile.liveliness = LivelinessPolicy(first.liveliness.value)
    profile.deadline = _duration(first.deadline)
    profile.lifespan = _duration(first.lifespan)
    profile.liveliness_lease_duration = _duration(first.liveliness_lease_duration)
    return profile, None


def _policy_name(value) -> str:
    return value.name.lower().replace("_", " ")


def _foxglove_bridge(source, topics, port: int):
    """The played topics served to Foxglove, the 3D scene from the scene in the bag's run info."""
    from rads_model.scene import SceneError, parse_scene

    from .foxglove_bridge import BridgeOptions, FoxgloveBridge, advertise_all
    from .foxglove_scene import SceneStyle

    text = source.run_info().get("scene", "")
    try:
        scene = parse_scene(text, f"{source.path} run info") if text else None
    except SceneError as error:
        print(f"[play] the bag's scene is not readable ({error}): a 30 mm ball, no surface mesh", flush=True)
        scene = None
    bridge = FoxgloveBridge(BridgeOptions(port=port, scene=SceneStyle.for_scene(scene)))
    for topic, problem in advertise_all(bridge, [(t.topic, t.msgtype) for t in topics]).items():
        print(f"[play] {topic}: not served to Foxglove: {problem}", flush=True)
    print(f"[play] Foxglove WebSocket server on {bridge.url}", flush=True)
    return bridge


def cmd_bag_play(args) -> int:
    from .bag_play import BagSource, PlayError, PlayOptions, play
    from .foxglove_bridge import BridgeError
    from .cli_common import UsageError
    from .topic_tools import ros_session, stop_on_signals

    from .record_options import bag_and_topics

    bag_and_topics(args)
    try:
        options = PlayOptions(tuple(args.topics or ()), args.rate, args.start, args.loop,
                              args.clock if args.clock is not None else None)
    except PlayError as error:
        raise UsageError(str(error)) from None
    source = BagSource(args.bag)
    bridge = None
    try:
        topics = source.select(options.topics)
        if not topics:
            raise PlayError(f"{args.bag}: no topics to play")
        if foxglove_port(args) is not None:
            bridge = _foxglove_bridge(source, topics, foxglove_port(args))
        stop_on_signals()
        with ros_session(args.domain_id, args.network, "rads_player") as session:
            from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

            from .topic_tools import message_class

            publishers = {}
            for topic in topics:
                qos, note = playback_qos(topic.qos, args.qos_depth)
                try:
                    cls = message_class(topic.msgtype)
                except (ImportError, AttributeError, ValueError):
                    raise PlayError(f"{topic.topic}: type {topic.msgtype} is not installed here (leave the topic "
                                    f"out with --topics)") from None
                publishers[topic.topic] = session.node.create_publisher(cls, topic.topic, qos)
                print(f"[play] {topic.topic} ({topic.msgtype}, {topic.count} messages): "
                      f"{_policy_name(qos.reliability)}, {_policy_name(qos.durability)}"
                      f"{f' ({note})' if note else ''}", flush=True)
            publish_clock = None
            waited = dict(publishers)  # the topics --wait-for-subscribers waits on
            if options.clock_hz is not None:
                from rosgraph_msgs.msg import Clock

                clock_pub = session.node.create_publisher(
                    Clock, "/clock", QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                                reliability=ReliabilityPolicy.RELIABLE))
                clock_message = Clock()
                waited["/clock"] = clock_pub  # the bag's time from its first tick, for every reader

                def publish_clock(bag_ns: int) -> None:
                    clock_message.clock.sec, clock_message.clock.nanosec = divmod(bag_ns, 1_000_000_000)
                    clock_pub.publish(clock_message)

            try:
                _wait_for_subscribers(waited, args.wait_for_subscribers)
                time.sleep(args.delay)
            except KeyboardInterrupt:
                print("[play] interrupted before playing", flush=True)
                return 0
            span = (source.end_ns - source.start_ns) * 1e-9 - options.start_s
            print(f"[play] playing {sum(t.count for t in topics)} messages on {len(topics)} topics from "
                  f"{args.bag}: {span:.2f} s of bag at rate {options.rate:g}"
                  f"{f', /clock at {options.clock_hz:g} Hz' if options.clock_hz else ''}"
                  f"{', looping' if options.loop else ''}", flush=True)
            publish = lambda topic, raw: publishers[topic].publish(raw)  # noqa: E731
            if bridge is not None:
                publish = bridge.tee(publish, time.time_ns)
            report = play(source, [t.topic for t in topics], options, publish, publish_clock)
            print(f"[play] {report.summary()}", flush=True)
    except PlayError as error:
        raise UsageError(str(error)) from None
    except BridgeError as error:
        print(f"rads: error: {error}", file=sys.stderr)
        return 1
    finally:
        if bridge is not None:
            print(f"[play] {bridge.summary()}", flush=True)
            bridge.close()
        source.close()
    return 0


def _wait_for_subscribers(publishers: dict, count: int) -> None:
    """Block until every played topic (and /clock, when it is played) has ``count`` matched subscriptions."""
    waiting = [t for t, p in publishers.items() if p.get_subscription_count() < count]
    if waiting:
        print(f"[play] waiting for {count} subscriber(s) on {', '.join(waiting)}", flush=True)
    while any(p.get_subscription_count() < count for p in publishers.values()):
        time.sleep(0.02)




def _depth(text: str) -> int:
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def add_play_parser(bag_commands) -> None:
    play = bag_commands.add_parser(
        "play", help="re-publish a bag with its recorded timing and QoS",
        description="Re-publish a bag's messages at their recorded receive times (scaled by --rate), each topic "
                    "with the QoS its publishers offered when recorded, as ros2 bag play does.  --clock also "
                    "publishes /clock with the bag's time, for nodes run with use_sim_time:=true.  Ends with the "
                    "achieved lateness (publish time minus due time).  /rads/run_info is played only if named.")
    play.add_argument("bag", nargs="?", help="bag directory (before or after --topics)")
    play.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to play (default: all)")
    play.add_argument("--rate", type=positive_float, default=1.0, help="playback speed factor (default 1)")
    play.add_argument("--start", type=non_negative_float, default=0.0, metavar="S",
                      help="start S seconds into the bag (default 0)")
    play.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C")
    play.add_argument("--clock", type=positive_float, nargs="?", const=DEFAULT_CLOCK_HZ, metavar="HZ",
                      help=f"publish /clock at HZ (default {DEFAULT_CLOCK_HZ:g} when given without a rate)")
    play.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                      help="start once every played topic (and /clock with --clock) has N matched "
                           "subscriptions (default 0)")
    play.add_argument("--delay", type=non_negative_float, default=0.0, metavar="S",
                      help="wait S seconds before playing (default 0)")
    play.add_argument("--qos-depth", type=_depth, default=100,
                      help="keep-last depth of the publishers (default 100: 1 s at 100 Hz)")
    play.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: inherited)")
    play.add_argument("--network", action="store_true", help="discover peers beyond localhost")
    add_foxglove_options(play)
    play.set_defaults(handler=cmd_bag_play)

