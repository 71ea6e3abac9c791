"""A small transform buffer of our own (tf2_ros is not on PyPI).

Frames form a tree: every child frame has one parent and either one static transform or a
time-ordered history of transforms (kept for ``cache_s`` seconds). Lookups walk the tree through
the common ancestor; timed edges are interpolated (linear translation, quaternion slerp) and
lookups outside an edge's history by more than ``tolerance_ns`` raise :class:`StaleTransformError`
instead of extrapolating. :meth:`TransformBuffer.lookup_full` does tf2's "time travel": source at
one time -> fixed frame (``map``) -> target at another time, which compensates ego motion between
camera exposures.

Conventions as tf2: ``lookup(target, source, t)`` returns the 4x4 matrix ``T_target_source`` that
maps points given in ``source`` into ``target``. A ``TransformStamped`` from ``parent`` (header
frame) to ``child`` stores ``T_parent_child``. Times are integer nanoseconds. No ROS imports:
:meth:`add_tf_message` reads message attributes only.
"""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass, field

import numpy as np

from maptr_ros.data.rig import quaternion_to_matrix  # (w, x, y, z) order


class TransformError(LookupError):
    """A lookup that cannot be answered."""


class MissingTransformError(TransformError):
    """No chain of transforms connects the two frames (a frame or an edge is unknown)."""


class StaleTransformError(TransformError):
    """The frames are connected but a timed edge has no data near the requested time."""


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) (ROS order) -> 3x3 rotation matrix."""
    x, y, z, w = q
    return quaternion_to_matrix((w, x, y, z))


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix -> unit quaternion (x, y, z, w) with w >= 0."""
    m = np.asarray(r, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def make_transform(translation, quaternion) -> np.ndarray:
    """Translation (3,) + quaternion (x, y, z, w) -> 4x4 homogeneous matrix."""
    t = np.eye(4)
    t[:3, :3] = quat_to_matrix(quaternion)
    t[:3, 3] = translation
    return t


def invert_rigid(t: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform (R^T, -R^T t)."""
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (x, y, z, w), ``a`` in [0, 1]."""
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(d)
    return (np.sin((1 - a) * theta) * q0 + np.sin(a * theta) * q1) / np.sin(theta)


@dataclass
class _Edge:
    """Transform parent <- child: static (one entry) or a sorted history."""

    parent: str
    static: bool
    stamps: list = field(default_factory=list)  # int ns, ascending
    trans: list = field(default_factory=list)  # (3,) arrays
    quats: list = field(default_factory=list)  # (4,) arrays
    mats: list = field(default_factory=list)  # (4, 4) arrays of the entries above

    def at(self, stamp_ns: int | None, tolerance_ns: int, child: str) -> np.ndarray:
        if self.static or stamp_ns is None:
            return self.mats[-1]
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == stamp_ns:
            return self.mats[i]
        if i == 0 or i == len(self.stamps):
            j = 0 if i == 0 else len(self.stamps) - 1
            gap = abs(self.stamps[j] - stamp_ns)
            if gap > tolerance_ns:
                side = "before the oldest" if i == 0 else "after the newest"
                raise StaleTransformError(
                    f"{self.parent} -> {child}: requested time is {gap / 1e9:.3f} s {side} "
                    f"transform (tolerance {tolerance_ns / 1e9:.3f} s)"
                )
            return self.mats[j]
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        a = (stamp_ns - t0) / (t1 - t0)
        tr = (1 - a) * self.trans[i - 1] + a * self.trans[i]
        return make_transform(tr, slerp(self.quats[i - 1], self.quats[i], a))


class TransformBuffer:
    """Static and timed transforms with interpolation and tree lookups (thread-safe).

    Args:
        cache_s: how long timed transforms are kept, counted back from the newest one of an edge.
        tolerance_s: how far outside an edge's history a lookup may hold the nearest transform
            before it is considered stale.
    """

    def __init__(self, cache_s: float = 10.0, tolerance_s: float = 0.1):
        self.cache_ns = int(cache_s * 1e9)
        self.tolerance_ns = int(tolerance_s * 1e9)
        self._edges: dict[str, _Edge] = {}
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ writing
    def set_transform(
        self, parent: str, child: str, matrix: np.ndarray, stamp_ns: int = 0, static: bool = False
    ) -> None:
        """Add ``T_parent_child`` (4x4) at ``stamp_ns`` (ignored for static transforms)."""
        m = np.asarray(matrix, dtype=np.float64)
        self.set_transform_tq(parent, child, m[:3, 3], matrix_to_quat(m[:3, :3]), stamp_ns, static)

    def set_transform_tq(
        self, parent: str, child: str, translation, quaternion, stamp_ns: int = 0, static: bool = False
    ) -> None:
        """Add ``T_parent_child`` given as translation (3,) and quaternion (x, y, z, w)."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if not parent or not child or parent == child:
            raise ValueError(f"invalid transform '{parent}' -> '{child}'")
        q = np.asarray(quaternion, dtype=np.float64)
        n = np.linalg.norm(q)
        if not np.isfinite(n) or n < 1e-9:
            raise ValueError(f"transform '{parent}' -> '{child}' has an invalid quaternion {q}")
        tr = np.asarray(translation, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(tr)):
            raise ValueError(f"transform '{parent}' -> '{child}' has a non-finite translation")
        q = q / n
        with self._lock:
            edge = self._edges.get(child)
            if edge is None or edge.parent != parent or edge.static != static:
                edge = self._edges[child] = _Edge(parent, static)
            mat = make_transform(tr, q)
            if static:
                edge.stamps, edge.trans, edge.quats, edge.mats = [stamp_ns], [tr], [q], [mat]
                return
            i = bisect.bisect_left(edge.stamps, stamp_ns)
            if i < len(edge.stamps) and edge.stamps[i] == stamp_ns:
                edge.trans[i], edge.quats[i], edge.mats[i] = tr, q, mat
            else:
                edge.stamps.insert(i, stamp_ns)
                edge.trans.insert(i, tr)
                edge.quats.insert(i, q)
                edge.mats.insert(i, mat)
            cut = bisect.bisect_left(edge.stamps, edge.stamps[-1] - self.cache_ns)
            if cut:
                del edge.stamps[:cut], edge.trans[:cut], edge.quats[:cut], edge.mats[:cut]

    def add_tf_message(self, msg, static: bool = False) -> int:
        """Add every ``TransformStamped`` of a ``tf2_msgs/TFMessage``; returns how many were valid.

        Invalid entries (empty frame ids, zero quaternion, NaN) are skipped; the count tells.
        """
        added = 0
        for ts in msg.transforms:
            tr, rot = ts.transform.translation, ts.transform.rotation
            stamp = ts.header.stamp.sec * 1_000_000_000 + ts.header.stamp.nanosec
            try:
                self.set_transform_tq(
                    ts.header.frame_id,
                    ts.child_frame_id,
                    (tr.x, tr.y, tr.z),
                    (rot.x, rot.y, rot.z, rot.w),
                    stamp,
                    static,
                )
                added += 1
            except ValueError:
                continue
        return added

    # ------------------------------------------------------------------ reading
    def frames(self) -> set[str]:
        """All frames known to the buffer."""
        with self._lock:
            return set(self._edges) | {e.parent for e in self._edges.values()}

    def has_frame(self, frame: str) -> bool:
        return frame.lstrip("/") in self.frames()

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while frame in self._edges:
            frame = self._edges[frame].parent
            if frame in chain:
                raise MissingTransformError(f"transform loop through '{frame}'")
            chain.append(frame)
        return chain

    def _to_ancestor(self, chain: list[str], ancestor: str, stamp_ns) -> np.ndarray:
        t = None
        for child in chain[: chain.index(ancestor)]:
            edge = self._edges[child].at(stamp_ns, self.tolerance_ns, child)
            t = edge if t is None else edge @ t
        return np.eye(4) if t is None else t

    def lookup(self, target: str, source: str, stamp_ns: int | None = None) -> np.ndarray:
        """``T_target_source`` (4x4) at ``stamp_ns`` (None = latest of every edge).

        Raises:
            MissingTransformError: the frames are not connected.
            StaleTransformError: a timed edge has no data within the tolerance of ``stamp_ns``.
        """
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return np.eye(4)
        with self._lock:
            up_s, up_t = self._chain(source), self._chain(target)
            common = next((f for f in up_s if f in up_t), None)
            if common is None:
                known = set(self._edges) | {e.parent for e in self._edges.values()}
                missing = [f for f in (source, target) if f not in known]
                why = f"unknown frame(s) {missing}" if missing else "frames are not connected"
                raise MissingTransformError(f"no transform {target} <- {source}: {why}")
            root_s = self._to_ancestor(up_s, common, stamp_ns)
            root_t = self._to_ancestor(up_t, common, stamp_ns)
        return invert_rigid(root_t) @ root_s

    def lookup_full(
        self, target: str, target_ns: int, source: str, source_ns: int, fixed: str = "map"
    ) -> np.ndarray:
        """Time travel: ``T_target(target_ns) <- fixed <- source(source_ns)``.

        Used to move a camera exposed at ``source_ns`` into the ego frame at ``target_ns``.
        """
        return self.lookup(target, fixed, target_ns) @ self.lookup(fixed, source, source_ns)

    def can_transform(self, target: str, source: str, stamp_ns: int | None = None) -> bool:
        try:
            self.lookup(target, source, stamp_ns)
            return True
        except TransformError:
            return False
