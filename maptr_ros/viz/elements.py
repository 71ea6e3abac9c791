"""Common element form for the pictures, class colours and names."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CLASS_NAMES = ("divider", "ped_crossing", "boundary", "centerline")  # = maptr_ros.model.config.CLASS_NAMES
CLASS_COLORS_BGR = {  # divider orange, ped crossing blue, boundary red, centerline green
    0: (0, 150, 255),
    1: (230, 120, 20),
    2: (40, 40, 220),
    3: (60, 180, 60),
}


@dataclass
class DrawElement:
    """One element to draw: class id, score (None for GT) and points (n,2|3) in the lidar frame."""

    cls: int
    score: float | None
    pts: np.ndarray


def class_color(cls: int) -> tuple:
    return CLASS_COLORS_BGR.get(int(cls), (200, 200, 200))


def as_elements(items) -> list:
    """Normalise GT / predictions to DrawElements. Accepts None, a Prediction-like object (labels,
    scores, pts), or a list of dict(cls, pts[, score]) / (cls, pts) / (cls, score, pts) / objects
    with class_id, score, points (pipeline Elements)."""
    if items is None:
        return []
    if hasattr(items, "labels") and hasattr(items, "scores") and hasattr(items, "pts"):
        return [
            DrawElement(int(c), float(s), np.asarray(p, np.float64))
            for c, s, p in zip(items.labels, items.scores, items.pts)
        ]
    out = []
    for it in items:
        if isinstance(it, DrawElement):
            out.append(it)
        elif isinstance(it, dict):
            out.append(DrawElement(int(it["cls"]), it.get("score"), np.asarray(it["pts"], np.float64)))
        elif hasattr(it, "class_id") and hasattr(it, "points"):
            out.append(DrawElement(int(it.class_id), float(it.score), np.asarray(it.points, np.float64)))
        elif len(it) == 2:
            out.append(DrawElement(int(it[0]), None, np.asarray(it[1], np.float64)))
        elif len(it) == 3:
            out.append(DrawElement(int(it[0]), float(it[1]), np.asarray(it[2], np.float64)))
        else:
            raise ValueError(
                f"cannot draw element {type(it).__name__} of length {len(it)}: expected "
                "dict(cls, pts), (cls, pts) or (cls, score, pts)"
            )
    return out
