"""Lane ids that stay the same across frames where the elements carry track ids.

A lane's key names what it is made of (its two borders' track ids, or its centerline's); a key
seen again gets its old id, a new key (or a lane without one) the next free id. Keys not seen for
``forget_after`` frames are dropped; ids are never reused.
"""

from __future__ import annotations


class LaneIds:
    """Key -> id across frames (ids from 1)."""

    def __init__(self, forget_after: int = 100):
        self.forget_after = int(forget_after)
        self._ids: dict = {}  # key -> (id, frame last seen)
        self._next = 1
        self._frame = 0

    def _fresh(self) -> int:
        out = self._next
        self._next += 1
        return out

    def assign(self, keys) -> list[int]:
        """Ids of one frame's lanes, one per key (None = no stable key: always a fresh id; a key
        twice in one frame: the second a fresh id)."""
        self._frame += 1
        out, used = [], set()
        for key in keys:
            if key is None or key in used:
                out.append(self._fresh())
                continue
            used.add(key)
            if key not in self._ids:
                self._ids[key] = (self._fresh(), self._frame)
            lane_id = self._ids[key][0]
            self._ids[key] = (lane_id, self._frame)
            out.append(lane_id)
        stale = [k for k, (_, seen) in self._ids.items() if self._frame - seen > self.forget_after]
        for k in stale:
            del self._ids[k]
        return out


def renumber(lanes, new_ids) -> None:
    """Give ``lanes`` the ids ``new_ids`` (same order), links rewritten to match, in place."""
    mapping = {lane.id: int(n) for lane, n in zip(lanes, new_ids)}
    for lane in lanes:
        lane.id = mapping[lane.id]
        lane.left_neighbor = mapping.get(lane.left_neighbor, 0)
        lane.right_neighbor = mapping.get(lane.right_neighbor, 0)
        lane.successors = [mapping[s] for s in lane.successors if s in mapping]
        lane.predecessors = [mapping[p] for p in lane.predecessors if p in mapping]
