"""Choose the driver backend for a protocol name (ROS-free)."""

from __future__ import annotations

from rads_model.scene import Scene


def make_backend(scene: Scene, protocol: str, port: str, baud: int, timeout_s: float, retries: int,
                 accept_mismatch: bool = False):
    """The backend for ``protocol``; ``accept_mismatch`` (DYNAMIXEL only) runs servos whose settings
    do not fit the scene, with a warning in ``bringup_notes``, instead of refusing them."""
    if protocol == "dynamixel":
        from .dynamixel_backend import DynamixelBackend
        from .dynamixel_bus import DynamixelBus

        return DynamixelBackend(scene, DynamixelBus(port, baud, timeout_s, retries), accept_mismatch)
    if protocol == "firmware":
        from .firmware import FirmwareBackend

        return FirmwareBackend(scene, port, baud)
    raise ValueError(f"protocol: unknown servo protocol {protocol!r} (dynamixel, firmware)")
