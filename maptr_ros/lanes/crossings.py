"""Lanes continue across ped crossings: the paint of dividers stops before a zebra crossing, the
lane does not.

A lane end (start or end of its centerline) whose straight continuation meets a ped crossing
within ``crossing_gap`` metres is extended straight along its end heading to where that line
leaves the crossing; the borders move along by the same offsets. The end heading is the mean
direction of the lane's last :data:`HEADING_WINDOW` metres (:func:`end_heading`), not of its
last segment: a predicted line's end is its least certain part and often hooks aside. Crossings
are the closed ``ped_crossing`` element polygons.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import LineString, Point, Polygon

from .config import LaneConfig
from .lane import Lane
from .polylines import arc_lengths

_REACH = 15.0  # longest continuation looked along [m]
HEADING_WINDOW = 8.0
"""Length of a lane's end [m] whose mean direction is the heading it continues in."""


def crossing_polygons(elements, min_score: float = 0.0) -> list[Polygon]:
    """Valid polygons of the ped-crossing elements (at least 3 points)."""
    out = []
    for e in elements:
        if e.class_name != "ped_crossing" or e.score < min_score or len(e.points) < 3:
            continue
        poly = Polygon(np.asarray(e.points)[:, :2]).buffer(0)
        if not poly.is_empty and poly.area > 0:
            out.append(poly)
    return out


def _exit_distance(start: np.ndarray, direction: np.ndarray, crossings, gap: float) -> float:
    """Distance along ``direction`` from ``start`` to where the line leaves the first crossing it
    meets within ``gap``; 0 when none."""
    ray = LineString([start, start + _REACH * direction])
    best = 0.0
    for poly in crossings:
        if poly.distance(Point(start)) > gap or not ray.intersects(poly):
            continue
        cut = ray.intersection(poly)
        pieces = [g for g in getattr(cut, "geoms", [cut]) if isinstance(g, LineString) and not g.is_empty]
        if not pieces:
            continue
        entry = min(min((np.asarray(g.coords)[:, :2] - start) @ direction) for g in pieces)
        if entry > gap:
            continue
        best = max(
            best, max(float(((np.asarray(g.coords)[:, :2] - start) @ direction).max()) for g in pieces)
        )
    return best


def end_heading(points: np.ndarray, at_end: bool, window: float = HEADING_WINDOW) -> np.ndarray:
    """(2,) unit planar direction out of the end (``at_end``) or the start of ``points`` (N >= 2,
    3): the principal direction of the points within ``window`` metres (arc length) of that end,
    pointing out of the line."""
    p = points if at_end else points[::-1]
    cum = arc_lengths(p)
    near = p[cum >= cum[-1] - window, :2]
    if len(near) < 2:
        near = p[-2:, :2]
    centred = near - near.mean(axis=0)
    direction = np.linalg.svd(centred, full_matrices=False)[2][0]
    if float(direction @ (near[-1] - near[0])) < 0:
        direction = -direction
    return direction / max(float(np.linalg.norm(direction)), 1e-12)


def _extend(points: np.ndarray, step_vectors: np.ndarray, at_end: bool) -> np.ndarray:
    if not len(points):
        return points
    anchor = points[-1] if at_end else points[0]
    new = anchor[None, :] + step_vectors
    return np.concatenate([points, new]) if at_end else np.concatenate([new[::-1], points])


def extend_across_crossings(lanes: list[Lane], crossings, cfg: LaneConfig) -> list[Lane]:
    """``lanes`` with ends before a crossing continued across it (in place; returned)."""
    if cfg.crossing_gap <= 0 or not crossings:
        return lanes
    for lane in lanes:
        c = lane.centerline
        if len(c) < 2:
            continue
        for at_end in (True, False):
            c = lane.centerline
            start = c[-1, :2] if at_end else c[0, :2]
            direction = end_heading(c, at_end)
            reach = _exit_distance(start, direction, crossings, cfg.crossing_gap)
            if reach <= 0:
                continue
            n = max(1, int(np.ceil(reach / cfg.sample_step)))
            steps = np.linspace(reach / n, reach, n)[:, None] * np.append(direction, 0.0)[None, :]
            lane.centerline = _extend(c, steps, at_end)
            lane.left_border = _extend(lane.left_border, steps, at_end)
            lane.right_border = _extend(lane.right_border, steps, at_end)
    return lanes
