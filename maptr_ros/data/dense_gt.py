"""Dense ground truth of the auxiliary losses: BEV and PV line masks, as the official code draws
them (github.com/hustvl/MapTR, branch maptrv2, commit e03f097:
``projects/mmdet3d_plugin/datasets/nuscenes_offlinemap_dataset.py``, the BEV and PV mask targets).

Both take the DESIGN.md ``vectors`` (list of dict(cls, pts (n,2)) in the lidar frame, metres;
(cls, pts) tuples work too); all classes go into one channel.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..vocabulary import PC_RANGE, PV_GROUND_Z

PV_NUM_POINTS = 200


def _points(vec) -> np.ndarray:
    """Points (n,2) of a vector given as dict(cls, pts), a (cls, pts) tuple or a bare (n,2) array."""
    if isinstance(vec, dict):
        vec = vec["pts"]
    elif isinstance(vec, tuple) and len(vec) in (2, 3):
        vec = vec[-1]
    pts = np.asarray(vec, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 2:
        raise ValueError(f"a vector's points must be (n, 2|3), got shape {pts.shape}")
    return pts[:, :2]


def resample_by_arc_length(pts: np.ndarray, num: int) -> np.ndarray:
    """``num`` points (num,D) equally spaced in arc length (over the first two coordinates) along the
    polyline ``pts`` (n,D), ends included (what shapely ``interpolate`` at ``linspace(0, length, num)``
    gives for D = 2)."""
    pts = np.asarray(pts, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], num)
    return np.stack([np.interp(t, s, pts[:, k]) for k in range(pts.shape[1])], axis=1)


def resample_by_step(pts: np.ndarray, step: float) -> np.ndarray:
    """The polyline ``pts`` (n,D) resampled at a constant spacing of at most ``step`` (ends kept)."""
    pts = np.asarray(pts, dtype=np.float64)
    length = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1).sum()
    return resample_by_arc_length(pts, max(int(np.ceil(length / step)), 1) + 1)


def bev_mask(
    vectors, bev_h: int = 200, bev_w: int = 100, pc_range=PC_RANGE, thickness: int = 3
) -> np.ndarray:
    """(1, bev_h, bev_w) uint8 mask: every vector drawn as an open polyline of ``thickness`` px.

    Pixel mapping (the official one, generalised): ``col = (x - x_min) * bev_w / (x_max - x_min)``,
    ``row = (y - y_min) * bev_h / (y_max - y_min)``, truncated to int32 (row = y, col = x; for the
    default range: ``x*100/30 + 50``, ``y*200/60 + 100``)."""
    x0, y0, _, x1, y1, _ = pc_range
    mask = np.zeros((bev_h, bev_w), np.uint8)
    for vec in vectors:
        pts = _points(vec)
        if len(pts) < 2:
            continue
        px = np.stack([(pts[:, 0] - x0) * bev_w / (x1 - x0), (pts[:, 1] - y0) * bev_h / (y1 - y0)], axis=1)
        cv2.polylines(mask, [px.astype(np.int32)], False, 1, thickness=thickness)
    return mask[None]


def pv_mask(
    vectors,
    lidar2img: np.ndarray,
    feat_h: int,
    feat_w: int,
    downsample: float,
    thickness: int = 1,
    z: float = PV_GROUND_Z,
    num_points: int = PV_NUM_POINTS,
) -> np.ndarray:
    """(N, 1, feat_h, feat_w) uint8 perspective masks on the stride-``downsample`` feature maps.

    Each vector is resampled to ``num_points`` arc-length points at height ``z`` (lidar frame),
    projected with ``diag(1/ds, 1/ds, 1, 1) @ lidar2img[n]`` (``lidar2img`` (N,4,4) for the image the
    network sees, resize included: see ``maptr_ros.data.rig.lidar2img``), points with depth <= 0
    dropped, and the rest drawn as a polyline of ``thickness`` px."""
    lidar2img = np.asarray(lidar2img, dtype=np.float64)
    if lidar2img.ndim != 3 or lidar2img.shape[1:] != (4, 4):
        raise ValueError(f"lidar2img must be (N, 4, 4), got {lidar2img.shape}")
    n_cam = lidar2img.shape[0]
    scale = np.diag([1.0 / downsample, 1.0 / downsample, 1.0, 1.0])
    proj = scale[None] @ lidar2img
    masks = np.zeros((n_cam, 1, feat_h, feat_w), np.uint8)
    for vec in vectors:
        pts = _points(vec)
        if len(pts) < 2:
            continue
        xy = resample_by_arc_length(pts, num_points)
        hom = np.c_[xy, np.full(num_points, z), np.ones(num_points)]
        for k in range(n_cam):
            p = hom @ proj[k].T
            keep = p[:, 2] > 0
            if keep.sum() < 2:
                continue
            uv = p[keep, :2] / p[keep, 2:3]
            canvas = masks[k, 0]
            cv2.polylines(canvas, [uv.astype(np.int32)], False, 1, thickness=thickness)
    return masks
