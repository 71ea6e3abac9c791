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

Bad input is refused, never repaired: a quaternion whose norm is off 1 by more than
:data:`QUAT_NORM_TOLERANCE` (a |q| = 0.58 once put outputs 7 m off after silent normalisation), a
non-finite translation, empty or equal frame ids raise ``ValueError``.

Time jumps per timed edge (counted in :attr:`TransformBuffer.stats`): a transform stamped more
than ``cache_s`` after the edge's newest one (it would evict the whole history) or more than
``jump_s`` before it (a clock stepped back) is held aside. If the next transform of the edge
continues from it (within ``jump_s``), the edge's clock really jumped: the history is replaced
(stepped back) or pruned as usual (stepped forward) and both are added. If the next one continues
the old history instead, the held one was an outlier and is dropped.
"""

from __future__ import annotations

import bisect
import threading
from dataclasses import dataclass, field

import numpy as np

from maptr_ros.geometry import (
    invert_rigid,
    matrix_to_quat_xyzw,
    quat_norm_error,
    slerp_xyzw,
    transform_from_quat_xyzw,
)

QUAT_NORM_TOLERANCE = 0.01
"""Largest accepted ||q| - 1| of a transform's quaternion. Serialised unit quaternions are off by
~1e-7 (float32) at most; anything beyond 1 % is a broken publisher, not rounding."""

TIME_JUMP_S = 1.0
"""Default bound of a backward time jump of a timed edge (late transforms are rarely later)."""


class TransformError(LookupError):
    """A lookup that cannot be answered."""


class MissingTransformError(TransformError):
    """No chain of transforms connects the two frames (a frame or an edge is unknown)."""


class StaleTransformError(TransformError):
    """The frames are connected but a timed edge has no data near the requested time."""


@dataclass
class TfStats:
    """Counters of a :class:`TransformBuffer` (monotonic)."""

    time_jumps: int = 0  # confirmed clock jumps of an edge (its history replaced or pruned)
    outliers: int = 0  # single transforms far from their edge's timeline, dropped
    last_jump: str = ""  # what the latest jump or outlier was


@dataclass
class _Edge:
    """Transform parent <- child: static (one entry) or a sorted history."""

    parent: str
    static: bool
    stamps: list = field(default_factory=list)  # int ns, ascending
    trans: list = field(default_factory=list)  # (3,) arrays
    quats: list = field(default_factory=list)  # (4,) arrays
    mats: list = field(default_factory=list)  # (4, 4) arrays of the entries above
    held: tuple | None = None  # (stamp, translation, quaternion, matrix) off the timeline, unconfirmed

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
        return transform_from_quat_xyzw(tr, slerp_xyzw(self.quats[i - 1], self.quats[i], a))


class TransformBuffer:
    """Static and timed transforms with interpolation and tree lookups (thread-safe).

    Args:
        cache_s: how long timed transforms are kept, counted back from the newest one of an edge.
        tolerance_s: how far outside an edge's history a lookup may hold the nearest transform
            before it is considered stale.
        jump_s: a transform this much older than its edge's newest one is a (possible) clock step
            back (see the module docstring).
    """

    def __init__(self, cache_s: float = 10.0, tolerance_s: float = 0.1, jump_s: float = TIME_JUMP_S):
        self.cache_ns = int(cache_s * 1e9)
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.jump_ns = int(jump_s * 1e9)
        if self.jump_ns <= 0:
            raise ValueError(f"jump_s must be > 0, got {jump_s}")
        self._edges: dict[str, _Edge] = {}
        self._lock = threading.Lock()
        self.stats = TfStats()

    # ------------------------------------------------------------------ writing
    def set_transform(
        self, parent: str, child: str, matrix: np.ndarray, stamp_ns: int = 0, static: bool = False
    ) -> None:
        """Add ``T_parent_child`` (4x4) at ``stamp_ns`` (ignored for static transforms)."""
        m = np.asarray(matrix, dtype=np.float64)
        self.set_transform_tq(parent, child, m[:3, 3], matrix_to_quat_xyzw(m[:3, :3]), stamp_ns, static)

    def set_transform_tq(
        self, parent: str, child: str, translation, quaternion, stamp_ns: int = 0, static: bool = False
    ) -> None:
        """Add ``T_parent_child`` given as translation (3,) and quaternion (x, y, z, w).

        Raises:
            ValueError: empty or equal frame ids, a quaternion off unit norm by more than
                :data:`QUAT_NORM_TOLERANCE` (or non-finite), a non-finite translation.
        """
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if not parent or not child or parent == child:
            raise ValueError(f"invalid transform '{parent}' -> '{child}'")
        q = np.asarray(quaternion, dtype=np.float64).reshape(4)
        err = quat_norm_error(q)
        if not err <= QUAT_NORM_TOLERANCE:
            raise ValueError(
                f"transform '{parent}' -> '{child}' has a non-unit quaternion "
                f"(|q| = {np.linalg.norm(q):.4g}, accepted 1 +- {QUAT_NORM_TOLERANCE})"
            )
        tr = np.asarray(translation, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(tr)):
            raise ValueError(f"transform '{parent}' -> '{child}' has a non-finite translation")
        q = q / np.linalg.norm(q)
        entry = (int(stamp_ns), tr, q, transform_from_quat_xyzw(tr, q))
        with self._lock:
            edge = self._edges.get(child)
            if edge is None or edge.parent != parent or edge.static != static:
                edge = self._edges[child] = _Edge(parent, static)
            if static:
                edge.stamps, edge.trans, edge.quats, edge.mats = ([v] for v in entry)
                return
            if self._off_timeline(edge, entry[0]):
                held, edge.held = edge.held, entry
                if held is None:
                    return
                if abs(held[0] - entry[0]) > self.jump_ns:  # two unrelated outliers: keep the newer
                    self._outlier(parent, child, edge, held[0])
                    return
                self.stats.time_jumps += 1
                newest = edge.stamps[-1]
                if entry[0] < newest:  # stepped back: the old history is of another clock
                    edge.stamps, edge.trans, edge.quats, edge.mats = [], [], [], []
                self.stats.last_jump = (
                    f"{parent} -> {child}: time jumped {(held[0] - newest) / 1e9:+.3f} s; "
                    + ("history dropped" if not edge.stamps else "older history pruned")
                )
                edge.held = None
                self._insert(edge, held)
            elif edge.held is not None:
                self._outlier(parent, child, edge, edge.held[0])
                edge.held = None
            self._insert(edge, entry)

    def _off_timeline(self, edge: _Edge, stamp_ns: int) -> bool:
        """True when a stamp would evict the whole history (far future) or lies a time jump back."""
        if not edge.stamps:
            return False
        newest = edge.stamps[-1]
        return stamp_ns > newest + self.cache_ns or stamp_ns < newest - self.jump_ns

    def _outlier(self, parent: str, child: str, edge: _Edge, stamp_ns: int) -> None:
        self.stats.outliers += 1
        self.stats.last_jump = (
            f"{parent} -> {child}: dropped one transform stamped "
            f"{(stamp_ns - edge.stamps[-1]) / 1e9:+.3f} s from the edge's newest"
        )

    def _insert(self, edge: _Edge, entry: tuple) -> None:
        stamp_ns, tr, q, mat = entry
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

    def add_tf_message(self, msg, static: bool = False, problems: list | None = None) -> int:
        """Add every ``TransformStamped`` of a ``tf2_msgs/TFMessage``; returns how many were valid.

        Invalid entries (empty frame ids, a non-unit or non-finite quaternion, NaN) are skipped;
        the count tells, and ``problems`` (when given) gets one line per skipped entry.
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
            except ValueError as exc:
                if problems is not None:
                    problems.append(str(exc))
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
