"""Stable ground-truth instance ids across the frames of a drive.

The map's vectors are cut anew by every frame's patch (:mod:`.map_gt`), so a divider seen in two
frames is two clipped pieces of one global line. :class:`GtIdentities` gives the pieces of one
element the same id, frame after frame, for any source (the synthetic world, nuScenes): each
vector is moved back into global coordinates and paired with the elements seen so far (same class)
by overlap: the larger of the shares of either one's points (resampled every
:data:`SAMPLE_STEP_M`) that lie within :data:`OVERLAP_TOL_M` of the other. A pair overlapping at
least :data:`MIN_OVERLAP` is eligible; one bipartite assignment per frame
(:func:`scipy.optimize.linear_sum_assignment`) keeps ids one-to-one within a frame. An element
without a partner gets the next id (from 1; never reused). The map is static and the poses exact,
so pieces of the same element overlap to within rounding; distinct elements of a class are metres
apart. (MapTracker's consistent ground truth, Chen et al. 2024, is built the same way: by
tracking the per-frame vectors.)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

OVERLAP_TOL_M = 0.3
MIN_OVERLAP = 0.5
SAMPLE_STEP_M = 0.5
_MAX_SAMPLES = 400


def _resample(pts: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    n = int(min(_MAX_SAMPLES, max(2, math.ceil(cum[-1] / SAMPLE_STEP_M) + 1)))
    t = np.linspace(0.0, cum[-1], n)
    return np.stack([np.interp(t, cum, pts[:, 0]), np.interp(t, cum, pts[:, 1])], axis=1)


def _point_line_distance(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(P,) distance of each point (P, 2) to the polyline (L, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    denom = np.maximum((ab * ab).sum(axis=1), 1e-12)
    t = np.clip(((points[:, None] - a[None]) * ab[None]).sum(axis=2) / denom[None], 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(q - points[:, None], axis=2).min(axis=1)


def overlap(a: np.ndarray, b: np.ndarray, tol: float = OVERLAP_TOL_M) -> float:
    """max(share of a's samples within ``tol`` of b, share of b's within ``tol`` of a)."""
    if (
        a[:, 0].min() > b[:, 0].max() + tol
        or b[:, 0].min() > a[:, 0].max() + tol
        or a[:, 1].min() > b[:, 1].max() + tol
        or b[:, 1].min() > a[:, 1].max() + tol
    ):
        return 0.0
    return max(
        float((_point_line_distance(a, b) <= tol).mean()), float((_point_line_distance(b, a) <= tol).mean())
    )


def local_to_global(pts, lidar2global) -> np.ndarray:
    """(n, 2) vector points of a frame (the patch's 2-D frame of :mod:`.map_gt`) -> global x/y."""
    from .map_gt import patch_from_lidar2global

    patch = patch_from_lidar2global(lidar2global)
    a = math.radians(patch.angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return np.asarray(pts, dtype=np.float64)[:, :2] @ rot.T + np.array([patch.x, patch.y])


class GtIdentities:
    """Assigns ``instance_id`` to each frame's GT vectors, frame after frame of one drive."""

    def __init__(self):
        self.known: list[tuple[int, int, np.ndarray]] = []  # (id, class, global samples)
        self.next_id = 1

    def assign(self, vectors: list, lidar2global) -> list:
        """Set ``"instance_id"`` of every vector ``{"cls", "pts"}`` of one frame (in place); returns
        ``vectors``."""
        samples = [_resample(local_to_global(v["pts"], lidar2global)) for v in vectors]
        cost = np.full((len(vectors), len(self.known)), 2.0)
        for i, (v, s) in enumerate(zip(vectors, samples)):
            for j, (_, cls, ks) in enumerate(self.known):
                if cls == int(v["cls"]):
                    o = overlap(s, ks)
                    if o >= MIN_OVERLAP:
                        cost[i, j] = 1.0 - o
        taken = {}
        if cost.size:
            for i, j in zip(*linear_sum_assignment(cost)):
                if cost[i, j] <= 1.0 - MIN_OVERLAP:
                    taken[int(i)] = int(j)
        for i, (v, s) in enumerate(zip(vectors, samples)):
            if i in taken:
                j = taken[i]
                ident = self.known[j][0]
                self.known[j] = (ident, int(v["cls"]), s)  # the latest piece stands for the element
            else:
                ident = self.next_id
                self.next_id += 1
                self.known.append((ident, int(v["cls"]), s))
            v["instance_id"] = ident
        return vectors
