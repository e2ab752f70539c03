"""An idle node run by ``ros_support.run``, for the main loop's signal tests.

``python tests/idle_node.py [--no-rclpy-signals] [--finalizers]``:
``--no-rclpy-signals`` uninstalls rclpy's own signal handlers (nothing wakes the executor on
Ctrl-C); ``--finalizers`` keeps the main thread in a Python finalizer most of the time (a
KeyboardInterrupt raised there is only printed).
"""

from __future__ import annotations

import sys
import time

import rclpy.signals
from rclpy.node import Node

from rads_model.ros_support import run


class Finalized:
    def __del__(self):
        end = time.monotonic() + 0.005
        while time.monotonic() < end:  # Python bytecode: where a pending signal's handler runs
            pass


class IdleNode(Node):
    def __init__(self):
        super().__init__("idle")
        if "--no-rclpy-signals" in sys.argv:
            rclpy.signals.uninstall_signal_handlers()
        if "--finalizers" in sys.argv:
            self.create_timer(0.001, self.drop_a_finalized)
        self.get_logger().info("idle node spinning")

    @staticmethod
    def drop_a_finalized() -> None:
        Finalized()  # freed at once: its finalizer runs here, in the main thread

    def close(self, logger) -> None:
        logger.info("idle node closed")


if __name__ == "__main__":
    sys.exit(run(IdleNode, [a for a in sys.argv if not a.startswith("--")]))
