"""The ``rads`` commands that look at a running stack: topic list|echo|hz, node list, param get|set."""

from __future__ import annotations

import argparse
import json
import sys
import time

from .cli_common import positive_float

#: Node names of a few processes took up to 3 s to arrive on a loaded 2-core machine (up to 1.25 s idle).
DISCOVERY_S = 3.0


def _graph_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID (default: inherited)")
    parser.add_argument("--network", action="store_true", help="discover peers beyond localhost")


def _session(args, name: str | None = None):
    from .topic_tools import ros_session, stop_on_signals

    stop_on_signals()
    return ros_session(args.domain_id, args.network, name)


def _fail(message: str) -> int:
    print(f"rads: error: {message}", file=sys.stderr)
    return 1


#: Say that nothing publishes the topic yet after this long (the command goes on waiting).
NOTICE_S = 3.0


def _topic_type(session, topic: str, timeout_s: float | None) -> str:
    """The topic's type once discovered; a note on stderr if that takes a while (as ros2 topic does)."""
    from .topic_tools import wait_for_topic

    return wait_for_topic(session, topic, timeout_s, notice_after_s=NOTICE_S, notice=lambda: print(
        f"waiting for a publisher of {topic} ...", file=sys.stderr, flush=True))


def cmd_topic_list(args) -> int:
    with _session(args) as session:
        from .topic_tools import topic_types

        topics = topic_types(session, args.spin_time)
    for topic, types in sorted(topics.items()):
        print(f"{topic} [{', '.join(types)}]" if args.show_types else topic)
    return 0


def _print_message(message, args) -> None:
    from .topic_tools import message_to_dict

    data = message_to_dict(message, finite_only=args.json, arrays=not args.no_arr)
    if args.json:
        print(json.dumps(data), flush=True)
    else:
        import yaml

        print(yaml.safe_dump(data, sort_keys=False, default_flow_style=None).rstrip("\n") + "\n---", flush=True)


def cmd_topic_echo(args) -> int:
    from .topic_tools import ToolError, message_class, matching_qos

    with _session(args) as session:
        try:
            msgtype = args.type or _topic_type(session, args.topic, args.timeout)
            cls = message_class(msgtype)
        except (ToolError, ValueError, ImportError, AttributeError) as error:
            return _fail(f"{args.topic}: {error}")
        received = []
        session.node.create_subscription(cls, args.topic, received.append, matching_qos(session.node, args.topic))
        end = None if args.timeout is None else time.monotonic() + args.timeout
        printed = 0
        try:
            while True:
                session.spin_until(lambda: bool(received), 0.2)
                while received:
                    _print_message(received.pop(0), args)
                    printed += 1
                    if args.once:
                        return 0
                if end is not None and time.monotonic() >= end:
                    return 0 if printed else _fail(f"{args.topic}: no message within {args.timeout:g} s")
        except KeyboardInterrupt:
            return 0


def cmd_topic_hz(args) -> int:
    from .topic_tools import RateWindow, ToolError, message_class, matching_qos

    with _session(args) as session:
        try:
            msgtype = _topic_type(session, args.topic, args.timeout)
        except ToolError as error:
            return _fail(str(error))
        window = RateWindow(args.window)
        session.node.create_subscription(message_class(msgtype), args.topic,
                                         lambda _raw: window.add(time.monotonic()),
                                         matching_qos(session.node, args.topic, depth=1000), raw=True)
        end = None if args.duration is None else time.monotonic() + args.duration
        next_report = time.monotonic() + 1.0
        try:
            while end is None or time.monotonic() < end:
                session.spin_for(max(0.0, min(next_report, end or next_report) - time.monotonic()))
                if time.monotonic() >= next_report:
                    next_report += 1.0
                    print(window.line() or f"{args.topic}: {window.total} messages so far", flush=True)
        except KeyboardInterrupt:
            pass
    if window.total < 2:
        return _fail(f"{args.topic}: {window.total} messages received, no rate")
    print(f"{args.topic}: {window.total} messages; {window.line()}", flush=True)
    return 0


def cmd_node_list(args) -> int:
    from .topic_tools import node_names

    with _session(args) as session:
        names = node_names(session, args.spin_time, hidden=args.all)
    for name in names:
        print(name)
    return 0


def cmd_param_get(args) -> int:
    from .topic_tools import ToolError, get_parameter

    with _session(args) as session:
        try:
            value, _type = get_parameter(session, args.node, args.name, args.timeout)
        except ToolError as error:
            return _fail(str(error))
    print(json.dumps({args.name: value}))
    return 0


def cmd_param_set(args) -> int:
    from .topic_tools import ToolError, qualified, set_parameter

    with _session(args) as session:
        try:
            value = set_parameter(session, args.node, args.name, args.value, args.timeout)
        except ToolError as error:
            return _fail(str(error))
    print(f"set {args.name} = {json.dumps(value)} on {qualified(args.node)}")
    return 0


def add_topic_commands(commands) -> None:
    """``rads topic``, ``rads node`` and ``rads param``."""
    topic = commands.add_parser("topic", help="list, echo and time the topics of a running stack",
                                description="Topics of a running stack over DDS (what ros2 topic does).")
    topic_commands = topic.add_subparsers(dest="topic_command", metavar="ACTION", required=True)
    listing = topic_commands.add_parser("list", help="topics the graph shows",
                                        description="List the topics discovered on the domain.")
    listing.add_argument("-t", "--show-types", action="store_true", help="also print each topic's type")
    listing.add_argument("--spin-time", type=positive_float, default=DISCOVERY_S,
                         help=f"seconds of discovery before listing, longer while the graph still changes "
                            f"(default {DISCOVERY_S:g})")
    _graph_options(listing)
    listing.set_defaults(handler=cmd_topic_list)

    echo = topic_commands.add_parser("echo", help="print the messages of a topic",
                                     description="Print a topic's messages as YAML documents (--- between "
                                                 "them) or as one JSON object a line (NaN/inf as null).")
    echo.add_argument("topic", help="topic name, e.g. /rads/servo/state")
    echo.add_argument("--once", action="store_true", help="print one message and exit")
    echo.add_argument("--json", action="store_true", help="one JSON object a line")
    echo.add_argument("--no-arr", action="store_true", help="print sequences as their length only")
    echo.add_argument("--type", help="message type (default: discovered), e.g. sensor_msgs/msg/JointState")
    echo.add_argument("--timeout", type=positive_float,
                      help="give up after S seconds (exit 1 if nothing arrived; default: wait)")
    _graph_options(echo)
    echo.set_defaults(handler=cmd_topic_echo)

    hz = topic_commands.add_parser("hz", help="measure a topic's message rate",
                                   description="Print a topic's receive rate every second (mean over the "
                                               "window, min/max/std dev of the gaps) until Ctrl-C or --duration.")
    hz.add_argument("topic", help="topic name")
    hz.add_argument("--window", type=int, default=1000, help="messages the statistics cover (default 1000)")
    hz.add_argument("--duration", type=positive_float, help="stop after S seconds and print the last line")
    hz.add_argument("--timeout", type=positive_float, default=30.0,
                    help="seconds to wait for a publisher (default 30)")
    _graph_options(hz)
    hz.set_defaults(handler=cmd_topic_hz)

    node = commands.add_parser("node", help="list the nodes of a running stack",
                               description="Nodes of a running stack over DDS.")
    node_commands = node.add_subparsers(dest="node_command", metavar="ACTION", required=True)
    nodes = node_commands.add_parser("list", help="nodes the graph shows",
                                     description="List the nodes discovered on the domain (fully qualified).")
    nodes.add_argument("-a", "--all", action="store_true", help="also hidden nodes (names starting with _)")
    nodes.add_argument("--spin-time", type=positive_float, default=DISCOVERY_S,
                       help=f"seconds of discovery before listing, longer while the graph still changes "
                            f"(default {DISCOVERY_S:g})")
    _graph_options(nodes)
    nodes.set_defaults(handler=cmd_node_list)

    param = commands.add_parser("param", help="get and set a running node's parameters",
                                description="Parameters of a running node, through its parameter services.")
    param_commands = param.add_subparsers(dest="param_command", metavar="ACTION", required=True)
    get = param_commands.add_parser("get", help="print a parameter's value as JSON",
                                    description="Print one parameter of a running node as a JSON object.")
    get.add_argument("node", help="node name, e.g. /rads_sequencer")
    get.add_argument("name", help="parameter name")
    get.add_argument("--timeout", type=positive_float, default=10.0, help="seconds to wait (default 10)")
    _graph_options(get)
    get.set_defaults(handler=cmd_param_get)
    put = param_commands.add_parser("set", help="change a parameter of a running node",
                                    description="Set one parameter of a running node.  VALUE is read as YAML "
                                                "(1.5, true, [0, 2, 1], text); an integer for a double parameter "
                                                "is sent as a double.  Exit 1 with the node's reason if it refuses.")
    put.add_argument("node", help="node name, e.g. /rads_sequencer")
    put.add_argument("name", help="parameter name")
    put.add_argument("value", help="new value (YAML)")
    put.add_argument("--timeout", type=positive_float, default=10.0, help="seconds to wait (default 10)")
    _graph_options(put)
    put.set_defaults(handler=cmd_param_set)
