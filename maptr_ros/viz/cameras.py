"""Map elements (lidar frame) projected onto the camera images."""

from __future__ import annotations

import cv2
import numpy as np

from ..data.dense_gt import resample_by_step
from .elements import as_elements, class_color

NEAR_Z = 0.2  # metres in front of the camera


def project_polyline(pts: np.ndarray, lidar2img: np.ndarray, ground_z: float) -> list:
    """Visible runs (list of (k,2) pixel arrays) of a lidar-frame polyline (n,2|3); 2-D points are put
    at height ``ground_z``. The line is densified so that cutting at the near plane stays smooth."""
    pts = np.asarray(pts, np.float64)
    if pts.shape[1] == 2:
        pts = np.c_[pts, np.full(len(pts), ground_z)]
    pts = resample_by_step(pts, 0.5)
    p = np.c_[pts, np.ones(len(pts))] @ lidar2img.T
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
    images, intrinsics, cam2ego, lidar2ego, elements, thickness: int = 2, ground_z: float | None = None
) -> list:
    """Copies of ``images`` (list (N) of (H,W,3) BGR) with ``elements`` (see ``as_elements``) drawn in
    class colours. ``intrinsics`` (N,3,3) must belong to the given image size; 2-D element points
    lie on the ground, ``ground_z`` (default: -lidar height above the ground, -lidar2ego[2,3])."""
    from ..data.rig import lidar2img

    proj = lidar2img(intrinsics, cam2ego, lidar2ego)
    z = -float(np.asarray(lidar2ego)[2, 3]) if ground_z is None else ground_z
    elements = as_elements(elements)
    out = []
    for k, im in enumerate(images):
        canvas = np.ascontiguousarray(im).copy()
        lim = 4.0 * max(canvas.shape[:2])
        for e in elements:
            for run in project_polyline(e.pts, proj[k], z):
                run = np.clip(run, -lim, lim)
                cv2.polylines(
                    canvas,
                    [np.round(run * 16).astype(np.int32)],
                    False,
                    class_color(e.cls),
                    thickness,
                    cv2.LINE_AA,
                    shift=4,
                )
        out.append(canvas)
    return out
