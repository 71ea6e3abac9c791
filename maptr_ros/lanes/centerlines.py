"""Lanes and a lane graph from predicted directed centerlines (4-class models, the paper's
centerline task).

MapTRv2's centerlines are paths through the lane graph: paths that share a lane overlap there and
part where they turn different ways. Each centerline is sampled every ``sample_step`` metres; a
sample belongs, besides its own path, to every other path that runs within ``merge_distance`` of
it in the same direction. Along a path, runs of samples with the same set of paths are its pieces
(runs shorter than 3 samples join the run before); the same set of paths, the n-th time along
each of them, is one lane, drawn from the highest-scoring of those paths. Consecutive pieces of a
path link the lanes (successor / predecessor); a lane without successor whose end lies within
``link_distance`` of the start of a lane without predecessor, heading the same way (within twice
``max_angle_deg``), links to it too.

Borders: rays from the lane's samples to the left and right meet the first divider or road
boundary (within ``max_lane_width``, parallel); the most frequent kind met is the border's kind.
Neighbours: the lane met most often (at least 2 samples and 30 % of them) by rays
``min_lane_width`` .. ``max_lane_width`` to that side, parallel either way (a lane of the other
direction across the centre divider is a neighbour too).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from .borders import Border
from .config import LaneConfig
from .lane import KIND_UNKNOWN, Lane, change_across
from .polylines import as_points3, cast_rays, left_normals, resample, runs, segments, tangents

_MIN_RUN = 3
_MIN_BORDER_OFFSET = 0.3


@dataclass
class Centerline:
    """One directed centerline: points (N, 3) in driving direction, ``score``, ``instance_id``."""

    points: np.ndarray
    score: float = 1.0
    instance_id: int = 0


def centerlines_from_elements(elements, min_score: float = 0.0) -> list[Centerline]:
    """The centerline elements of ``elements`` as :class:`Centerline`."""
    return [
        Centerline(as_points3(e.points), float(e.score), int(e.instance_id))
        for e in elements
        if e.class_name == "centerline" and e.score >= min_score and len(e.points) >= 2
    ]


def _near(points, tans, line, line_tans, tol: float, cos_max: float) -> np.ndarray:
    """(K,) bool: each sample within ``tol`` of ``line``'s segments, the nearest running its way."""
    a, b = line[:-1, :2], line[1:, :2]
    ab = b - a
    den = np.maximum((ab * ab).sum(axis=1), 1e-12)
    rel = points[:, None, :2] - a[None]
    t = np.clip((rel * ab[None]).sum(axis=2) / den[None], 0.0, 1.0)
    dist = np.linalg.norm(a[None] + t[..., None] * ab[None] - points[:, None, :2], axis=2)
    k = np.argmin(dist, axis=1)
    seg_t = ab[k] / np.sqrt(den[k])[:, None]
    return (dist[np.arange(len(points)), k] <= tol) & ((tans * seg_t).sum(axis=1) >= cos_max)


def _membership(samples, tans, cfg: LaneConfig) -> list:
    """Per path: (K,) list of frozensets of the paths (itself included) each sample belongs to."""
    cos_max = np.cos(np.radians(cfg.max_angle_deg))
    out = []
    for i, (p, t) in enumerate(zip(samples, tans)):
        near = [
            _near(p, t, samples[j], tans[j], cfg.merge_distance, cos_max) if j != i else np.ones(len(p), bool)
            for j in range(len(samples))
        ]
        out.append([frozenset(j for j in range(len(samples)) if near[j][k]) for k in range(len(p))])
    return out


def _pieces(members: list) -> list:
    """[(k0, k1, set)] runs of equal sets along one path, runs under ``_MIN_RUN`` samples joined to
    the run before (the first to the one after)."""
    out = []
    for k, s in enumerate(members):
        if out and out[-1][2] == s:
            out[-1][1] = k
        else:
            out.append([k, k, s])
    merged: list = []
    for piece in out:
        if merged and piece[1] - piece[0] + 1 < _MIN_RUN:
            merged[-1][1] = piece[1]
        elif merged and merged[-1][1] - merged[-1][0] + 1 < _MIN_RUN:
            merged[-1][1], merged[-1][2] = piece[1], piece[2]
        else:
            merged.append(piece)
    joined: list = []
    for piece in merged:  # neighbours that became equal
        if joined and joined[-1][2] == piece[2]:
            joined[-1][1] = piece[1]
        else:
            joined.append(piece)
    return [tuple(p) for p in joined]


@dataclass
class CenterlineLanes:
    """Lanes from centerlines and, per lane, the instance ids of the paths it is part of (for ids;
    empty where any is untracked)."""

    lanes: list
    members: list


def lanes_from_centerlines(
    centerlines: list[Centerline], borders: list[Border], cfg: LaneConfig
) -> CenterlineLanes:
    """Lanes (ids 1..n), their graph links, borders and neighbours (see the module docstring)."""
    cfg.check()
    order = sorted(range(len(centerlines)), key=lambda i: -centerlines[i].score)
    samples = [resample(centerlines[i].points, cfg.sample_step) for i in order]
    keep = [k for k, s in enumerate(samples) if len(s) >= 2]
    samples = [samples[k] for k in keep]
    paths = [centerlines[order[k]] for k in keep]
    tans = [tangents(s) for s in samples]
    members = _membership(samples, tans, cfg)
    keys, geometry, key_score, key_members, edges = [], {}, {}, {}, set()
    for i, m in enumerate(members):
        seen: Counter = Counter()
        previous = None
        for k0, k1, s in _pieces(m):
            key = (s, seen[s])
            seen[s] += 1
            if key not in geometry:  # paths are in descending score: the first is the best
                geometry[key] = samples[i][max(k0 - 1, 0) : k1 + 1]
                key_score[key] = paths[i].score
                key_members[key] = s
                keys.append(key)
            if previous is not None and previous != key:
                edges.add((previous, key))
            previous = key
    index = {key: n for n, key in enumerate(keys)}
    lanes = [
        Lane(id=n + 1, centerline=geometry[key], confidence=float(key_score[key]), directed=True)
        for n, key in enumerate(keys)
    ]
    for a, b in edges:
        lanes[index[a]].successors.append(index[b] + 1)
        lanes[index[b]].predecessors.append(index[a] + 1)
    _link_ends(lanes, cfg)
    _attach_borders(lanes, borders, cfg)
    _link_neighbours(lanes, cfg)
    ids_of = [
        tuple(sorted(paths[j].instance_id for j in key_members[key]))
        if all(paths[j].instance_id > 0 for j in key_members[key])
        else ()
        for key in keys
    ]
    for lane in lanes:
        lane.successors.sort()
        lane.predecessors.sort()
    return CenterlineLanes(lanes, ids_of)


def _link_ends(lanes: list[Lane], cfg: LaneConfig) -> None:
    cos_max = np.cos(np.radians(min(2 * cfg.max_angle_deg, 89.0)))
    for a in lanes:
        if a.successors or len(a.centerline) < 2:
            continue
        ta = tangents(a.centerline)[-1]
        best, best_d = None, cfg.link_distance
        for b in lanes:
            if b is a or b.predecessors or len(b.centerline) < 2:
                continue
            d = float(np.linalg.norm(b.centerline[0, :2] - a.centerline[-1, :2]))
            if d <= best_d and float(ta @ tangents(b.centerline)[0]) >= cos_max:
                best, best_d = b, d
        if best is not None:
            a.successors.append(best.id)
            best.predecessors.append(a.id)


def _attach_borders(lanes: list[Lane], borders: list[Border], cfg: LaneConfig) -> None:
    lines = [resample(b.points, cfg.sample_step) for b in borders]
    seg_a, seg_b, owner = segments([l if len(l) >= 2 else l[:0] for l in lines])
    seg_dir = (seg_b - seg_a)[:, :2]
    seg_dir /= np.maximum(np.linalg.norm(seg_dir, axis=1, keepdims=True), 1e-12)
    cos_max = np.cos(np.radians(cfg.max_angle_deg))
    for lane in lanes:
        c = lane.centerline
        t = tangents(c)
        n = left_normals(t)
        dists = {}
        for side, sign in (("left", 1.0), ("right", -1.0)):
            dist, index, hit = cast_rays(c, sign * n, seg_a, seg_b, cfg.max_lane_width)
            ok = (index >= 0) & (dist >= _MIN_BORDER_OFFSET)
            ok &= np.abs((t * seg_dir[np.maximum(index, 0)]).sum(axis=1)) >= cos_max
            kind = KIND_UNKNOWN
            if ok.any():
                kind = Counter(borders[owner[j]].kind for j in index[ok]).most_common(1)[0][0]
            setattr(lane, f"{side}_border", hit[ok])
            setattr(lane, f"{side}_kind", kind)
            setattr(lane, f"{side}_change", change_across(kind) if ok.any() else change_across(KIND_UNKNOWN))
            dists[side] = np.where(ok, dist, np.nan)
        both = np.isfinite(dists["left"]) & np.isfinite(dists["right"])
        lane.width = float(np.median(dists["left"][both] + dists["right"][both])) if both.any() else 0.0


def _link_neighbours(lanes: list[Lane], cfg: LaneConfig) -> None:
    lines = [lane.centerline for lane in lanes]
    seg_a, seg_b, owner = segments(lines)
    seg_dir = (seg_b - seg_a)[:, :2]
    seg_dir /= np.maximum(np.linalg.norm(seg_dir, axis=1, keepdims=True), 1e-12)
    cos_max = np.cos(np.radians(cfg.max_angle_deg))
    for a, lane in enumerate(lanes):
        c = lane.centerline
        t = tangents(c)
        n = left_normals(t)
        skip = np.broadcast_to(owner[None, :] == a, (len(c), len(owner)))
        for side, sign in (("left", 1.0), ("right", -1.0)):
            dist, index, _ = cast_rays(c, sign * n, seg_a, seg_b, cfg.max_lane_width, skip)
            ok = (index >= 0) & (dist >= cfg.min_lane_width)
            ok &= np.abs((t * seg_dir[np.maximum(index, 0)]).sum(axis=1)) >= cos_max
            if not ok.any():
                continue
            other, count = Counter(owner[index[ok]]).most_common(1)[0]
            if count >= max(2, 0.3 * len(c)) and max(r[1] - r[0] + 1 for r in runs(ok)) >= 2:
                setattr(lane, f"{side}_neighbor", lanes[int(other)].id)
