"""One picture of a sample: the six cameras with elements projected, next to the BEV panels."""

from __future__ import annotations

import numpy as np

from .bev import draw_bev
from .cameras import draw_on_cameras
from .elements import as_elements
from .tile import side_by_side, tile_cameras


def draw_sample(
    sample: dict,
    pred=None,
    score_threshold: float = 0.3,
    cam_width: int | None = None,
    title: str | None = None,
) -> np.ndarray:
    """BGR picture of a DESIGN.md sample: cameras (2x3, with ``pred`` projected when given, else the
    GT ``vectors``) beside the BEV of GT vs ``pred``. ``cam_width`` resizes each camera image."""
    gt = sample.get("vectors")
    shown = (
        gt
        if pred is None
        else [e for e in as_elements(pred) if e.score is None or e.score >= score_threshold]
    )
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
