"""Foxglove protobuf messages (foxglove/nuscenes2mcap, the Foxglove SDK) as the ROS 2 messages the
node consumes, serialised as CDR.

=============================================  ===================================
``foxglove.CompressedImage``                   ``sensor_msgs/msg/CompressedImage``
``foxglove.RawImage``                          ``sensor_msgs/msg/Image``
``foxglove.CameraCalibration``                 ``sensor_msgs/msg/CameraInfo``
``foxglove.FrameTransform`` / ``...Transforms``  ``tf2_msgs/msg/TFMessage``
=============================================  ===================================

The protobuf classes are built from the schema the file carries (a ``FileDescriptorSet``, decoded by
``mcap-protobuf-support``); a file whose schema record is empty gets the schema of the same name from
``foxglove-schemas-protobuf``. Header stamps are the messages' own ``timestamp``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import messages as M
from .typestore import typestore

CONVERTED = {
    "foxglove.CompressedImage": M.COMPRESSED_IMAGE,
    "foxglove.RawImage": M.IMAGE,
    "foxglove.CameraCalibration": M.CAMERA_INFO,
    "foxglove.FrameTransform": M.TF_MESSAGE,
    "foxglove.FrameTransforms": M.TF_MESSAGE,
}
"""Foxglove schema name -> the ROS 2 type its messages become."""


def _ns(ts) -> int:
    return int(ts.seconds) * 1_000_000_000 + int(ts.nanos)


def _image(msg):
    t = typestore().types[M.IMAGE]
    return t(
        header=M.header(_ns(msg.timestamp), msg.frame_id),
        height=int(msg.height),
        width=int(msg.width),
        encoding=msg.encoding,
        is_bigendian=0,
        step=int(msg.step),
        data=np.frombuffer(msg.data, dtype=np.uint8),
    )


def _camera_info(msg):
    """CameraInfo of a CameraCalibration; an empty R is the identity, an empty P is [K | 0], an
    empty distortion model with no D is ``plumb_bob`` with zero distortion (what converters mean)."""
    k = np.asarray(msg.K, dtype=np.float64)
    out = M.camera_info(
        _ns(msg.timestamp), msg.frame_id, k if k.size == 9 else np.zeros(9), msg.width, msg.height
    )
    if len(msg.R):
        out.r = np.asarray(msg.R, dtype=np.float64)
    if len(msg.P):
        out.p = np.asarray(msg.P, dtype=np.float64)
    if len(msg.D) or msg.distortion_model:
        out.d = np.asarray(msg.D, dtype=np.float64)
        out.distortion_model = msg.distortion_model
    return out


def _transform(ft):
    """TransformStamped of a FrameTransform (an unset rotation, all zero, is the identity)."""
    t = typestore().types
    vec = t["geometry_msgs/msg/Vector3"](x=ft.translation.x, y=ft.translation.y, z=ft.translation.z)
    r = ft.rotation
    w = 1.0 if not (r.x or r.y or r.z or r.w) else r.w
    quat = t["geometry_msgs/msg/Quaternion"](x=r.x, y=r.y, z=r.z, w=w)
    return t["geometry_msgs/msg/TransformStamped"](
        header=M.header(_ns(ft.timestamp), ft.parent_frame_id),
        child_frame_id=ft.child_frame_id,
        transform=t["geometry_msgs/msg/Transform"](translation=vec, rotation=quat),
    )


_BUILD = {
    "foxglove.CompressedImage": lambda m: M.compressed_image(_ns(m.timestamp), m.frame_id, m.data, m.format),
    "foxglove.RawImage": _image,
    "foxglove.CameraCalibration": _camera_info,
    "foxglove.FrameTransform": lambda m: M.tf_message([_transform(m)]),
    "foxglove.FrameTransforms": lambda m: M.tf_message([_transform(ft) for ft in m.transforms]),
}


def _packaged_classes() -> dict:
    """foxglove-schemas-protobuf's classes of the converted schemas (a fixed table)."""
    from foxglove_schemas_protobuf import (
        CameraCalibration_pb2,
        CompressedImage_pb2,
        FrameTransform_pb2,
        FrameTransforms_pb2,
        RawImage_pb2,
    )

    return {
        "foxglove.CompressedImage": CompressedImage_pb2.CompressedImage,
        "foxglove.RawImage": RawImage_pb2.RawImage,
        "foxglove.CameraCalibration": CameraCalibration_pb2.CameraCalibration,
        "foxglove.FrameTransform": FrameTransform_pb2.FrameTransform,
        "foxglove.FrameTransforms": FrameTransforms_pb2.FrameTransforms,
    }


def _packaged_schema(schema):
    """``schema`` (one of :data:`CONVERTED`) with the ``FileDescriptorSet`` of foxglove-schemas-protobuf."""
    from mcap.records import Schema
    from mcap_protobuf.schema import build_file_descriptor_set

    fds = build_file_descriptor_set(_packaged_classes()[schema.name])
    return Schema(id=schema.id, name=schema.name, encoding="protobuf", data=fds.SerializeToString())


def converter(schema, message_encoding: str) -> tuple[str, Callable[[bytes], bytes]] | str:
    """(ROS 2 type, payload -> CDR payload) for a protobuf channel, or why it is not read
    (a schema the node does not consume, or an unknown one)."""
    from mcap_protobuf.decoder import DecoderFactory

    if schema.name not in CONVERTED:
        return f"schema {schema.name or '(none)'}: not a type the replay reads"
    if not schema.data:
        schema = _packaged_schema(schema)
    try:
        decode = DecoderFactory().decoder_for(message_encoding, schema)
    except Exception as exc:  # a FileDescriptorSet that does not parse
        return f"unreadable protobuf schema {schema.name} ({type(exc).__name__}: {exc})"
    if decode is None:
        return f"{schema.name} with message encoding '{message_encoding}' (protobuf expected)"
    build, msgtype = _BUILD[schema.name], CONVERTED[schema.name]

    def convert(data: bytes) -> bytes:
        return bytes(typestore().serialize_cdr(build(decode(data)), msgtype))

    return msgtype, convert
