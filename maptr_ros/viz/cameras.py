"""Map elements (lidar frame) projected onto the camera images."""

from __future__ import annotations

import cv2
import numpy as np

from ..data.dense_gt import resample_by_step
from ..elements import MapElement
from ..geometry import lidar2img
from ..vocabulary import class_color_bgr

NEAR_Z = 0.2  # metres in front of the camera


def project_polyline(pts: np.ndarray, proj: np.ndarray, ground_z: float | None = None) -> list:
    """Visible runs (list of (k, 2) pixel arrays) of a lidar-frame polyline (n, 2|3) under the
    projection ``proj`` (4, 4); 2-D points (and every point when ``ground_z`` is given) are put at
    height ``ground_z``. The line is densified so that cutting at the near plane stays smooth."""
    pts = np.asarray(pts, np.float64)
    if pts.shape[1] == 2 or ground_z is not None:
        pts = np.c_[pts[:, :2], np.full(len(pts), 0.0 if ground_z is None else ground_z)]
    pts = resample_by_step(pts, 0.5)
    p = np.c_[pts, np.ones(len(pts))] @ proj.T
    vis = p[:, 2] > NEAR_Z
    runs, start = [], None
    for i, v in enumerate(np.append(vis, False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start >= 2:
                runs.append(p[start:i, :2] / p[start:i, 2:3])
            start = None
    return runs


def draw_on_cameras(
    images,
    intrinsics,
    cam2ego,
    lidar2ego,
    elements: list[MapElement],
    thickness: int = 2,
    ground_z: float | None = None,
    planar: bool = True,
) -> list:
    """Copies of ``images`` (list (N) of (H, W, 3) BGR) with ``elements`` (lidar frame) drawn in
    class colours. ``intrinsics`` (N, 3, 3) must belong to the given image size.

    ``planar``: the elements are 2-D map elements (z = 0 in the lidar plane, as 2-D models and
    ground truth give them): they are drawn on the ground, at ``ground_z`` (default: minus the
    lidar's height above the ground, -lidar2ego[2, 3]). ``planar=False``: points are drawn at their
    own z."""
    proj = lidar2img(intrinsics, cam2ego, lidar2ego)
    z = (-float(np.asarray(lidar2ego)[2, 3]) if ground_z is None else ground_z) if planar else None
    out = []
    for k, im in enumerate(images):
        canvas = np.ascontiguousarray(im).copy()
        lim = 4.0 * max(canvas.shape[:2])
        for e in elements:
            for run in project_polyline(e.points, proj[k], z):
                run = np.clip(run, -lim, lim)
                cv2.polylines(
                    canvas,
                    [np.round(run * 16).astype(np.int32)],
                    False,
                    class_color_bgr(e.class_id, e.class_name),
                    thickness,
                    cv2.LINE_AA,
                    shift=4,
                )
        out.append(canvas)
    return out
