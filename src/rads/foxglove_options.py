"""``--foxglove [--foxglove-port PORT]``: the options of ``rads launch`` and ``rads bag play`` that serve
the run to Foxglove (``rads.foxglove_bridge``)."""

from __future__ import annotations

import argparse

DEFAULT_PORT = 8765  # foxglove_bridge's


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must lie in 0..65535, got {text!r}")
    return value


def add_foxglove_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--foxglove", action="store_true",
                        help="serve the topics on the Foxglove WebSocket protocol on localhost (open "
                             f"ws://localhost:{DEFAULT_PORT} in Foxglove; layout: tools/foxglove_layout.json)")
    parser.add_argument("--foxglove-port", type=_port, metavar="PORT",
                        help=f"its port (default {DEFAULT_PORT}; 0: any free port; implies --foxglove)")


def foxglove_port(args: argparse.Namespace) -> int | None:
    """The port to serve Foxglove on, or None without ``--foxglove``/``--foxglove-port``."""
    if args.foxglove_port is not None:
        return args.foxglove_port
    return DEFAULT_PORT if args.foxglove else None
