"""Lanes between consecutive borders (dividers and road boundaries): the 3-class model's lanes.

Borders that mostly repeat a higher-scoring border of their class are dropped first
(:func:`drop_duplicates`). Every border is sampled every ``sample_step`` metres; from each sample
a ray goes to the left and one to the right (normal to the border). The first other border a ray meets, when it lies
``min_lane_width`` .. ``max_lane_width`` away and runs parallel (within ``max_angle_deg``), is the
next border on that side. A stretch of consecutive samples of border i whose rays meet border j
(gaps of one sample bridged) that is at least ``min_lane_length`` long is a lane; a pair of borders
seen from both sides keeps the side with more hits. Its two borders are the samples and their
hits; its centerline runs half-way between them, except where a lane lies between a divider and a
road boundary wider than the frame's lane width (a shoulder beyond the lane): there the centerline
keeps half that width from the divider. Lanes sharing a border, on opposite sides of it and
overlapping along it, are neighbours; a lane change across a border follows its paint (dashed:
allowed, solid / double / kerb: forbidden, paint not known: unknown).

A gap too wide for one lane (``max_lane_width`` .. twice that, each half at least
``min_lane_width``, no border between, found by the same rays) holds two lanes whose divider the
model missed (:func:`_gap_lanes`): they are each other's neighbours, the missed divider is no
border found (``KIND_UNKNOWN``, width 0) and their confidence is :data:`GAP_CONFIDENCE` of the
lower of the gap's two border scores.

The borders do not tell the driving direction: lanes are oriented by :func:`orient` (their
centerline runs along ``forward`` where it can) and ``directed`` is false.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import LaneConfig
from .lane import KIND_BOUNDARY, KIND_DIVIDER, KIND_UNKNOWN, STYLE_KINDS, Lane, change_across
from .polylines import (
    as_points3,
    cast_rays,
    distance_to_polyline,
    left_normals,
    project_arc,
    resample,
    runs,
    segments,
    tangents,
)

DUPLICATE_DISTANCE = 0.8
DUPLICATE_SHARE = 0.6


@dataclass
class Border:
    """One border line: points (N, 3), ``kind`` (``KIND_*``), element ``score``, track ``instance_id``
    (0 = none)."""

    points: np.ndarray
    kind: int
    score: float = 1.0
    instance_id: int = 0

    @property
    def is_boundary(self) -> bool:
        return self.kind == KIND_BOUNDARY


def borders_from_elements(elements, styles=None, min_score: float = 0.0) -> list[Border]:
    """The dividers and road boundaries of ``elements`` (:class:`~maptr_ros.elements.MapElement`)
    as borders; ``styles``: per element (same order) the divider's paint ``"dashed"`` | ``"solid"``
    | ``"double"`` or None (unknown), or None for all unknown."""
    out = []
    for k, e in enumerate(elements):
        if e.score < min_score or len(e.points) < 2 or e.class_name not in ("divider", "boundary"):
            continue
        if e.class_name == "boundary":
            kind = KIND_BOUNDARY
        else:
            style = styles[k] if styles is not None else None
            kind = STYLE_KINDS.get(style, KIND_DIVIDER)
        out.append(Border(as_points3(e.points), kind, float(e.score), int(e.instance_id)))
    return out


def drop_duplicates(borders: list[Border], cfg: LaneConfig) -> list[Border]:
    """``borders`` without those that mostly repeat a higher-scoring border of the same class (at
    least :data:`DUPLICATE_SHARE` of their samples within :data:`DUPLICATE_DISTANCE` of it): a
    model often predicts one line twice, and a ray would meet either."""
    order = sorted(range(len(borders)), key=lambda k: -borders[k].score)
    kept: list[int] = []
    samples = {k: resample(borders[k].points, cfg.sample_step) for k in order}
    for k in order:
        pts = samples[k]
        dup = False
        for q in kept:
            if borders[q].is_boundary != borders[k].is_boundary or len(samples[q]) < 2:
                continue
            near = distance_to_polyline(pts, samples[q]) <= DUPLICATE_DISTANCE
            if near.mean() >= DUPLICATE_SHARE:
                dup = True
                break
        if not dup:
            kept.append(k)
    return [borders[k] for k in sorted(kept)]


def orient(lane: Lane, forward=(0.0, 1.0)) -> Lane:
    """``lane`` (undirected) reversed in place where its centerline runs against ``forward`` (a
    lane across ``forward``, within 78 degrees of its normal: against the normal to the left of
    ``forward``); left and right swap with the order."""
    c = lane.centerline
    if lane.directed or len(c) < 2:
        return lane
    f = np.asarray(forward, dtype=np.float64)[:2]
    f = f / max(np.linalg.norm(f), 1e-12)
    d = c[-1, :2] - c[0, :2]
    along = float(d @ f)
    if abs(along) < 0.2 * np.linalg.norm(d):
        along = float(d @ np.array([-f[1], f[0]]))
    if along < 0:
        lane.centerline = c[::-1].copy()
        lane.left_border, lane.right_border = lane.right_border[::-1].copy(), lane.left_border[::-1].copy()
        lane.left_kind, lane.right_kind = lane.right_kind, lane.left_kind
        lane.left_neighbor, lane.right_neighbor = lane.right_neighbor, lane.left_neighbor
        lane.left_change, lane.right_change = lane.right_change, lane.left_change
    return lane


@dataclass
class _Run:
    line: int  # the border sampled
    other: int  # the border its rays met
    side: int  # +1: ``other`` lies to the left of ``line``'s point order, -1: to the right
    own: np.ndarray  # (K, 3) samples on ``line``
    hits: np.ndarray  # (K, 3) hit points on ``other``
    count: int


def _side_hits(samples, normals, tangent_list, seg, cfg: LaneConfig, side: int, reach: float) -> list:
    """Per border: (other border (K,), hit points (K, 3), distances (K,)) of its rays to ``side``
    (their first hit within ``reach``); other = -1 where none or not parallel."""
    seg_a, seg_b, owner = seg
    seg_dir = (seg_b - seg_a)[:, :2]
    seg_dir /= np.maximum(np.linalg.norm(seg_dir, axis=1, keepdims=True), 1e-12)
    cos_max = np.cos(np.radians(cfg.max_angle_deg))
    out = []
    for i, (p, n, t) in enumerate(zip(samples, normals, tangent_list)):
        skip = np.broadcast_to(owner[None, :] == i, (len(p), len(owner)))
        dist, index, hit = cast_rays(p, side * n, seg_a, seg_b, reach, skip)
        other = np.where(index >= 0, owner[np.maximum(index, 0)], -1)
        parallel = np.abs((t * seg_dir[np.maximum(index, 0)]).sum(axis=1)) >= cos_max
        out.append((np.where((index >= 0) & parallel, other, -1), hit, dist))
    return out


@dataclass
class _Rays:
    """Every border's samples (K, 3) and, per side (+1 left, -1 right), its rays' hits
    (:func:`_side_hits`)."""

    samples: list
    keep: list  # the border has >= 2 samples
    hits: dict


def _cast(borders, cfg: LaneConfig, reach: float) -> _Rays:
    samples = [resample(b.points, cfg.sample_step) for b in borders]
    keep = [len(s) >= 2 for s in samples]
    tangent_list = [tangents(s) if k else np.zeros((len(s), 2)) for s, k in zip(samples, keep)]
    normals = [left_normals(t) for t in tangent_list]
    seg = segments([s if k else s[:0] for s, k in zip(samples, keep)])
    hits = {side: _side_hits(samples, normals, tangent_list, seg, cfg, side, reach) for side in (1, -1)}
    return _Rays(samples, keep, hits)


def _sides(r: _Run) -> tuple:
    """(left samples (K, 3), right samples (K, 3), left border index, right border index) of the
    lane of run ``r``."""
    return (r.hits, r.own, r.other, r.line) if r.side > 0 else (r.own, r.hits, r.line, r.other)


def _runs(rays: _Rays, cfg: LaneConfig, near: float, far: float) -> list[_Run]:
    """Stretches of samples whose rays first meet the same border ``near`` .. ``far`` away."""
    found = []
    for side in (1, -1):
        for i, (other, hit, dist) in enumerate(rays.hits[side]):
            if not rays.keep[i]:
                continue
            other = np.where((dist >= near) & (dist <= far), other, -1)
            for j in np.unique(other[other >= 0]):
                for k0, k1 in runs(other == j, max_gap=1):
                    if (k1 - k0) * cfg.sample_step < cfg.min_lane_length:
                        continue
                    ks = np.arange(k0, k1 + 1)
                    ks = ks[other[ks] == j]
                    found.append(_Run(i, int(j), side, rays.samples[i][ks], hit[ks], len(ks)))
    # one pair of borders seen from both of them: keep the border with more hits
    total: dict = {}
    for r in found:
        total[(r.line, r.other)] = total.get((r.line, r.other), 0) + r.count
    kept = []
    for r in found:
        mine, theirs = total[(r.line, r.other)], total.get((r.other, r.line), 0)
        if mine > theirs or (mine == theirs and r.line < r.other):
            kept.append(r)
    return kept


def _nominal_width(runs_: list[_Run], borders, cfg: LaneConfig) -> float:
    widths = [
        np.median(np.linalg.norm((r.own - r.hits)[:, :2], axis=1))
        for r in runs_
        if not borders[r.line].is_boundary and not borders[r.other].is_boundary
    ]
    return float(np.median(widths)) if widths else cfg.nominal_lane_width


def _centerline(divider_side: np.ndarray, kerb_side: np.ndarray, half: float) -> np.ndarray:
    """Points half-way across, but at most ``half`` metres from the divider side."""
    v = kerb_side - divider_side
    w = np.linalg.norm(v[:, :2], axis=1, keepdims=True)
    frac = np.minimum(0.5, half / np.maximum(w, 1e-9))
    return divider_side + frac * v


@dataclass
class BorderLanes:
    """Lanes between borders and, per lane, the key of what it is made of: the track ids of its
    two borders (sorted; 0 = untracked), for one of two lanes in a gap (:func:`_gap_lanes`) also
    the track id of the border it runs along."""

    lanes: list
    border_ids: list


MISSED = -1
"""Border index of the divider a model missed between two lanes of a gap (:func:`_gap_lanes`)."""
GAP_CONFIDENCE = 0.5
"""A lane of a gap has this share of the lower of its two borders' scores: the divider it needs
was not seen, so it ranks below a lane seen between two borders of the same scores."""


def _lane(left, right, lb: Border | None, rb: Border | None, half: float, lane_id: int, score: float) -> Lane:
    """The lane between border samples ``left`` and ``right`` (K, 3) of borders ``lb`` / ``rb``
    (None: a missed divider, no border found); its centerline half-way across, or ``half`` from
    the divider side where the other side is a kerb (a shoulder beyond)."""
    left_kerb, right_kerb = lb is not None and lb.is_boundary, rb is not None and rb.is_boundary
    if left_kerb and not right_kerb:
        center = _centerline(right, left, half)
    elif right_kerb and not left_kerb:
        center = _centerline(left, right, half)
    else:
        center = (left + right) / 2.0
    missed = lb is None or rb is None
    width = 0.0 if missed else float(np.median(np.linalg.norm((left - right)[:, :2], axis=1)))
    lk, rk = (KIND_UNKNOWN if b is None else b.kind for b in (lb, rb))
    return Lane(
        id=lane_id,
        centerline=center,
        left_border=np.zeros((0, 3)) if lb is None else left.copy(),
        right_border=np.zeros((0, 3)) if rb is None else right.copy(),
        width=width,
        left_kind=lk,
        right_kind=rk,
        confidence=float(score),
        directed=False,
        left_change=change_across(lk),
        right_change=change_across(rk),
    )


def _gap_limits(cfg: LaneConfig) -> tuple:
    """(near, far) of gaps that hold two lanes: wider than one lane may be, each half at least
    ``min_lane_width``, at most two lanes of ``max_lane_width``."""
    return max(cfg.max_lane_width, 2.0 * cfg.min_lane_width), 2.0 * cfg.max_lane_width


def _track_ids(borders, li: int, ri: int) -> tuple:
    return tuple(sorted((borders[li].instance_id, borders[ri].instance_id)))


def _gap_lanes(r: _Run, borders, half: float, first_id: int) -> list:
    """[(lane, (left border index, right border index), key)] of the two lanes side by side in
    the gap of run ``r``: the model missed the divider between them (:data:`MISSED`). It lies
    half-way between two dividers or two kerbs; from a divider to a kerb, one lane width
    (``2 * half``, at most half-way) from the divider. The two lanes are each other's neighbours;
    their keys: the gap's two track ids and the one of the border the lane runs along."""
    left, right, li, ri = _sides(r)
    lb, rb = borders[li], borders[ri]
    v = right - left
    w = np.maximum(np.linalg.norm(v[:, :2], axis=1, keepdims=True), 1e-9)
    frac = np.full_like(w, 0.5)
    if lb.is_boundary and not rb.is_boundary:
        frac = 1.0 - np.minimum(0.5, 2.0 * half / w)
    elif rb.is_boundary and not lb.is_boundary:
        frac = np.minimum(0.5, 2.0 * half / w)
    middle = left + frac * v
    score = GAP_CONFIDENCE * min(lb.score, rb.score)
    a = _lane(left, middle, lb, None, half, first_id, score)
    b = _lane(middle, right, None, rb, half, first_id + 1, score)
    a.right_neighbor, b.left_neighbor = b.id, a.id
    ids = _track_ids(borders, li, ri)
    return [
        (a, (li, MISSED), (*ids, lb.instance_id)),
        (b, (MISSED, ri), (*ids, rb.instance_id)),
    ]


def lanes_between_borders(borders: list[Border], cfg: LaneConfig, forward=(0.0, 1.0)) -> BorderLanes:
    """Lanes between ``borders`` (ids 1..n in output order; neighbours filled in, oriented by
    :func:`orient`), and two lanes in each gap where a divider was missed (:func:`_gap_lanes`)."""
    cfg.check()
    borders = drop_duplicates(borders, cfg)
    near, far = _gap_limits(cfg)
    rays = _cast(borders, cfg, far)
    runs_ = _runs(rays, cfg, cfg.min_lane_width, cfg.max_lane_width)
    half = _nominal_width(runs_, borders, cfg) / 2.0
    lanes, pairs, keys = [], [], []
    for r in runs_:
        left, right, li, ri = _sides(r)
        score = min(borders[li].score, borders[ri].score)
        lanes.append(_lane(left, right, borders[li], borders[ri], half, len(lanes) + 1, score))
        pairs.append((li, ri))
        keys.append(_track_ids(borders, li, ri))
    for r in _runs(rays, cfg, near, far):
        for lane, pair, key in _gap_lanes(r, borders, half, len(lanes) + 1):
            lanes.append(lane)
            pairs.append(pair)
            keys.append(key)
    _link_neighbours(lanes, pairs, borders, cfg)
    for lane in lanes:
        orient(lane, forward)
    return BorderLanes(lanes, keys)


def _link_neighbours(lanes: list[Lane], pairs: list, borders, cfg: LaneConfig) -> None:
    """Left / right neighbours: the lane across the shared border that overlaps this one most
    along it (at least ``min_lane_length`` / 2); across a missed divider: as set already."""
    min_overlap = cfg.min_lane_length / 2.0
    for a, lane in enumerate(lanes):
        for side, shared in (("left", pairs[a][0]), ("right", pairs[a][1])):
            if shared == MISSED:  # the gap's other lane, set by _gap_lanes
                continue
            line = resample(borders[shared].points, cfg.sample_step)
            if len(line) < 2:
                continue
            mine = project_arc(getattr(lane, f"{side}_border"), line)
            my_side = _side_of(line, lane.centerline)
            best, best_overlap = 0, min_overlap
            for b, other in enumerate(lanes):
                if b == a or shared not in pairs[b]:
                    continue
                if _side_of(line, other.centerline) == my_side:
                    continue
                theirs = project_arc(other.left_border if pairs[b][0] == shared else other.right_border, line)
                overlap = min(mine.max(), theirs.max()) - max(mine.min(), theirs.min())
                if overlap > best_overlap:
                    best, best_overlap = other.id, overlap
            setattr(lane, f"{side}_neighbor", best)


def _side_of(line: np.ndarray, points: np.ndarray) -> int:
    """+1 when the middle one of ``points`` lies to the left of ``line``'s order, else -1."""
    a, b = line[:-1, :2], line[1:, :2]
    mid = points[len(points) // 2, :2]
    k = int(np.argmin(np.linalg.norm((a + b) / 2 - mid, axis=1)))
    e, w = b[k] - a[k], mid - a[k]
    return 1 if e[0] * w[1] - e[1] * w[0] > 0 else -1
