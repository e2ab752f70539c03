"""``rads record`` options for long recordings: split files, chunk compression, /clock time; and the
``BAG --topics A B`` / ``--topics A B BAG`` argument order shared with ``rads bag play``."""

from __future__ import annotations

import argparse
import math

from .cli_common import UsageError, positive_int


def _bytes(text: str) -> int:
    return positive_int(text, "bytes")


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and 0 < value < 1e9):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def add_split_options(parser: argparse.ArgumentParser) -> None:
    """The recorder's file options (``rads record``, and ``rads launch --record``)."""
    parser.add_argument("--max-bag-size", type=_bytes, metavar="BYTES",
                        help="start a new numbered file (<bag>_0.mcap, <bag>_1.mcap, ...) before one reaches BYTES")
    parser.add_argument("--max-bag-duration", type=_seconds, metavar="S",
                        help="start a new numbered file before one spans S seconds")
    parser.add_argument("--compression", choices=["zstd"], help="compress the MCAP chunks (zstd)")


def add_record_options(record: argparse.ArgumentParser) -> None:
    add_split_options(record)
    record.add_argument("--use-sim-time", action="store_true",
                        help="receive times from /clock (a bag played with rads bag play --clock)")


def record_parameters(args) -> dict:
    """The recorder node's parameters for the options above (only those given)."""
    parameters = {}
    if args.max_bag_size:
        parameters["max_bag_size"] = args.max_bag_size
    if args.max_bag_duration:
        parameters["max_bag_duration_s"] = args.max_bag_duration
    if args.compression:
        parameters["compression"] = args.compression
    if args.use_sim_time:
        parameters["use_sim_time"] = True
    return parameters


def bag_and_topics(args) -> None:
    """``BAG --topics A B`` or ``--topics A B BAG``: a missing positional bag is the last --topics value."""
    if args.bag is None:
        if not args.topics or len(args.topics) < 2:
            raise UsageError("the bag directory is missing (BAG --topics A B, or --topics A B BAG)")
        args.bag = args.topics.pop()
