"""One map-element type from the pipeline to the messages, the pictures and the metric.

A :class:`MapElement` is a class (id and name), a score (1.0 for ground truth), points (P, 3)
metres in some frame (the lidar frame out of the pipeline), whether the points form a closed
polygon or a directed line, and a track / instance id (0 = none). Converters from the other shapes
that occur (a sample's GT ``vectors``, a decoded ``Prediction``) live here, so nothing else needs
duck typing.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .geometry import transform_points
from .vocabulary import CLASS_NAMES, class_name, is_closed, is_directed


def _as_points3(points) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"element points must be (P, 2) or (P, 3), got {pts.shape}")
    if pts.shape[1] == 2:
        pts = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
    return pts


@dataclass
class MapElement:
    """One map element.

    Attributes:
        class_id: index into the model's class names.
        class_name: e.g. ``"divider"``.
        score: confidence in [0, 1] (1.0 for ground truth).
        points: (P, 3) float64 metres (z = 0 in the lidar frame for 2-D models).
        closed: the points form a polygon (ped crossings).
        directed: the point order is the driving direction (centerlines).
        instance_id: track / ground-truth instance id, 0 = none.
        hits: frames the track was detected in (0 = untracked).
        age: frames since the track's birth (0 = untracked).
    """

    class_id: int
    class_name: str
    score: float
    points: np.ndarray
    closed: bool
    directed: bool
    instance_id: int = 0
    hits: int = 0
    age: int = 0

    @classmethod
    def make(cls, class_id: int, points, score: float = 1.0, class_names=CLASS_NAMES, instance_id: int = 0):
        """An element of class ``class_id`` (shape flags from the vocabulary); points (P, 2|3)."""
        name = class_name(class_id, class_names)
        return cls(
            int(class_id),
            name,
            float(score),
            _as_points3(points),
            is_closed(name),
            is_directed(name),
            int(instance_id),
        )

    def moved(self, matrix) -> MapElement:
        """A copy with the points moved by a 4x4 transform."""
        return replace(self, points=transform_points(matrix, self.points))


def transform_elements(matrix, elements) -> list[MapElement]:
    """Copies of ``elements`` with their points moved by the 4x4 ``matrix``."""
    return [e.moved(matrix) for e in elements]


def elements_from_vectors(vectors, class_names=CLASS_NAMES) -> list[MapElement]:
    """A sample's ground truth ``[{"cls": int, "pts": (n, 2|3)[, "instance_id": int]}]`` -> elements
    (score 1.0); classes outside ``class_names`` are left out."""
    return [
        MapElement.make(int(v["cls"]), v["pts"], 1.0, class_names, int(v.get("instance_id", 0)))
        for v in vectors
        if 0 <= int(v["cls"]) < len(class_names)
    ]


def elements_from_prediction(pred, class_names=CLASS_NAMES) -> list[MapElement]:
    """A decoded ``Prediction`` (labels (K,), scores (K,), pts (K, P, 2|3), numpy or torch)
    -> elements, in its order."""

    def arr(x, dtype):
        return np.asarray(x.detach().cpu() if hasattr(x, "detach") else x, dtype=dtype)

    labels, scores, pts = arr(pred.labels, np.int64), arr(pred.scores, np.float64), arr(pred.pts, np.float64)
    if pts.ndim == 3 and pts.shape[-1] == 2:  # 3-D at once: one by one it cost more than the decode
        pts = np.concatenate([pts, np.zeros(pts.shape[:2] + (1,))], axis=2)
    return [MapElement.make(c, p, s, class_names) for c, s, p in zip(labels.tolist(), scores.tolist(), pts)]
