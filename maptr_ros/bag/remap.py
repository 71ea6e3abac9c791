"""Adapting bags of other converters to the node's conventions before they are played.

* ``--remap OLD:=NEW``: rename a topic (exact names, repeatable).
* ``--conventional-names``: camera topics become ``/<cam>/image_raw/compressed`` (or
  ``/<cam>/image_raw``) and ``/<cam>/camera_info`` with the camera name lower-cased from the
  topic's first component (``/CAM_FRONT/image_rect_compressed`` -> ``/cam_front/image_raw/compressed``),
  and every frame id in headers and transforms is lower-cased (``CAM_FRONT`` -> ``cam_front``).
* ``--static-from-tf``: transforms on ``/tf`` that never change over the bag (sensor mounts of
  converters that write no ``/tf_static``) are published once on ``/tf_static`` and left out of
  ``/tf``.

Given the node's parameters, :meth:`Adapter.for_bag` switches the last two on by itself where a
bag's layout needs them (:mod:`maptr_ros.bag.layout`).

Messages pass through as CDR bytes unless a frame id has to be rewritten.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import messages as M
from . import topics as T
from .io import BagMessage, BagReader


def parse_remaps(items) -> dict:
    """``["OLD:=NEW", ...]`` -> {OLD: NEW}; a malformed item raises ValueError."""
    out = {}
    for item in items or ():
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise ValueError(f"remap '{item}' must look like OLD:=NEW")
        out[old] = new
    return out


def _edge_key(ts) -> tuple:
    return ts.header.frame_id, ts.child_frame_id


def _edge_value(ts) -> np.ndarray:
    t, r = ts.transform.translation, ts.transform.rotation
    return np.array([t.x, t.y, t.z, r.x, r.y, r.z, r.w])


def constant_tf_edges(reader: BagReader, tf_topic: str = T.TF, tol: float = 1e-9) -> dict:
    """{(parent, child): TransformStamped} of the ``/tf`` edges whose value never changes."""
    first, changing = {}, set()
    for m in reader.messages([tf_topic]):
        for ts in m.decode().transforms:
            key = _edge_key(ts)
            if key in changing:
                continue
            if key not in first:
                first[key] = ts
            elif np.max(np.abs(_edge_value(ts) - _edge_value(first[key]))) > tol:
                changing.add(key)
    return {k: v for k, v in first.items() if k not in changing}


@dataclass
class Adapter:
    """What to change in a bag's messages before they are published (or processed offline).

    Attributes:
        remap: exact topic renames, applied after the conventional names.
        conventional: camera topic names and lower-case frame ids (see module doc).
        static_edges: (parent, child) edges moved from ``/tf`` to ``/tf_static``.
    """

    remap: dict = field(default_factory=dict)
    conventional: bool = False
    static_edges: dict = field(default_factory=dict)

    @classmethod
    def for_bag(cls, reader: BagReader, remap=None, conventional=False, static_from_tf=False, params=None):
        """The adaptation of ``reader``'s bag: the flags given and, with the node's ``params``, what
        the bag's layout needs besides (:func:`maptr_ros.bag.layout.detect`), checked for what the
        node needs (:func:`~maptr_ros.bag.layout.check_inputs`: ValueError)."""
        from . import layout

        remap = parse_remaps(remap) if not isinstance(remap, dict) else dict(remap)
        if params is not None:
            conventional, static_from_tf = layout.detect(reader, params, remap, conventional, static_from_tf)
        edges = constant_tf_edges(reader) if static_from_tf else {}
        adapter = cls(remap, conventional, edges)
        if params is not None:
            layout.check_inputs(reader, adapter, params)
        return adapter

    def topic(self, topic: str, msgtype: str) -> str:
        if self.conventional:
            topic = T.conventional_topic(topic, msgtype)
        return self.remap.get(topic, topic)

    def topics(self, bag_topics: dict) -> dict:
        """{played topic: message type} for a bag's {topic: type}."""
        out = {}
        for topic, msgtype in bag_topics.items():
            out[self.topic(topic, msgtype)] = msgtype
        if self.static_edges:
            out[T.TF_STATIC] = M.TF_MESSAGE
        return out

    def frame(self, frame_id: str) -> str:
        return frame_id.lower() if self.conventional else frame_id

    def static_message(self, stamp_ns: int):
        """The extra ``/tf_static`` message (None when no edge is moved)."""
        if not self.static_edges:
            return None
        tfs = list(self.static_edges.values())
        for ts in tfs:
            ts.header.frame_id, ts.child_frame_id = (
                self.frame(ts.header.frame_id),
                self.frame(ts.child_frame_id),
            )
        return M.tf_message(tfs)

    def apply(self, m: BagMessage) -> BagMessage | None:
        """The message as it is to be published (None: nothing left of it)."""
        topic = self.topic(m.topic, m.msgtype)
        moved = self.static_edges and m.topic == T.TF
        if not self.conventional and not moved:
            return m if topic == m.topic else BagMessage(topic, m.msgtype, m.log_time, m.data)
        msg = m.decode()
        if m.msgtype == M.TF_MESSAGE:
            tfs = [ts for ts in msg.transforms if not (moved and _edge_key(ts) in self.static_edges)]
            if not tfs:
                return None
            for ts in tfs:
                ts.header.frame_id, ts.child_frame_id = (
                    self.frame(ts.header.frame_id),
                    self.frame(ts.child_frame_id),
                )
            msg = M.tf_message(tfs)
        elif hasattr(msg, "header"):
            msg.header.frame_id = self.frame(msg.header.frame_id)
        else:
            return BagMessage(topic, m.msgtype, m.log_time, m.data)
        from .typestore import typestore

        return BagMessage(topic, m.msgtype, m.log_time, bytes(typestore().serialize_cdr(msg, m.msgtype)))
