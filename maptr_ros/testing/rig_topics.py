"""The topics of a synthetic camera rig as the publishing test helpers send them: an image and a
camera_info publisher per camera, /tf and /tf_static (transient local), and the messages they carry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from tf2_msgs.msg import TFMessage

from maptr_ros.geometry import transform_to_translation_quat_xyzw

STATIC_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


@dataclass
class RigPublishers:
    """Publishers by camera name (``images``, ``infos``) and of /tf, /tf_static."""

    images: dict
    infos: dict
    tf: object
    tf_static: object


def create_rig_publishers(node, cams, compressed: bool, prefix: str = "/") -> RigPublishers:
    """``<prefix><cam>/image_raw[/compressed]`` (CompressedImage or Image) and
    ``<prefix><cam>/camera_info`` per camera (depth 5; ``prefix=""``: relative to the node's
    namespace), /tf (depth 100) and /tf_static (:data:`STATIC_QOS`)."""
    img_type, suffix = (CompressedImage, "image_raw/compressed") if compressed else (Image, "image_raw")
    return RigPublishers(
        images={c: node.create_publisher(img_type, f"{prefix}{c}/{suffix}", 5) for c in cams},
        infos={c: node.create_publisher(CameraInfo, f"{prefix}{c}/camera_info", 5) for c in cams},
        tf=node.create_publisher(TFMessage, "/tf", 100),
        tf_static=node.create_publisher(TFMessage, "/tf_static", STATIC_QOS),
    )


def transform_msg(parent: str, child: str, matrix, stamp, quat_scale: float = 1.0) -> TransformStamped:
    """``parent -> child`` from a 4x4 transform (the quaternion times ``quat_scale``: 1 keeps it unit)."""
    ts = TransformStamped()
    ts.header.frame_id, ts.child_frame_id, ts.header.stamp = parent, child, stamp
    t, q = transform_to_translation_quat_xyzw(matrix)
    ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = map(float, t)
    r = ts.transform.rotation
    r.x, r.y, r.z, r.w = (float(v) * quat_scale for v in q)
    return ts


def camera_info(
    width: int, height: int, k, p=None, d=(0.0,) * 5, distortion_model: str = "plumb_bob"
) -> CameraInfo:
    """CameraInfo with intrinsics ``k`` (3, 3), R = I, P = [``p`` | 0] (``p`` defaults to ``k``)."""
    k = np.asarray(k, dtype=np.float64)
    p = k if p is None else np.asarray(p, dtype=np.float64)
    return CameraInfo(
        width=width,
        height=height,
        distortion_model=distortion_model,
        k=k.ravel().tolist(),
        d=[float(v) for v in d],
        r=np.eye(3).ravel().tolist(),
        p=np.hstack([p, np.zeros((3, 1))]).ravel().tolist(),
    )
