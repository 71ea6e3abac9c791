"""Temporal figures of a drive: identity (id switches, fragmentations), point jitter and a
consistency-aware mAP, next to the per-frame mAP of :mod:`.chamfer_ap`.

A drive is a list of :class:`Frame` in time order: the ground truth (``instance_id`` = the GT
instance, stable across frames, 0 = unknown), the predictions (``instance_id`` = track id, 0 =
untracked: a track of one frame) in the same frame, and the ego pose in a fixed frame (None:
unknown, the ego taken as standing still).

* Matching per frame (:func:`match_frame`): per class, one bipartite assignment of predictions to
  GT by Chamfer distance (:data:`RESAMPLE_POINTS` points each), pairs within ``match_m``.
* ID switch: a GT instance matched to a track other than the one it was last matched to (a
  correspondence of the last frame is kept while it stays within ``match_m``, as in CLEAR MOT:
  a duplicate output next to the tracked one is no switch).
  Fragmentation: a GT instance matched again after frames where it was present but unmatched.
  Both per 100 frames. An untracked prediction is a new track every frame, so per-frame outputs
  switch ids at every frame a GT instance is matched again.
* Jitter: for a GT instance matched in two consecutive frames, the mean distance between the two
  predictions, the earlier one moved into the later frame with the ego motion: points of each
  to the other's polyline, both ways, leaving out the points beyond the other's ends (a line
  that grew at the edge of the view is not jitter). Metres, averaged over all such pairs.
* Consistency-aware mAP (in the sense of MapTracker, Chen et al. 2024): the official AP, where a
  true positive also needs its track to have followed the same GT instance: a track takes the GT
  instance of its first true positive, and a later true positive of another instance is a false
  positive. One-frame tracks (untracked) have no history to contradict, so for per-frame outputs
  it equals the mAP; it only falls below the mAP when tracks jump between elements.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from maptr_ros.tracking.association import chamfer, resample_polyline
from maptr_ros.tracking.smoothing import nearest_on_polyline

from . import chamfer_ap as C

RESAMPLE_POINTS = 50
MATCH_M = 1.0
"""Chamfer distance (m) within which a prediction follows a GT instance (the middle AP threshold)."""


@dataclass
class Frame:
    """One frame of a drive: GT and predictions (MapElement lists, one frame), ego pose (4, 4)."""

    gt: list
    preds: list
    pose: np.ndarray | None = None
    stamp: int = 0
    samples: dict = field(default_factory=dict, repr=False)


def _samples(e) -> np.ndarray:
    return resample_polyline(np.asarray(e.points)[:, :2], RESAMPLE_POINTS, closed=e.closed)


def match_frame(gt: list, preds: list, match_m: float = MATCH_M, keep=()) -> dict:
    """{GT index: prediction index}: per class, one bipartite assignment by Chamfer distance,
    pairs within ``match_m``; pairs in ``keep`` ((GT index, prediction index), e.g. last frame's
    correspondences, as CLEAR MOT keeps them) win while they stay within ``match_m``."""
    out = {}
    gs = [_samples(g) for g in gt]
    ps = [_samples(p) for p in preds]
    keep = set(keep)
    for cls in {g.class_id for g in gt}:
        gi = [i for i, g in enumerate(gt) if g.class_id == cls]
        pi = [j for j, p in enumerate(preds) if p.class_id == cls and len(p.points) >= 2]
        if not pi:
            continue
        cost = np.array([[chamfer(gs[i], ps[j]) for j in pi] for i in gi])
        within = cost <= match_m
        bonus = np.array([[-1.0 if (i, j) in keep else 0.0 for j in pi] for i in gi])
        for r, c in zip(*linear_sum_assignment(np.where(within, cost + bonus, 1e6))):
            if within[r, c]:
                out[gi[r]] = pi[c]
    return out


def identity_metrics(frames: list, match_m: float = MATCH_M) -> dict:
    """ID switches and fragmentations (counts and per 100 frames) against the GT instance ids."""
    last_track: dict = {}  # GT id -> track it was last matched to
    prev_matched: dict = {}  # GT id -> matched in its last frame of presence
    switches = frags = matched = 0
    fresh = -1  # untracked predictions: a new negative id per frame and element
    for f in frames:
        keep = [
            (gi, pj)
            for gi, g in enumerate(f.gt)
            for pj, p in enumerate(f.preds)
            if p.instance_id > 0 and last_track.get(g.instance_id) == p.instance_id
        ]
        m = match_frame(f.gt, f.preds, match_m, keep)
        for gi, g in enumerate(f.gt):
            gid = g.instance_id
            if gid <= 0:
                continue
            if gi not in m:
                if gid in prev_matched:
                    prev_matched[gid] = False
                continue
            matched += 1
            track = f.preds[m[gi]].instance_id
            if track <= 0:
                track, fresh = fresh, fresh - 1
            if gid in last_track and last_track[gid] != track:
                switches += 1
            if prev_matched.get(gid) is False:
                frags += 1
            last_track[gid], prev_matched[gid] = track, True
    n = max(len(frames), 1)
    return {
        "frames": len(frames),
        "gt_instances": len({g.instance_id for f in frames for g in f.gt if g.instance_id > 0}),
        "matches": matched,
        "id_switches": switches,
        "fragmentations": frags,
        "id_switches_per_100": 100.0 * switches / n,
        "fragmentations_per_100": 100.0 * frags / n,
    }


def polyline_jitter(a: np.ndarray, b: np.ndarray, closed: bool = False) -> float | None:
    """Mean distance of a's points to b's polyline and b's to a's, points beyond the other's ends
    left out; None when nothing overlaps."""
    d = []
    for x, y in ((a, b), (b, a)):
        near, at_end = nearest_on_polyline(x, y, closed)
        d.extend(np.linalg.norm(near - x, axis=1)[~at_end].tolist())
    return float(np.mean(d)) if d else None


def jitter(frames: list, match_m: float = MATCH_M) -> dict:
    """Mean point jitter (m) of the predictions matched to the same GT instance in consecutive
    frames (see the module docstring)."""
    values = []
    prev = None  # (GT id -> prediction points (P, 2)), pose
    ego = all(f.pose is not None for f in frames)
    for f in frames:
        m = match_frame(f.gt, f.preds, match_m)
        now = {
            g.instance_id: (np.asarray(f.preds[m[gi]].points, np.float64), g.closed)
            for gi, g in enumerate(f.gt)
            if g.instance_id > 0 and gi in m
        }
        if prev is not None:
            move = np.eye(4)
            if ego:
                move = np.linalg.inv(f.pose) @ prev[1]
            for gid, (pts, closed) in now.items():
                if gid in prev[0]:
                    old = prev[0][gid][0]
                    old = old @ move[:3, :3].T + move[:3, 3]
                    v = polyline_jitter(
                        resample_polyline(pts[:, :2], RESAMPLE_POINTS, closed),
                        resample_polyline(old[:, :2], RESAMPLE_POINTS, closed),
                        closed,
                    )
                    if v is not None:
                        values.append(v)
        prev = (now, f.pose)
    return {
        "mean_jitter_m": float(np.mean(values)) if values else None,
        "pairs": len(values),
        "ego_motion": ego,
    }


def consistency_map(frames: list, class_names, thresholds=C.DEFAULT_THRESHOLDS) -> dict:
    """Consistency-aware AP per class and threshold, and its mean (see the module docstring)."""
    gts = [[(e.class_id, np.asarray(e.points)[:, :2]) for e in f.gt if len(e.points) >= 2] for f in frames]
    gid = [[e.instance_id for e in f.gt if len(e.points) >= 2] for f in frames]
    preds = [[(e.class_id, e.score, np.asarray(e.points)[:, :2]) for e in f.preds] for f in frames]
    tid = [[e.instance_id for e in f.preds] for f in frames]
    thresholds = [float(t) for t in thresholds]
    aps = np.zeros((len(thresholds), len(class_names)))
    for ci in range(len(class_names)):
        data = C._class_data(gts, preds, ci, C.NUM_SAMPLE_PTS)
        # the same order as _class_data: samples in order, predictions of the class with >= 2 points
        p_track = np.array(
            [
                t
                for s, items in enumerate(preds)
                for (c, _, p), t in zip(items, tid[s])
                if c == ci and len(p) >= 2
            ],
            dtype=np.int64,
        )
        g_inst = np.array(
            [i for s, items in enumerate(gts) for (c, _), i in zip(items, gid[s]) if c == ci], dtype=np.int64
        )
        best, best_g = C._nearest_eligible(data, max(thresholds))
        order = np.lexsort((data.rank, data.pred_sample))  # time, then score within a frame
        for ti, thr in enumerate(thresholds):
            tp = C._tp_fp(data, best, best_g, thr)
            owner: dict = {}
            for p in order:
                if tp[p] and p_track[p] > 0 and g_inst[best_g[p]] > 0:
                    g = owner.setdefault(int(p_track[p]), int(g_inst[best_g[p]]))
                    if g != g_inst[best_g[p]]:
                        tp[p] = 0.0
            aps[ti, ci] = C._class_ap(data, tp)
    per_class = aps.mean(axis=0)
    return {
        "AP": {
            n: {t: float(aps[ti, ci]) for ti, t in enumerate(thresholds)} for ci, n in enumerate(class_names)
        },
        "AP_class": {n: float(per_class[ci]) for ci, n in enumerate(class_names)},
        "mAP": float(per_class.mean()) if len(class_names) else 0.0,
    }


def temporal_report(
    frames: list, class_names, thresholds=C.DEFAULT_THRESHOLDS, match_m: float = MATCH_M
) -> dict:
    """Everything above for one drive."""
    return {
        "match_m": match_m,
        "tracked_outputs": sum(e.instance_id > 0 for f in frames for e in f.preds),
        "identity": identity_metrics(frames, match_m),
        "jitter": jitter(frames, match_m),
        "consistency_mAP": consistency_map(frames, class_names, thresholds),
    }
