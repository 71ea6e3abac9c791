"""Associating tracks with detections: same class, symmetric Chamfer distance, a gate, and one
bipartite assignment (:func:`scipy.optimize.linear_sum_assignment`)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

RESAMPLE_POINTS = 20
"""Points per polyline for the Chamfer cost (the model's own point count)."""


def resample_polyline(points, num: int = RESAMPLE_POINTS, closed: bool = False) -> np.ndarray:
    """(P, D) polyline -> (num, D) points equally spaced by arc length (first and last kept; a
    ``closed`` ring gets its closing segment walked too, its first point repeated at the end)."""
    pts = np.asarray(points, dtype=np.float64)
    if closed and len(pts) > 2 and not np.allclose(pts[0], pts[-1]):
        pts = np.concatenate([pts, pts[:1]])
    if len(pts) < 2:
        return np.repeat(pts[:1], num, axis=0)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if cum[-1] <= 0.0:
        return np.repeat(pts[:1], num, axis=0)
    targets = np.linspace(0.0, cum[-1], num)
    return np.stack([np.interp(targets, cum, pts[:, d]) for d in range(pts.shape[1])], axis=1)


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance of two point sets (A, D), (B, D): the mean of the two directed
    mean nearest-point distances (metres), in the x/y plane."""
    d = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=2)
    return 0.5 * float(d.min(axis=1).mean() + d.min(axis=0).mean())


def chamfer_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Symmetric Chamfer distances (as :func:`chamfer`) of every pair of two stacks of point sets
    (A, P, D) and (B, Q, D) -> (A, B): squared distances of all points at once from one matrix
    product, the square root only of the nearest ones."""
    na, p = a.shape[:2]
    nb, q = b.shape[:2]
    x = a[..., :2].reshape(na * p, 2)
    y = b[..., :2].reshape(nb * q, 2)
    d2 = (x * x).sum(1)[:, None] + (y * y).sum(1)[None, :] - 2.0 * (x @ y.T)
    d2 = np.maximum(d2, 0.0).reshape(na, p, nb, q)
    a_to_b = np.sqrt(d2.min(axis=3)).mean(axis=1)  # (A, B)
    b_to_a = np.sqrt(d2.min(axis=1)).mean(axis=2)  # (A, B)
    return 0.5 * (a_to_b + b_to_a)


def cost_matrix(track_points, track_classes, det_points, det_classes) -> np.ndarray:
    """(T, D) Chamfer costs between resampled tracks and detections; ``inf`` across classes.

    Args:
        track_points, det_points: lists of (P, 3) resampled polylines (P equal for all).
        track_classes, det_classes: class ids of each.
    """
    cost = np.full((len(track_points), len(det_points)), np.inf)
    if not len(track_points) or not len(det_points):
        return cost
    same = np.asarray(track_classes)[:, None] == np.asarray(det_classes)[None, :]
    if same.any():
        cost[same] = chamfer_matrix(np.stack(track_points), np.stack(det_points))[same]
    return cost


def associate(cost: np.ndarray, gate: float) -> tuple[list, list, list]:
    """Gated bipartite assignment of a (T, D) cost matrix.

    Returns:
        (matches [(track index, detection index)], unmatched track indices, unmatched detection
        indices); a pair costing more than ``gate`` (or ``inf``) is never a match.
    """
    n_t, n_d = cost.shape
    matches = []
    if n_t and n_d:
        big = 1e6 + gate
        rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, big))
        matches = [(int(r), int(c)) for r, c in zip(rows, cols) if cost[r, c] <= gate]
    mt = {m[0] for m in matches}
    md = {m[1] for m in matches}
    return matches, [i for i in range(n_t) if i not in mt], [j for j in range(n_d) if j not in md]
