"""Synchronise N camera streams by stamp: an anchor camera triggers, the others must lie within a slop.

Every frame of the anchor camera opens a *pending set*. A set is complete when every other camera
has a frame within ``slop`` of the anchor stamp that no later frame can beat: the camera already
delivered a frame at or after anchor - period / 2 (period = the camera's median frame interval;
without an estimate, at or after the anchor stamp). The closest frame is taken. A
pending set is given up as *incomplete* when it can no longer complete (a missing camera already
delivered a frame newer than anchor + slop; cameras arrive in stamp order) or when more than
``max_pending`` sets wait (a camera that stopped). Completing a set gives up every older pending set.
All buffers are bounded; every give-up is counted with the cameras that were missing. No ROS
imports; the items stored with each frame are opaque (the node stores the image messages).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field


@dataclass
class FrameSet:
    """One synchronised set of camera frames.

    Attributes:
        stamp_ns: the anchor camera's stamp (the stamp of everything computed from this set).
        stamps_ns: camera -> stamp of the frame used.
        items: camera -> the item given to :meth:`CameraSync.add`.
    """

    stamp_ns: int
    stamps_ns: dict
    items: dict


@dataclass
class SyncStats:
    """Counters of a :class:`CameraSync` (monotonic)."""

    frames: collections.Counter = field(default_factory=collections.Counter)  # camera -> received
    complete: int = 0
    incomplete: int = 0
    missing: collections.Counter = field(default_factory=collections.Counter)  # camera -> sets it missed
    out_of_order: int = 0


class CameraSync:
    """Approximate-time synchroniser with an anchor camera.

    Args:
        cameras: camera names (order kept in :attr:`FrameSet.items`).
        anchor: the camera whose frames trigger sets.
        slop_ns: largest |stamp - anchor stamp| accepted, in nanoseconds.
        max_pending: how many anchor frames may wait for the other cameras.
        history: frames kept per camera.
    """

    def __init__(self, cameras, anchor: str, slop_ns: int, max_pending: int = 3, history: int = 8):
        self.cameras = list(cameras)
        if len(set(self.cameras)) != len(self.cameras) or not self.cameras:
            raise ValueError(f"camera names must be unique and non-empty: {self.cameras}")
        if anchor not in self.cameras:
            raise ValueError(f"anchor camera '{anchor}' is not one of {self.cameras}")
        if slop_ns < 0 or max_pending < 1 or history < 1:
            raise ValueError("slop must be >= 0, max_pending and history >= 1")
        self.anchor = anchor
        self.slop_ns = int(slop_ns)
        self.max_pending = max_pending
        self._frames = {c: collections.deque(maxlen=history) for c in self.cameras}
        self._pending: collections.deque = collections.deque()  # anchor stamps, ascending
        self.stats = SyncStats()

    def add(self, camera: str, stamp_ns: int, item) -> list[FrameSet]:
        """Add one frame; returns the sets completed by it (usually zero or one, oldest first)."""
        if camera not in self._frames:
            raise KeyError(f"unknown camera '{camera}' (expected one of {self.cameras})")
        frames = self._frames[camera]
        self.stats.frames[camera] += 1
        if frames and stamp_ns <= frames[-1][0]:
            self.stats.out_of_order += 1
            if stamp_ns == frames[-1][0]:
                frames[-1] = (stamp_ns, item)
            return []
        frames.append((stamp_ns, item))
        if camera == self.anchor:
            self._pending.append(stamp_ns)
            while len(self._pending) > self.max_pending:
                self._give_up(self._pending.popleft())
        return self._resolve()

    def _match(self, camera: str, stamp_ns: int):
        best = None
        for s, item in self._frames[camera]:
            d = abs(s - stamp_ns)
            if d <= self.slop_ns and (best is None or d < best[0]):
                best = (d, s, item)
        return best

    def _period(self, camera: str):
        stamps = [s for s, _ in self._frames[camera]]
        if len(stamps) < 3:
            return None
        diffs = sorted(b - a for a, b in zip(stamps, stamps[1:]))
        return diffs[len(diffs) // 2]

    def _final(self, camera: str, stamp_ns: int) -> bool:
        """True when no future frame of ``camera`` can lie closer to ``stamp_ns``."""
        latest = self._frames[camera][-1][0]
        period = self._period(camera)
        return latest >= stamp_ns - (period // 2 if period else 0)

    def _missing(self, stamp_ns: int) -> list[str]:
        return [c for c in self.cameras if self._match(c, stamp_ns) is None]

    def _give_up(self, stamp_ns: int) -> None:
        self.stats.incomplete += 1
        for c in self._missing(stamp_ns):
            self.stats.missing[c] += 1

    def _resolve(self) -> list[FrameSet]:
        done = []
        i = 0
        while i < len(self._pending):
            t = self._pending[i]
            matches = {c: self._match(c, t) for c in self.cameras}
            missing = [c for c, m in matches.items() if m is None]
            if not missing and all(self._final(c, t) for c in self.cameras):
                for _ in range(i):  # older pending sets can no longer win
                    self._give_up(self._pending.popleft())
                self._pending.popleft()
                i = 0
                self.stats.complete += 1
                done.append(
                    FrameSet(t, {c: m[1] for c, m in matches.items()}, {c: m[2] for c, m in matches.items()})
                )
                continue
            if not missing:  # all matched, some may still improve
                i += 1
                continue
            hopeless = any(self._frames[c] and self._frames[c][-1][0] > t + self.slop_ns for c in missing)
            if hopeless:
                del self._pending[i]
                self.stats.incomplete += 1
                for c in missing:
                    self.stats.missing[c] += 1
                continue
            i += 1
        return done

    def pending(self) -> int:
        """Anchor frames still waiting for other cameras."""
        return len(self._pending)
