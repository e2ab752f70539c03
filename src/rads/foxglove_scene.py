"""3D scene entities for Foxglove built from the stack's messages (ROS-free: CDR decoded with rosbags).

Foxglove's 3D panel draws ``sensor_msgs/PointCloud2`` but not ``geometry_msgs/PointStamped``, so
the ball becomes a sphere of the scene's radius: ``ball_model`` (the model's truth,
``/rads/model/ball``) and ``ball_tracked`` (the tracker's ``/rads/ball/position``, gone 0.5 s after
its last position, as a lost ball should be).  The surface cloud, when the lattice shape is known
and the cloud holds one point per cell in row-major order (as the model node publishes it), also
becomes a triangle mesh ``surface`` coloured by height.  Every entity keeps the message's frame
(``rads_lattice``), positions in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from foxglove.messages import (Color, Duration, Point3, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
                               Timestamp, TriangleListPrimitive, Vector3)

from .bagfile import TYPESTORE

SCENE_TOPIC = "/rads/foxglove/scene"
MODEL_BALL_TOPIC = "/rads/model/ball"
TRACKED_BALL_TOPIC = "/rads/ball/position"
SURFACE_TOPIC = "/rads/model/surface"
#: The topics the scene is built from, with their types.
SOURCES = {MODEL_BALL_TOPIC: "geometry_msgs/msg/PointStamped",
           TRACKED_BALL_TOPIC: "geometry_msgs/msg/PointStamped",
           SURFACE_TOPIC: "sensor_msgs/msg/PointCloud2"}
TRACKED_LIFETIME_NS = 500_000_000
#: Surface colours at the lowest and highest cell of each mesh (RGBA, 0..1).
LOW_RGBA = np.array([0.15, 0.25, 0.85, 1.0])
HIGH_RGBA = np.array([0.95, 0.35, 0.1, 1.0])
MODEL_BALL_RGBA = (1.0, 0.55, 0.0, 0.6)
TRACKED_BALL_RGBA = (0.1, 0.85, 0.2, 0.9)
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


@dataclass(frozen=True)
class SceneStyle:
    ball_radius_m: float = 0.03
    lattice_shape: tuple[int, int] | None = None  # (rows, cols): the surface cloud as a mesh

    @classmethod
    def for_scene(cls, scene) -> "SceneStyle":
        """The ball's radius and the lattice shape of a ``rads_model.scene.Scene`` (None: the defaults)."""
        if scene is None:
            return cls()
        radius = scene.ball.radius_m if scene.ball is not None else cls.ball_radius_m
        return cls(ball_radius_m=radius, lattice_shape=(scene.lattice.rows, scene.lattice.cols))


def _timestamp(stamp) -> Timestamp:
    return Timestamp(sec=int(stamp.sec), nsec=int(stamp.nanosec))


def _color(rgba) -> Color:
    r, g, b, a = (float(v) for v in rgba)
    return Color(r=r, g=g, b=b, a=a)


def ball_update(message, entity_id: str, radius_m: float, rgba, lifetime_ns: int = 0) -> SceneUpdate:
    """A sphere at a PointStamped (the ball's centre)."""
    centre = Vector3(x=float(message.point.x), y=float(message.point.y), z=float(message.point.z))
    diameter = 2.0 * radius_m
    sphere = SpherePrimitive(pose=Pose(position=centre, orientation=_IDENTITY),
                             size=Vector3(x=diameter, y=diameter, z=diameter), color=_color(rgba))
    lifetime = Duration(sec=lifetime_ns // 1_000_000_000, nsec=lifetime_ns % 1_000_000_000) if lifetime_ns else None
    return SceneUpdate(entities=[SceneEntity(timestamp=_timestamp(message.header.stamp),
                                             frame_id=message.header.frame_id, id=entity_id, lifetime=lifetime,
                                             spheres=[sphere])])


def grid_triangles(rows: int, cols: int) -> np.ndarray:
    """Vertex indices (row-major grid) of two triangles per grid square, shape (2 (rows-1)(cols-1), 3)."""
    corner = (np.arange(rows - 1)[:, None] * cols + np.arange(cols - 1)[None, :]).reshape(-1)
    first = np.stack([corner, corner + 1, corner + cols + 1], axis=-1)
    second = np.stack([corner, corner + cols + 1, corner + cols], axis=-1)
    return np.concatenate([first, second]).reshape(-1, 3)


def cloud_xyz(message) -> np.ndarray:
    """The x, y, z float32 fields of a PointCloud2 as an (N, 3) float64 array."""
    offsets = {field.name: field.offset for field in message.fields}
    if not {"x", "y", "z"} <= offsets.keys():
        raise ValueError(f"point cloud without x, y, z fields (has {', '.join(offsets)})")
    byteorder = ">" if message.is_bigendian else "<"
    records = np.frombuffer(np.asarray(message.data, dtype=np.uint8).tobytes(), dtype=np.dtype(
        {"names": ["x", "y", "z"], "formats": [byteorder + "f4"] * 3,
         "offsets": [offsets["x"], offsets["y"], offsets["z"]], "itemsize": int(message.point_step)}))
    return np.stack([records["x"], records["y"], records["z"]], axis=-1).astype(np.float64)


def surface_update(message, rows: int, cols: int) -> SceneUpdate | None:
    """The surface cloud as a triangle mesh coloured by height; None if it is not one point per cell."""
    xyz = cloud_xyz(message)
    if len(xyz) != rows * cols or rows < 2 or cols < 2 or not np.isfinite(xyz).all():
        return None
    z = xyz[:, 2]
    span = z.max() - z.min()
    weight = (z - z.min()) / span if span > 0 else np.zeros_like(z)
    rgba = LOW_RGBA + weight[:, None] * (HIGH_RGBA - LOW_RGBA)
    mesh = TriangleListPrimitive(pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=_IDENTITY),
                                 points=[Point3(x=x, y=y, z=zz) for x, y, zz in xyz.tolist()],
                                 colors=[_color(c) for c in rgba],
                                 indices=grid_triangles(rows, cols).reshape(-1).tolist())
    return SceneUpdate(entities=[SceneEntity(timestamp=_timestamp(message.header.stamp),
                                             frame_id=message.header.frame_id, id="surface", triangles=[mesh])])


def scene_update(topic: str, raw: bytes, style: SceneStyle) -> SceneUpdate | None:
    """The scene entities one CDR message of a ``SOURCES`` topic makes, or None."""
    message = TYPESTORE.deserialize_cdr(raw, SOURCES[topic])
    if topic == MODEL_BALL_TOPIC:
        return ball_update(message, "ball_model", style.ball_radius_m, MODEL_BALL_RGBA)
    if topic == TRACKED_BALL_TOPIC:
        return ball_update(message, "ball_tracked", style.ball_radius_m, TRACKED_BALL_RGBA, TRACKED_LIFETIME_NS)
    if style.lattice_shape is None:
        return None
    return surface_update(message, *style.lattice_shape)
