"""Multi-element tracker of map elements, frame set by frame set (no ROS).

Per frame set (:meth:`Tracker.step`): the tracks are moved into the current frame with the ego
motion (``T_now_prev``, 4x4, from tf; ``None`` = unknown: tracked in the ego frame, which
:attr:`Tracker.ego_motion` says), associated with the detections by class and Chamfer distance
(:mod:`.association`, gate ``gate_m``), matched tracks are smoothed (:mod:`.smoothing`), unmatched
detections start tentative tracks, unmatched tracks count a miss. A track is shown once it has
``min_hits`` hits and survives ``max_misses`` frames without a detection (shown while coasting
only when ``coast`` is on, its score scaled by ``coast_score_scale`` per miss); a track whose
points lie mostly outside the field of view (the model's x/y range) is not shown, one wholly
outside is ended. Track ids start at 1 and are never reused in a run (0 means untracked).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from maptr_ros.elements import MapElement
from maptr_ros.geometry import transform_points

from .association import associate, chamfer_matrix, cost_matrix, resample_polyline
from .smoothing import smooth_points


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings (the node's ``track_*`` parameters).

    Attributes:
        gate_m: largest Chamfer distance (m) of a track-detection match.
        min_hits: hits before a track is shown (1 = at once).
        max_misses: frames a track survives without a detection.
        smoothing: weight of the new detection per point (1 = no smoothing).
        coast: show confirmed tracks while they coast (missed, within ``max_misses``).
        coast_score_scale: score factor per missed frame of a coasting track.
        fov: (x_min, y_min, x_max, y_max) of the field of view in the tracking frame (None: no
            field-of-view test).
        min_inside: share of a track's points inside the field of view for it to be shown.
        merge_m: two tracks of a class closer than this (Chamfer, m) are one element seen twice
            (a duplicate detection): the younger one ends (0 = never).
    """

    gate_m: float = 1.5
    min_hits: int = 2
    max_misses: int = 3
    smoothing: float = 0.25
    coast: bool = True
    coast_score_scale: float = 0.5
    fov: tuple | None = None
    min_inside: float = 0.5
    merge_m: float = 1.0


@dataclass
class Track:
    """One tracked element: its id, the element (points in the current tracking frame, smoothed),
    hits (frames with a detection), age (frames since birth) and misses in a row."""

    track_id: int
    element: MapElement
    hits: int = 1
    age: int = 1
    misses: int = 0
    confirmed: bool = False  # has been shown (min_hits reached)
    samples: np.ndarray = field(default=None, repr=False)  # (RESAMPLE_POINTS, 3) for the cost

    def __post_init__(self):
        if self.samples is None:
            self.resample()

    def resample(self) -> None:
        self.samples = resample_polyline(self.element.points, closed=self.element.closed)


def inside_share(points: np.ndarray, fov) -> float:
    """Share of the points (P, >=2) inside the box (x_min, y_min, x_max, y_max)."""
    if fov is None or not len(points):
        return 1.0
    x0, y0, x1, y1 = fov
    inside = (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)
    return float(inside.mean())


class Tracker:
    """Tracks of map elements (see the module docstring)."""

    def __init__(self, config: TrackerConfig | None = None):
        self.cfg = config or TrackerConfig()
        self.tracks: list[Track] = []
        self.next_id = 1
        self.ego_motion = True  # False: the last step had tracks but no ego motion
        self.frames = 0

    def reset(self) -> None:
        """Forget every track (after a time jump); ids keep counting (never reused)."""
        self.tracks = []

    def _move(self, motion) -> None:
        for t in self.tracks:
            t.element = t.element.moved(motion)
            t.samples = transform_points(motion, t.samples)

    def step(self, detections: list[MapElement], motion=None) -> list[MapElement]:
        """One frame set: detections (points (P, 3) in the tracking frame) -> the shown elements,
        ``instance_id`` = track id, ``hits`` / ``age`` set; detections' order, then coasting tracks.

        Args:
            detections: this frame's elements.
            motion: (4, 4) ``T_now_prev`` moving last frame's tracking frame into this one (None:
                unknown, the tracks stay where they were in the ego frame).
        """
        cfg = self.cfg
        self.frames += 1
        self.ego_motion = motion is not None or not self.tracks  # of this step
        if motion is not None:
            self._move(np.asarray(motion, dtype=np.float64))
        det_samples = [resample_polyline(d.points, closed=d.closed) for d in detections]
        cost = cost_matrix(
            [t.samples for t in self.tracks],
            [t.element.class_id for t in self.tracks],
            det_samples,
            [d.class_id for d in detections],
        )
        matches, lost, born = associate(cost, cfg.gate_m)
        shown: dict[int, MapElement] = {}
        for ti, di in matches:
            t, d = self.tracks[ti], detections[di]
            pts = smooth_points(d.points, t.element.points, cfg.smoothing, d.closed)
            t.element = replace(d, points=pts)
            t.resample()
            t.hits, t.age, t.misses = t.hits + 1, t.age + 1, 0
            t.confirmed = t.confirmed or t.hits >= cfg.min_hits
            if t.confirmed and inside_share(pts, cfg.fov) >= cfg.min_inside:
                shown[di] = self._out(t, t.element.score)
        coasting = []
        for ti in lost:
            t = self.tracks[ti]
            t.age, t.misses = t.age + 1, t.misses + 1
            share = inside_share(t.element.points, cfg.fov)
            if t.misses > cfg.max_misses or share == 0.0 or not t.confirmed and t.misses > 0:
                t.misses = -1  # ended
                continue
            if cfg.coast and share >= cfg.min_inside:
                coasting.append(self._out(t, t.element.score * cfg.coast_score_scale**t.misses))
        self.tracks = [t for t in self.tracks if t.misses >= 0]
        for di in born:
            d = detections[di]
            t = Track(self.next_id, replace(d, points=np.asarray(d.points, dtype=np.float64).copy()))
            self.next_id += 1
            t.confirmed = cfg.min_hits <= 1
            self.tracks.append(t)
            if t.confirmed and inside_share(d.points, cfg.fov) >= cfg.min_inside:
                shown[di] = self._out(t, d.score)
        ended = self._merge_duplicates()
        shown = {i: e for i, e in shown.items() if e.instance_id not in ended}
        coasting = [e for e in coasting if e.instance_id not in ended]
        return [shown[i] for i in sorted(shown)] + coasting

    def _merge_duplicates(self) -> set:
        """End the younger of two tracks of one class within ``merge_m``; returns the ended ids."""
        if self.cfg.merge_m <= 0.0 or len(self.tracks) < 2:
            return set()
        order = sorted(self.tracks, key=lambda t: (-t.hits, t.track_id))  # most seen first
        classes = np.array([t.element.class_id for t in order])
        samples = np.stack([t.samples for t in order])
        close = (classes[:, None] == classes[None, :]) & (chamfer_matrix(samples, samples) < self.cfg.merge_m)
        kept, ended = [], set()
        for i, t in enumerate(order):
            if close[i, kept].any():
                ended.add(t.track_id)
            else:
                kept.append(i)
        self.tracks = [t for t in self.tracks if t.track_id not in ended]
        return ended

    @staticmethod
    def _out(t: Track, score: float) -> MapElement:
        return replace(
            t.element,
            points=t.element.points.copy(),
            score=float(score),
            instance_id=t.track_id,
            hits=t.hits,
            age=t.age,
        )
