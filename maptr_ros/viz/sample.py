"""One picture of a sample: the six cameras with elements projected, next to the BEV panels."""

from __future__ import annotations

import numpy as np

from ..elements import MapElement, elements_from_vectors
from ..vocabulary import DEFAULT_SCORE_THRESHOLD
from .bev import draw_bev
from .cameras import draw_on_cameras
from .tile import side_by_side, tile_cameras


def draw_sample(
    sample: dict,
    pred: list[MapElement] | None = None,
    score_threshold: float = DEFAULT_SCORE_THRESHOLD,
    cam_width: int | None = None,
    title: str | None = None,
) -> np.ndarray:
    """BGR picture of a DESIGN.md sample: cameras (2x3, with ``pred`` (lidar frame, 2-D) projected
    when given, else the GT ``vectors``) beside the BEV of GT vs ``pred``. ``cam_width`` resizes
    each camera image."""
    gt = elements_from_vectors(sample["vectors"]) if sample.get("vectors") is not None else None
    shown = gt if pred is None else [e for e in pred if e.score >= score_threshold]
    cams = draw_on_cameras(
        sample["images"],
        sample["intrinsics"],
        sample["cam2ego"],
        sample["lidar2ego"],
        shown if shown is not None else [],
    )
    grid = tile_cameras(cams, sample["cam_names"], width=cam_width)
    bev = draw_bev(
        gt, pred, score_threshold=score_threshold, title=sample.get("token", "") if title is None else title
    )
    return side_by_side(grid, bev, height=max(grid.shape[0], 480))
