"""Polyline helpers of the lane derivation: resampling, tangents, ray casts against segments.

Points are (N, 3) metres; every test is planar (x, y), z is carried along.
"""

from __future__ import annotations

import numpy as np

_RAY_CHUNK = 256


def as_points3(points) -> np.ndarray:
    """(N, 2|3) -> (N, 3) float64."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"polyline points must be (N, 2) or (N, 3), got {p.shape}")
    return p if p.shape[1] == 3 else np.concatenate([p, np.zeros((len(p), 1))], axis=1)


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """(N,) cumulative planar arc length of (N, >=2) points."""
    seg = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample(points, step: float) -> np.ndarray:
    """(N, 3) polyline -> (M, 3) points every ~``step`` metres of planar arc length, both ends kept
    (M >= 2 for a line longer than zero)."""
    p = as_points3(points)
    cum = arc_lengths(p)
    if len(p) < 2 or cum[-1] <= 1e-9:
        return p[:1].copy()
    n = max(2, int(np.ceil(cum[-1] / step)) + 1)
    t = np.linspace(0.0, cum[-1], n)
    keep = np.concatenate([[True], np.diff(cum) > 1e-12])
    cum, p = cum[keep], p[keep]
    return np.stack([np.interp(t, cum, p[:, k]) for k in range(3)], axis=1)


def tangents(points: np.ndarray) -> np.ndarray:
    """(N, 2) unit planar tangents (central differences; ends one-sided) of (N >= 2, 3) points."""
    p = points[:, :2]
    d = np.empty_like(p)
    d[1:-1] = p[2:] - p[:-2]
    d[0] = p[1] - p[0]
    d[-1] = p[-1] - p[-2]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.maximum(n, 1e-12)


def left_normals(t: np.ndarray) -> np.ndarray:
    """(N, 2) unit normals to the left of tangents (N, 2)."""
    return np.stack([-t[:, 1], t[:, 0]], axis=1)


def segments(lines) -> tuple:
    """Segments of polylines: (a (S, 3), b (S, 3), owner (S,) index into ``lines``)."""
    a, b, owner = [], [], []
    for i, p in enumerate(lines):
        if len(p) >= 2:
            a.append(p[:-1])
            b.append(p[1:])
            owner.append(np.full(len(p) - 1, i))
    if not a:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    return np.concatenate(a), np.concatenate(b), np.concatenate(owner)


def cast_rays(origins, directions, seg_a, seg_b, max_dist: float, skip=None) -> tuple:
    """First hits of rays against segments.

    origins (R, 2|3), directions (R, 2) unit, segments ``seg_a`` / ``seg_b`` (S, 3); a ray hits at
    distance t in (1e-6, ``max_dist``]. ``skip`` (R, S) bool: pairs that never count (e.g. a line
    against itself). Returns (distance (R,) inf where none, segment index (R,) -1 where none,
    hit point (R, 3) with z interpolated along the segment, nan where none).
    """
    o = np.asarray(origins, dtype=np.float64)[:, :2]
    d = np.asarray(directions, dtype=np.float64)
    r = len(o)
    dist = np.full(r, np.inf)
    index = np.full(r, -1, dtype=np.int64)
    hit = np.full((r, 3), np.nan)
    if r == 0 or len(seg_a) == 0:
        return dist, index, hit
    e = (seg_b - seg_a)[:, :2]  # (S, 2)
    for c0 in range(0, r, _RAY_CHUNK):
        c1 = min(c0 + _RAY_CHUNK, r)
        oc, dc = o[c0:c1, None, :], d[c0:c1, None, :]
        w = seg_a[None, :, :2] - oc  # (C, S, 2)
        den = dc[..., 0] * e[None, :, 1] - dc[..., 1] * e[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / den
            u = (w[..., 0] * dc[..., 1] - w[..., 1] * dc[..., 0]) / den
        ok = (np.abs(den) > 1e-12) & (t > 1e-6) & (t <= max_dist) & (u >= 0.0) & (u <= 1.0)
        if skip is not None:
            ok &= ~skip[c0:c1]
        t = np.where(ok, t, np.inf)
        j = np.argmin(t, axis=1)
        tj = t[np.arange(c1 - c0), j]
        found = np.isfinite(tj)
        dist[c0:c1] = tj
        index[c0:c1] = np.where(found, j, -1)
        uj = u[np.arange(c1 - c0), j]
        pts = seg_a[j] + uj[:, None] * (seg_b[j] - seg_a[j])
        hit[c0:c1] = np.where(found[:, None], pts, np.nan)
    return dist, index, hit


def runs(mask: np.ndarray, max_gap: int = 1) -> list:
    """Index runs [(k0, k1)] (inclusive) of True in ``mask``, bridging gaps of up to ``max_gap``."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    out, start, prev = [], idx[0], idx[0]
    for k in idx[1:]:
        if k - prev > max_gap + 1:
            out.append((int(start), int(prev)))
            start = k
        prev = k
    out.append((int(start), int(prev)))
    return out


def distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(P,) planar distance of each of ``points`` (P, >=2) to the polyline ``line`` (L >= 2, >=2)."""
    a, b = line[:-1, :2], line[1:, :2]
    ab = b - a
    den = np.maximum((ab * ab).sum(axis=1), 1e-12)
    rel = points[:, None, :2] - a[None]
    t = np.clip((rel * ab[None]).sum(axis=2) / den[None], 0.0, 1.0)
    return np.linalg.norm(a[None] + t[..., None] * ab[None] - points[:, None, :2], axis=2).min(axis=1)


def project_arc(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """(P,) planar arc length along ``line`` (L >= 2, 3) of the nearest point to each of ``points``."""
    a, b = line[:-1, :2], line[1:, :2]
    ab = b - a
    den = np.maximum((ab * ab).sum(axis=1), 1e-12)
    rel = points[:, None, :2] - a[None]
    t = np.clip((rel * ab[None]).sum(axis=2) / den[None], 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    k = np.argmin(np.linalg.norm(q - points[:, None, :2], axis=2), axis=1)
    cum = arc_lengths(line)
    return cum[k] + t[np.arange(len(points)), k] * np.sqrt(den[k])
