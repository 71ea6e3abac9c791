"""Per-point filtering of a matched track on the detection's polyline.

Each point of the new detection is pulled towards its nearest point on the track's polyline
(moved into the current frame): ``p' = p + (1 - alpha) (q - p)``, with ``alpha`` the weight of the
new measurement. The detection keeps its own point order and extent: a centerline keeps its
direction, a polygon whose first point repeats at the end stays closed (both ends move to the same
place), and a line that grows at the edge of the field of view is not pulled back by the track
(points whose nearest track point is a track end are left as measured).
"""

from __future__ import annotations

import numpy as np


def nearest_on_polyline(points: np.ndarray, line: np.ndarray, closed: bool = False) -> tuple:
    """Nearest points on the polyline ``line`` (L, D) of ``points`` (P, D).

    Returns:
        (nearest (P, D), at_end (P,) bool: the nearest point is an end of an open polyline).
    """
    line = np.asarray(line, dtype=np.float64)
    if closed and len(line) > 2 and not np.allclose(line[0], line[-1]):
        line = np.concatenate([line, line[:1]])
    if len(line) < 2:
        return np.repeat(line[:1], len(points), axis=0), np.ones(len(points), dtype=bool)
    a, b = line[:-1], line[1:]  # (S, D)
    ab = b - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
    t = ((points[:, None, :] - a[None]) * ab[None]).sum(axis=2) / denom[None]  # (P, S)
    raw = t
    t = np.clip(t, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]  # (P, S, D)
    d = np.linalg.norm(q - points[:, None, :], axis=2)
    k = d.argmin(axis=1)
    rows = np.arange(len(points))
    nearest = q[rows, k]
    if closed:
        return nearest, np.zeros(len(points), dtype=bool)
    tk = raw[rows, k]  # beyond an end of the line (not at it)
    at_end = ((k == 0) & (tk < -1e-9)) | ((k == len(a) - 1) & (tk > 1.0 + 1e-9))
    return nearest, at_end


def smooth_points(detection: np.ndarray, track: np.ndarray, alpha: float, closed: bool = False) -> np.ndarray:
    """(P, D) detection points filtered against the (moved) track polyline (L, D).

    ``alpha`` in (0, 1]: weight of the measurement (1 = no smoothing)."""
    det = np.asarray(detection, dtype=np.float64)
    if alpha >= 1.0 or len(track) == 0:
        return det.copy()
    nearest, at_end = nearest_on_polyline(det, track, closed)
    out = det + (1.0 - alpha) * (nearest - det)
    out[at_end] = det[at_end]
    return out
