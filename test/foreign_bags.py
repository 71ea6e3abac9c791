"""The frames of one of our bags rewritten the way other nuScenes converters write them, with the
libraries those converters use (nothing assembled by hand):

* :func:`write_foxglove_mcap`: foxglove/nuscenes2mcap today (Foxglove SDK): protobuf
  ``foxglove.CompressedImage`` on ``/cam_front/image_rect_compressed`` (``RawImage`` on
  ``/cam_front/image_rect`` with ``raw``), ``foxglove.CameraCalibration`` (K, R = I, P = [K | 0],
  no D) on ``/cam_front/camera_info``, one ``foxglove.FrameTransform`` per ``/tf`` message
  (``map -> base_link`` at each ego pose, the sensor mounts again at each one), lower-case frames;
* :func:`write_schemaless_protobuf_mcap`: the same protobuf messages (foxglove-schemas-protobuf)
  with empty schema records (mcap writer);
* :func:`write_rosbag1`: nuscenes2bag (ROS 1 ``.bag``, rosbags' ROS 1 writer):
  ``/CAM_FRONT/image_rect_compressed``, ``/CAM_FRONT/camera_info``, every transform on ``/tf``,
  upper-case sensor frames; or clynamen/nuscenes2bag's ``cam_front/raw`` images without
  camera_info and ``tf/tfMessage``;
* :func:`write_ros1_mcap`: an MCAP file of ``ros1msg`` schemas (mcap-ros1-support's writer with
  genpy classes, as the first foxglove/nuscenes2mcap wrote), layout of nuscenes2bag.

:func:`raw_copy`: our own bag with decoded ``sensor_msgs/Image`` instead of JPEGs (the reference
for the raw-image flavour).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.io import BagReader, BagWriter


def _frames(src):
    """(static transforms, [(log time, topic, type, decoded message)]) of our bag, GT left out."""
    static, items = [], []
    for m in BagReader(src).messages():
        if m.topic == T.GT:
            continue
        msg = m.decode()
        if m.topic == T.TF_STATIC:
            static += list(msg.transforms)
        else:
            items.append((m.log_time, m.topic, m.msgtype, msg))
    return static, items


def _cam(topic: str) -> str:
    return topic.strip("/").split("/")[0]


def _bgr(img_msg) -> np.ndarray:
    return cv2.imdecode(np.asarray(img_msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)


def _transforms(static, msg, stamp_ns):
    """The message's transforms followed by the static mounts stamped ``stamp_ns``."""
    return [(ts, M.stamp_ns(ts.header)) for ts in msg.transforms] + [(ts, stamp_ns) for ts in static]


def raw_copy(src, out) -> None:
    """Our bag ``src`` with every CompressedImage decoded into a bgr8 ``sensor_msgs/Image``."""
    with BagWriter(out) as w:
        for m in BagReader(src).messages():
            if m.msgtype != M.COMPRESSED_IMAGE:
                w.write_raw(m.topic, m.msgtype, m.log_time, m.data)
                continue
            msg = m.decode()
            bgr = _bgr(msg)
            img = M.typestore().types[M.IMAGE](
                header=msg.header,
                height=bgr.shape[0],
                width=bgr.shape[1],
                encoding="bgr8",
                is_bigendian=0,
                step=bgr.shape[1] * 3,
                data=bgr.reshape(-1),
            )
            w.write(T.image_topic(_cam(m.topic), compressed=False), M.IMAGE, m.log_time, img)


# ------------------------------------------------------------------------------------ protobuf
def _fox_messages(src, raw: bool, pb):
    """(log time, topic, message) of the Foxglove layout; ``pb``: the module namespace holding
    CompressedImage, RawImage, CameraCalibration, FrameTransform, Timestamp, Vector3, Quaternion
    (the SDK's ``foxglove.messages`` or foxglove-schemas-protobuf classes)."""
    static, items = _frames(src)
    out = []
    for log_time, topic, msgtype, msg in items:
        if msgtype == M.TF_MESSAGE:
            stamp = M.stamp_ns(msg.transforms[0].header)
            for ts, ns in _transforms(static, msg, stamp):
                t, r = ts.transform.translation, ts.transform.rotation
                ft = pb.FrameTransform(
                    timestamp=pb.timestamp(ns),
                    parent_frame_id=ts.header.frame_id,
                    child_frame_id=ts.child_frame_id,
                    translation=pb.Vector3(x=t.x, y=t.y, z=t.z),
                    rotation=pb.Quaternion(x=r.x, y=r.y, z=r.z, w=r.w),
                )
                out.append((log_time, T.TF, ft))
            continue
        cam, stamp = _cam(topic), pb.timestamp(M.stamp_ns(msg.header))
        if msgtype == M.CAMERA_INFO:
            cal = pb.CameraCalibration(
                timestamp=stamp,
                frame_id=msg.header.frame_id,
                width=int(msg.width),
                height=int(msg.height),
                K=[float(v) for v in msg.k],
                R=[float(v) for v in np.eye(3).ravel()],
                P=[float(v) for v in msg.p],
            )
            out.append((log_time, f"/{cam}/camera_info", cal))
        elif msgtype == M.COMPRESSED_IMAGE and raw:
            bgr = _bgr(msg)
            h, w = bgr.shape[:2]
            img = pb.RawImage(
                timestamp=stamp,
                frame_id=msg.header.frame_id,
                width=w,
                height=h,
                encoding="bgr8",
                step=w * 3,
                data=bgr.tobytes(),
            )
            out.append((log_time, f"/{cam}/image_rect", img))
        elif msgtype == M.COMPRESSED_IMAGE:
            img = pb.CompressedImage(
                timestamp=stamp, frame_id=msg.header.frame_id, data=bytes(msg.data), format=msg.format
            )
            out.append((log_time, f"/{cam}/image_rect_compressed", img))
    return out


class _SdkTypes:
    """The Foxglove SDK's message classes."""

    def __init__(self):
        import foxglove.messages as fm

        for name in (
            "CompressedImage",
            "RawImage",
            "CameraCalibration",
            "FrameTransform",
            "Vector3",
            "Quaternion",
        ):
            setattr(self, name, getattr(fm, name))
        self._ts = fm.Timestamp

    def timestamp(self, ns: int):
        return self._ts(ns // 1_000_000_000, ns % 1_000_000_000)


class _ProtobufTypes:
    """foxglove-schemas-protobuf's generated classes."""

    def __init__(self):
        from foxglove_schemas_protobuf import (
            CameraCalibration_pb2,
            CompressedImage_pb2,
            FrameTransform_pb2,
            Quaternion_pb2,
            RawImage_pb2,
            Vector3_pb2,
        )

        self.CompressedImage = CompressedImage_pb2.CompressedImage
        self.RawImage = RawImage_pb2.RawImage
        self.CameraCalibration = CameraCalibration_pb2.CameraCalibration
        self.FrameTransform = FrameTransform_pb2.FrameTransform
        self.Vector3 = Vector3_pb2.Vector3
        self.Quaternion = Quaternion_pb2.Quaternion

    @staticmethod
    def timestamp(ns: int):
        from google.protobuf.timestamp_pb2 import Timestamp

        return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def write_foxglove_mcap(src, path, raw: bool = False, drop_topics=()) -> Path:
    """Our bag ``src`` as foxglove/nuscenes2mcap writes it (the Foxglove SDK); topics in
    ``drop_topics`` are left out (bad-file tests)."""
    import foxglove
    import foxglove.channels

    path = Path(path)
    ctx = foxglove.Context()
    writer = foxglove.open_mcap(str(path), context=ctx)
    channels = {}
    for log_time, topic, msg in _fox_messages(src, raw, _SdkTypes()):
        if topic in drop_topics:
            continue
        if topic not in channels:
            kind = getattr(foxglove.channels, type(msg).__name__ + "Channel")  # CompressedImageChannel...
            channels[topic] = kind(topic, context=ctx)
        channels[topic].log(msg, log_time=log_time)
    writer.close()
    return path


def write_schemaless_protobuf_mcap(src, path, schema_names: dict | None = None) -> Path:
    """The Foxglove layout with foxglove-schemas-protobuf messages and empty schema records;
    ``schema_names``: {topic: schema name} to write instead of the message's own (unknown
    schemas)."""
    from mcap.writer import Writer

    path = Path(path)
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        schemas, channels = {}, {}
        for log_time, topic, msg in _fox_messages(src, False, _ProtobufTypes()):
            name = (schema_names or {}).get(topic, msg.DESCRIPTOR.full_name)
            if name not in schemas:
                schemas[name] = w.register_schema(name=name, encoding="protobuf", data=b"")
            if topic not in channels:
                channels[topic] = w.register_channel(topic, "protobuf", schemas[name])
            w.add_message(channels[topic], log_time, msg.SerializeToString(), log_time)
        w.finish()
    return path


# ---------------------------------------------------------------------------------------- ROS 1
def _ros1_frame(frame: str) -> str:
    """nuscenes2bag's frame names: the sensors upper case (``CAM_FRONT``), the rest as they are."""
    return frame if frame in ("map", "odom", "base_link") else frame.upper()


def _ros1_messages(src, store):
    """(log time, topic, ROS 1 type, message) of the nuscenes2bag layout, built in ``store``."""
    t = store.types
    static, items = _frames(src)

    def header(ns, frame):
        return t["std_msgs/msg/Header"](seq=0, stamp=M.stamp_msg(ns), frame_id=_ros1_frame(frame))

    out = []
    for log_time, topic, msgtype, msg in items:
        cam = _cam(topic).upper()
        if msgtype == M.TF_MESSAGE:
            stamp = M.stamp_ns(msg.transforms[0].header)
            tfs = []
            for ts, ns in _transforms(static, msg, stamp):
                a, r = ts.transform.translation, ts.transform.rotation
                tr = t["geometry_msgs/msg/Transform"](
                    translation=t["geometry_msgs/msg/Vector3"](x=a.x, y=a.y, z=a.z),
                    rotation=t["geometry_msgs/msg/Quaternion"](x=r.x, y=r.y, z=r.z, w=r.w),
                )
                tfs.append(
                    t["geometry_msgs/msg/TransformStamped"](
                        header=header(ns, ts.header.frame_id),
                        child_frame_id=_ros1_frame(ts.child_frame_id),
                        transform=tr,
                    )
                )
            out.append((log_time, T.TF, M.TF_MESSAGE, t[M.TF_MESSAGE](transforms=tfs)))
        elif msgtype == M.CAMERA_INFO:
            roi = t["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            )
            info = t[M.CAMERA_INFO](
                header=header(M.stamp_ns(msg.header), msg.header.frame_id),
                height=msg.height,
                width=msg.width,
                distortion_model="plumb_bob",
                D=np.zeros(5),
                K=np.asarray(msg.k),
                R=np.eye(3).ravel(),
                P=np.asarray(msg.p),
                binning_x=0,
                binning_y=0,
                roi=roi,
            )
            out.append((log_time, f"/{cam}/camera_info", M.CAMERA_INFO, info))
        elif msgtype == M.COMPRESSED_IMAGE:
            img = t[M.COMPRESSED_IMAGE](
                header=header(M.stamp_ns(msg.header), msg.header.frame_id), format=msg.format, data=msg.data
            )
            out.append((log_time, f"/{cam}/image_rect_compressed", M.COMPRESSED_IMAGE, img))
    return out


def _clynamen_messages(src, store):
    """(log time, topic, ROS 1 type, message) of clynamen/nuscenes2bag's layout: relative topics
    ``cam_front/raw`` (bgr8 ``sensor_msgs/Image``), no camera_info, ``tf/tfMessage`` on ``/tf``
    with ``map -> odom`` (identity), ``odom -> base_link`` and the mounts, lower-case frames."""
    t = store.types
    out = []
    for log_time, topic, msgtype, msg in _ros1_messages(src, store):
        if msgtype == M.TF_MESSAGE:
            for ts in msg.transforms:
                ts.header.frame_id, ts.child_frame_id = ts.header.frame_id.lower(), ts.child_frame_id.lower()
            out.append((log_time, T.TF, "tf/msg/tfMessage", t["tf/msg/tfMessage"](transforms=msg.transforms)))
        elif msgtype == M.COMPRESSED_IMAGE:
            bgr = _bgr(msg)
            img = t[M.IMAGE](
                header=t["std_msgs/msg/Header"](
                    seq=0, stamp=msg.header.stamp, frame_id=msg.header.frame_id.lower()
                ),
                height=bgr.shape[0],
                width=bgr.shape[1],
                encoding="bgr8",
                is_bigendian=0,
                step=bgr.shape[1] * 3,
                data=bgr.reshape(-1),
            )
            out.append((log_time, f"{_cam(topic).lower()}/raw", M.IMAGE, img))
    return out


def ros1_store():
    """A Noetic type store with ``tf2_msgs/TFMessage`` (Noetic's list lacks it)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    for name in (M.TF_MESSAGE, "tf/msg/tfMessage"):
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms\n", name))
    return store


def write_rosbag1(src, path, clynamen: bool = False) -> Path:
    """Our bag ``src`` as nuscenes2bag writes it: a ROS 1 ``.bag`` (rosbags' ROS 1 writer), in the
    layout of foxglove's nuscenes2bag or, ``clynamen``, of clynamen/nuscenes2bag."""
    from rosbags.rosbag1 import Writer

    path = Path(path)
    store = ros1_store()
    with Writer(path) as w:
        conns = {}
        for log_time, topic, msgtype, msg in (_clynamen_messages if clynamen else _ros1_messages)(src, store):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], log_time, store.serialize_ros1(msg, msgtype))
    return path


def write_ros1_mcap(src, path) -> Path:
    """The nuscenes2bag layout in an MCAP file of ``ros1msg`` schemas (mcap-ros1-support's writer,
    genpy message classes generated from the ROS 1 definitions)."""
    from mcap_ros1._vendor.genpy.dynamic import generate_dynamic
    from mcap_ros1.writer import Writer

    path = Path(path)
    store = ros1_store()
    classes = {}
    with path.open("wb") as f:
        w = Writer(f)
        for log_time, topic, msgtype, msg in _ros1_messages(src, store):
            short = msgtype.replace("/msg/", "/")
            if short not in classes:
                text = store.generate_msgdef(msgtype, ros_version=1)[0]
                classes[short] = generate_dynamic(short, text)[short]
            genpy_msg = classes[short]()
            genpy_msg.deserialize(bytes(store.serialize_ros1(msg, msgtype)))
            w.write_message(topic, genpy_msg, log_time=log_time, publish_time=log_time)
        w.finish()
    return path
