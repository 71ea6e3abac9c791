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

Time jumps (a frame stamp more than ``jump_ns``, default :data:`TIME_JUMP_NS`, away from the
camera's previous one) would otherwise silence the synchroniser: a camera whose newest stamp lies
in the future drops every later frame as out of order. Two cases, both counted in
:attr:`SyncStats.time_jumps` with a line in :attr:`SyncStats.last_jump`:

* a single outlier: a frame far from its neighbours (one image stamped an hour ahead) is removed
  as soon as the camera's next frame continues its earlier timeline (the outlier's pending set,
  if the camera is the anchor, goes too; nothing else is lost);
* a clock step back (a bag played in a loop, a time-sync correction): every buffer and pending
  set is cleared and the new timeline starts; for the next few frames, frames of cameras still on
  the old timeline (more than ``jump_ns`` after the step) are dropped instead of triggering
  another reset.

An anchor frame far after the anchor's previous one (more than ``jump_ns`` and eight frame
intervals; :data:`LEAP_NS` while the interval is not known yet) opens no set: it may be an
outlier (a whole frame set stamped an hour ahead would otherwise come out as an output of that
time), so a set is opened again from the next anchor frame that continues a timeline. An outlier
set thus costs only itself; a real forward step of every camera (the rig paused, then resumed)
costs its first set and needs nothing else: the old frames can no longer match and age out of the
bounded buffers.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

TIME_JUMP_NS = 1_000_000_000
"""Default bound of a time jump (1 s): far above frame intervals and the sync slop (0.1 s), far
below the jumps that silence a stream (a clock stepped by minutes, a bag loop)."""


LEAP_NS = 10_000_000_000
"""Forward gap of the anchor (10 s) beyond which its frame opens no set while its frame interval is
not known yet (a sparse bag's frames may lie seconds apart)."""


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
    time_jumps: int = 0  # outliers removed + clock steps back (each reset once)
    last_jump: str = ""  # what the latest jump was


class CameraSync:
    """Approximate-time synchroniser with an anchor camera.

    Args:
        cameras: camera names (order kept in :attr:`FrameSet.items`).
        anchor: the camera whose frames trigger sets.
        slop_ns: largest |stamp - anchor stamp| accepted, in nanoseconds.
        max_pending: how many anchor frames may wait for the other cameras.
        history: frames kept per camera.
        jump_ns: a stamp this far (ns) before the camera's newest one is a time jump (see the
            module docstring); must exceed ``slop_ns``. Default: :data:`TIME_JUMP_NS`, or four
            slops when that is longer.
    """

    def __init__(
        self,
        cameras,
        anchor: str,
        slop_ns: int,
        max_pending: int = 3,
        history: int = 8,
        jump_ns: int | None = None,
    ):
        self.cameras = list(cameras)
        if len(set(self.cameras)) != len(self.cameras) or not self.cameras:
            raise ValueError(f"camera names must be unique and non-empty: {self.cameras}")
        if anchor not in self.cameras:
            raise ValueError(f"anchor camera '{anchor}' is not one of {self.cameras}")
        if slop_ns < 0 or max_pending < 1 or history < 1:
            raise ValueError("slop must be >= 0, max_pending and history >= 1")
        jump_ns = max(TIME_JUMP_NS, 4 * int(slop_ns)) if jump_ns is None else int(jump_ns)
        if jump_ns <= slop_ns:
            raise ValueError(f"jump_ns ({jump_ns}) must exceed slop_ns ({slop_ns})")
        self.anchor = anchor
        self.slop_ns = int(slop_ns)
        self.jump_ns = int(jump_ns)
        self.max_pending = max_pending
        self._frames = {c: collections.deque(maxlen=history) for c in self.cameras}
        self._pending: collections.deque = collections.deque()  # anchor stamps, ascending
        self._horizon = None  # after a step back: (latest stamp of the new timeline, frames left)
        self.stats = SyncStats()

    def add(self, camera: str, stamp_ns: int, item) -> list[FrameSet]:
        """Add one frame; returns the sets completed by it (usually zero or one, oldest first)."""
        if camera not in self._frames:
            raise KeyError(f"unknown camera '{camera}' (expected one of {self.cameras})")
        frames = self._frames[camera]
        self.stats.frames[camera] += 1
        if self._horizon is not None:
            limit, left = self._horizon
            self._horizon = (limit, left - 1) if left > 1 else None
            if stamp_ns > limit + self.jump_ns:  # a straggler of the timeline before the step
                self.stats.out_of_order += 1
                return []
        if frames and stamp_ns < frames[-1][0] - self.jump_ns:
            self._time_jump(camera, stamp_ns)
        if frames and stamp_ns <= frames[-1][0]:
            self.stats.out_of_order += 1
            if stamp_ns == frames[-1][0]:
                frames[-1] = (stamp_ns, item)
            return []
        leap = camera == self.anchor and bool(frames) and stamp_ns > frames[-1][0] + self._leap_ns()
        frames.append((stamp_ns, item))
        if camera == self.anchor and not leap:
            self._pending.append(stamp_ns)
            while len(self._pending) > self.max_pending:
                self._give_up(self._pending.popleft())
        return self._resolve()

    def _leap_ns(self) -> int:
        """How far after the anchor's newest frame the next one opens no set (see the module)."""
        period = self._period(self.anchor)
        return max(self.jump_ns, 8 * period) if period else max(self.jump_ns, LEAP_NS)

    def _time_jump(self, camera: str, stamp_ns: int) -> None:
        """``stamp_ns`` lies far before ``camera``'s newest frame: drop an outlier, or reset all."""
        frames = self._frames[camera]
        newest = frames[-1][0]
        self.stats.time_jumps += 1
        jump_s = (newest - stamp_ns) / 1e9
        if len(frames) > 1 and abs(stamp_ns - frames[-2][0]) <= self.jump_ns:
            frames.pop()  # a single outlier: the stream goes on where it was before it
            if camera == self.anchor and newest in self._pending:
                self._pending.remove(newest)
            self.stats.last_jump = (
                f"{camera}: dropped one frame stamped {jump_s:.3f} s after the stream around it"
            )
            return
        for f in self._frames.values():
            f.clear()
        self._pending.clear()
        self._horizon = (stamp_ns, 2 * len(self.cameras))
        self.stats.last_jump = (
            f"{camera}: time stepped back {jump_s:.3f} s; synchroniser reset (all buffered frames dropped)"
        )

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

    def _passed(self, camera: str, stamp_ns: int) -> bool:
        """True when ``camera`` already delivered a frame after ``stamp_ns`` + slop (so none can
        match any more); a frame a time jump ahead is no evidence (it may be an outlier)."""
        return any(stamp_ns + self.slop_ns < s <= stamp_ns + self.jump_ns for s, _ in self._frames[camera])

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
            hopeless = any(self._passed(c, t) for c in missing)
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
