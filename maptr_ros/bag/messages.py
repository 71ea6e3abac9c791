"""Build and read the bag tools' messages as rosbags objects (no rclpy needed).

Message types are the ROS 2 Jazzy ones; large byte fields are numpy arrays (never Python lists).
"""

from __future__ import annotations

import numpy as np

from maptr_ros.elements import MapElement
from maptr_ros.geometry import transform_to_translation_quat_xyzw

from .typestore import ELEMENT, ELEMENT_ARRAY, typestore

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
HEADER = "std_msgs/msg/Header"


def _t(name: str):
    return typestore().types[name]


def stamp_msg(ns: int):
    """builtin_interfaces/Time from integer nanoseconds."""
    return _t("builtin_interfaces/msg/Time")(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)


def stamp_ns(header) -> int:
    """Integer nanoseconds of a message header's stamp."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def header(ns: int, frame_id: str):
    return _t(HEADER)(stamp=stamp_msg(ns), frame_id=frame_id)


def compressed_image(ns: int, frame_id: str, data: bytes, fmt: str = "jpeg"):
    """sensor_msgs/CompressedImage holding encoded bytes (JPEG/PNG) as they are."""
    return _t(COMPRESSED_IMAGE)(
        header=header(ns, frame_id), format=fmt, data=np.frombuffer(data, dtype=np.uint8)
    )


def camera_info(ns: int, frame_id: str, intrinsics: np.ndarray, width: int, height: int):
    """Pinhole camera_info: plumb_bob with zero distortion, R = I, P = [K | 0]."""
    k = np.asarray(intrinsics, dtype=np.float64).reshape(3, 3)
    p = np.zeros((3, 4))
    p[:, :3] = k
    roi = _t("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return _t(CAMERA_INFO)(
        header=header(ns, frame_id),
        height=int(height),
        width=int(width),
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k.reshape(9).copy(),
        r=np.eye(3).reshape(9),
        p=p.reshape(12),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def intrinsics_of(info) -> np.ndarray:
    """K (3,3) of a camera_info message."""
    return np.asarray(info.k, dtype=np.float64).reshape(3, 3)


def transform_stamped(ns: int, parent: str, child: str, matrix: np.ndarray):
    """geometry_msgs/TransformStamped carrying ``T_parent_child`` (4x4)."""
    t, q = transform_to_translation_quat_xyzw(matrix)
    vec = _t("geometry_msgs/msg/Vector3")(x=float(t[0]), y=float(t[1]), z=float(t[2]))
    rot = _t("geometry_msgs/msg/Quaternion")(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
    return _t("geometry_msgs/msg/TransformStamped")(
        header=header(ns, parent),
        child_frame_id=child,
        transform=_t("geometry_msgs/msg/Transform")(translation=vec, rotation=rot),
    )


def tf_message(transforms: list):
    return _t(TF_MESSAGE)(transforms=list(transforms))


def element_array(
    ns: int,
    frame_id: str,
    elements: list[MapElement],
    class_names,
    model_name: str = "ground_truth",
    score_threshold: float = 0.0,
):
    """maptr_msgs/MapElementArray of ``elements`` (points (P, 3) in ``frame_id``)."""
    point_t, element_t = _t("geometry_msgs/msg/Point"), _t(ELEMENT)
    out = []
    for e in elements:
        p = np.asarray(e.points, dtype=np.float64)
        out.append(
            element_t(
                class_id=int(e.class_id),
                class_name=e.class_name,
                score=float(e.score),
                points=[point_t(x=float(a), y=float(b), z=float(c)) for a, b, c in p[:, :3]],
                closed=bool(e.closed),
                directed=bool(e.directed),
                instance_id=int(e.instance_id),
                track_hits=int(e.hits),
                track_age=int(e.age),
            )
        )
    return _t(ELEMENT_ARRAY)(
        header=header(ns, frame_id),
        model_name=model_name,
        class_names=list(class_names),
        score_threshold=float(score_threshold),
        elements=out,
        observed_area=_t("geometry_msgs/msg/Polygon")(points=[]),  # unknown (ground truth)
    )


def elements_of(msg) -> list[MapElement]:
    """The elements of a MapElementArray (rosbags or rclpy object), points (P, 3) in its frame."""
    out = []
    for e in msg.elements:
        pts = np.array([(p.x, p.y, p.z) for p in e.points], dtype=np.float64).reshape(-1, 3)
        out.append(
            MapElement(
                int(e.class_id),
                str(e.class_name),
                float(e.score),
                pts,
                bool(e.closed),
                bool(e.directed),
                int(e.instance_id),
                int(getattr(e, "track_hits", 0)),
                int(getattr(e, "track_age", 0)),
            )
        )
    return out


def cdr_header_stamp_ns(data: bytes) -> int:
    """Stamp (ns) of a CDR message whose first field is a ``std_msgs/Header``, without decoding it."""
    import struct

    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nanosec
