"""ROS 1 messages (``.bag`` files of nuscenes2bag, MCAP files with ``ros1msg`` schemas) as the
ROS 2 messages the node consumes, serialised as CDR.

``sensor_msgs/CompressedImage``, ``sensor_msgs/Image``, ``sensor_msgs/CameraInfo`` (``D K R P`` ->
``d k r p``) and ``tf2_msgs/TFMessage`` / ``tf/tfMessage`` are converted (``Header.seq`` is
dropped); the payload is read with the message definition the file carries (rosbags, ROS 1
serialisation). :class:`Rosbag1File` reads a ``.bag`` file through rosbags.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from . import messages as M
from .typestore import typestore

ROSBAG1_MAGIC = b"#ROSBAG V2.0"

CONVERTED = {
    M.COMPRESSED_IMAGE: M.COMPRESSED_IMAGE,
    M.IMAGE: M.IMAGE,
    M.CAMERA_INFO: M.CAMERA_INFO,
    M.TF_MESSAGE: M.TF_MESSAGE,
    "tf/msg/tfMessage": M.TF_MESSAGE,
}
"""ROS 1 type -> the ROS 2 type its messages become."""


@functools.lru_cache(maxsize=1)
def ros1_typestore():
    """A Noetic type store (types a file brings are added to it)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC)


def normalise_type(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _header(h):
    return M.header(M.stamp_ns(h), h.frame_id)


def _image(m):
    return typestore().types[M.IMAGE](
        header=_header(m.header),
        height=int(m.height),
        width=int(m.width),
        encoding=m.encoding,
        is_bigendian=int(m.is_bigendian),
        step=int(m.step),
        data=np.asarray(m.data, dtype=np.uint8),
    )


def _camera_info(m):
    out = M.camera_info(M.stamp_ns(m.header), m.header.frame_id, np.asarray(m.K), m.width, m.height)
    out.distortion_model, out.d = m.distortion_model, np.asarray(m.D, dtype=np.float64)
    out.r, out.p = np.asarray(m.R, dtype=np.float64), np.asarray(m.P, dtype=np.float64)
    out.binning_x, out.binning_y = int(m.binning_x), int(m.binning_y)
    return out


def _transform(ts):
    t = typestore().types
    a, r = ts.transform.translation, ts.transform.rotation
    return t["geometry_msgs/msg/TransformStamped"](
        header=_header(ts.header),
        child_frame_id=ts.child_frame_id,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=a.x, y=a.y, z=a.z),
            rotation=t["geometry_msgs/msg/Quaternion"](x=r.x, y=r.y, z=r.z, w=r.w),
        ),
    )


def _tf(m):
    return M.tf_message([_transform(ts) for ts in m.transforms])


_BUILD = {
    M.COMPRESSED_IMAGE: lambda m: M.compressed_image(
        M.stamp_ns(m.header), m.header.frame_id, m.data, m.format
    ),
    M.IMAGE: _image,
    M.CAMERA_INFO: _camera_info,
    M.TF_MESSAGE: _tf,
    "tf/msg/tfMessage": _tf,
}


def converter(msgtype: str, msgdef: str) -> tuple[str, Callable[[bytes], bytes]] | str:
    """(ROS 2 type, ROS 1 payload -> CDR payload) for a ROS 1 topic of ``msgtype`` (any spelling)
    defined by ``msgdef`` (the file's ``ros1msg`` text), or why it is not read."""
    from rosbags.typesys import get_types_from_msg

    msgtype = normalise_type(msgtype)
    if msgtype not in CONVERTED:
        return f"{msgtype} (ROS 1): not a type the replay reads"
    store = ros1_typestore()
    if msgtype not in store.fielddefs:
        if not msgdef.strip():
            return f"{msgtype} (ROS 1) without a message definition"
        try:
            store.register(get_types_from_msg(msgdef, msgtype))
        except Exception as exc:  # a definition that does not parse
            return f"{msgtype} (ROS 1): unreadable message definition ({type(exc).__name__}: {exc})"
    build, target = _BUILD[msgtype], CONVERTED[msgtype]

    def convert(data: bytes) -> bytes:
        return bytes(typestore().serialize_cdr(build(store.deserialize_ros1(data, msgtype)), target))

    return target, convert


def is_rosbag1(path: Path) -> bool:
    with path.open("rb") as f:
        return f.read(len(ROSBAG1_MAGIC)) == ROSBAG1_MAGIC


class Rosbag1File:
    """A ROS 1 ``.bag`` file (rosbags' reader): the topics the node consumes, converted.

    Attributes:
        topics: topic (absolute) -> ROS 2 type; skipped: topic -> why it is not read;
        time_range: first and last receive time (ns).
    """

    def __init__(self, path: Path, error: type[Exception]):
        from rosbags.rosbag1 import Reader

        self.path = path
        try:
            self._reader = Reader(path)
            self._reader.open()
        except Exception as exc:  # rosbags' ReaderError: a truncated or unindexed bag
            raise error(f"{path}: unreadable ROS 1 bag ({type(exc).__name__}: {exc})") from exc
        self.topics, self.skipped, self._convert, self._conns = {}, {}, {}, []
        for conn in self._reader.connections:
            topic = "/" + conn.topic.lstrip("/")
            got = converter(conn.msgtype, conn.msgdef.data)
            if isinstance(got, str):
                self.skipped[topic] = got
                continue
            self.topics.setdefault(topic, got[0])
            self._convert[conn.id] = (topic, *got)
            self._conns.append(conn)
        r = self._reader
        self.time_range = (r.start_time, r.end_time - 1) if r.message_count else None

    def records(self, topics, start, stop) -> Iterator[tuple]:
        """(topic, ROS 2 type, receive time, converter, ROS 1 payload) in time order."""
        conns = [c for c in self._conns if topics is None or self._convert[c.id][0] in topics]
        if not conns:
            return
        for conn, t, data in self._reader.messages(connections=conns, start=start, stop=stop):
            topic, msgtype, convert = self._convert[conn.id]
            yield topic, msgtype, t, convert, data
