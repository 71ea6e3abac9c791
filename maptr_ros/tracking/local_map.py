"""An accumulated local map in a fixed frame (``odom`` or ``map``): confirmed tracks merged over
time, bounded in size and area.

:meth:`LocalMap.update` takes the shown tracks of one frame set with their points in the fixed
frame: an element keeps its entry by track id; a new track that lies within ``gate_m`` (Chamfer,
same class) of an entry no track updated this frame takes that entry over (an element seen again
after its track ended is not added twice). Entries wholly farther than ``radius_m`` from the ego
are dropped, and beyond ``max_elements`` the farthest ones go.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from maptr_ros.elements import MapElement

from .association import chamfer, resample_polyline


class LocalMap:
    """Map elements in a fixed frame, keyed by the id of the track that last updated them."""

    def __init__(self, radius_m: float = 60.0, max_elements: int = 200, gate_m: float = 1.5):
        self.radius_m, self.max_elements, self.gate_m = float(radius_m), int(max_elements), float(gate_m)
        self.entries: dict[int, MapElement] = {}  # entry id -> element (points in the fixed frame)
        self._owner: dict[int, int] = {}  # track id -> entry id

    def update(self, elements: list[MapElement], ego_xy) -> None:
        """Merge one frame set's tracked elements (``instance_id`` > 0, fixed-frame points);
        ``ego_xy``: the ego position in the fixed frame."""
        touched = set()
        for e in elements:
            if e.instance_id <= 0:
                continue
            key = self._owner.get(e.instance_id)
            if key is None:
                key = self._merge_target(e, touched) or e.instance_id
                self._owner[e.instance_id] = key
            self.entries[key] = replace(e, instance_id=key, points=np.asarray(e.points, np.float64).copy())
            touched.add(key)
        self._bound(np.asarray(ego_xy, dtype=np.float64)[:2])

    def _merge_target(self, e: MapElement, touched: set) -> int | None:
        samples = resample_polyline(e.points, closed=e.closed)
        best, best_key = self.gate_m, None
        for key, old in self.entries.items():
            if key in touched or old.class_id != e.class_id:
                continue
            d = chamfer(samples, resample_polyline(old.points, closed=old.closed))
            if d <= best:
                best, best_key = d, key
        return best_key

    def _bound(self, ego_xy: np.ndarray) -> None:
        dist = {
            k: float(np.linalg.norm(e.points[:, :2] - ego_xy, axis=1).min()) for k, e in self.entries.items()
        }
        keep = sorted((k for k, d in dist.items() if d <= self.radius_m), key=lambda k: dist[k])
        keep = set(keep[: self.max_elements])
        self.entries = {k: e for k, e in self.entries.items() if k in keep}
        self._owner = {t: k for t, k in self._owner.items() if k in keep}

    def elements(self) -> list[MapElement]:
        """The map's elements, by entry id."""
        return [self.entries[k] for k in sorted(self.entries)]
