"""Scores of lanes and drivable grids against ground truth (pure functions).

- lane centerline AP: the official Chamfer AP (:mod:`maptr_ros.eval.chamfer_ap`, its thresholds)
  with lane centerlines as the one class ``"lane"`` and lane confidences as scores;
- neighbour-link accuracy: GT and predicted lanes are paired one-to-one by Chamfer distance (at
  most ``max_distance``); a link is a side (left / right) of a paired lane whose GT neighbour, or
  whose predicted neighbour, is itself paired; it is right when the predicted neighbour is the
  partner of the GT neighbour (sides taken in the GT lane's driving direction: a predicted lane
  running the other way has its sides swapped);
- drivable IoU: cells drivable in both / cells drivable in either, over the cells the GT knows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..eval.chamfer_ap import DEFAULT_THRESHOLDS, NUM_SAMPLE_PTS, chamfer_distance, evaluate, resample_lines
from .drivable import FREE, UNKNOWN

LANE_CLASS = ("lane",)
MATCH_DISTANCE = max(DEFAULT_THRESHOLDS)


def lane_ap(gts: dict, preds: dict, thresholds=DEFAULT_THRESHOLDS) -> dict:
    """Chamfer AP of lane centerlines. ``gts``: {token: [centerline (n, 2|3), ...]};
    ``preds``: {token: [(confidence, centerline), ...]} with the same tokens.
    Returns ``{"AP": float, "AP_thr": {thr: ap}, "num_gts": int, "num_dets": int}``."""
    res = evaluate(
        {t: [(0, np.asarray(c)[:, :2]) for c in lines if len(c) >= 2] for t, lines in gts.items()},
        {
            t: [(0, float(s), np.asarray(c)[:, :2]) for s, c in items if len(c) >= 2]
            for t, items in preds.items()
        },
        LANE_CLASS,
        thresholds,
    )
    return {
        "AP": res["AP_class"]["lane"],
        "AP_thr": res["AP"]["lane"],
        "num_gts": res["num_gts"]["lane"],
        "num_dets": res["num_dets"]["lane"],
    }


def chamfer_matrix(a_lines, b_lines) -> np.ndarray:
    """(A, B) Chamfer distances (metric's resampling, planar) between two lists of polylines."""
    if not len(a_lines) or not len(b_lines):
        return np.zeros((len(a_lines), len(b_lines)))
    a = resample_lines([np.asarray(l)[:, :2] for l in a_lines], NUM_SAMPLE_PTS)
    b = resample_lines([np.asarray(l)[:, :2] for l in b_lines], NUM_SAMPLE_PTS)
    ia, ib = np.meshgrid(np.arange(len(a)), np.arange(len(b)), indexing="ij")
    return chamfer_distance(a[ia.ravel()], b[ib.ravel()]).reshape(len(a), len(b))


def match_lanes(gt_lines, pred_lines, max_distance: float = MATCH_DISTANCE) -> list:
    """One-to-one pairs [(gt index, pred index, distance)] of least total Chamfer distance, each at
    most ``max_distance``."""
    d = chamfer_matrix(gt_lines, pred_lines)
    if not d.size:
        return []
    cost = np.where(d <= max_distance, d, 1e6)
    rows, cols = linear_sum_assignment(cost)
    return [(int(r), int(c), float(d[r, c])) for r, c in zip(rows, cols) if d[r, c] <= max_distance]


def _same_direction(a: np.ndarray, b: np.ndarray) -> bool:
    da, db = a[-1, :2] - a[0, :2], b[-1, :2] - b[0, :2]
    return float(da @ db) >= 0.0


@dataclass
class LinkScore:
    """Neighbour links judged (``total``), right (``correct``) and lane-change states judged /
    right where both GT and prediction know them (``change_total`` / ``change_correct``)."""

    correct: int = 0
    total: int = 0
    change_correct: int = 0
    change_total: int = 0

    def __add__(self, other: LinkScore) -> LinkScore:
        return LinkScore(
            self.correct + other.correct,
            self.total + other.total,
            self.change_correct + other.change_correct,
            self.change_total + other.change_total,
        )

    @property
    def accuracy(self) -> float:
        return self.correct / self.total if self.total else float("nan")


def neighbour_links(gt_lanes, pred_lanes, matches, skip_gt=()) -> LinkScore:
    """:class:`LinkScore` of ``pred_lanes`` against ``gt_lanes`` given ``matches`` from
    :func:`match_lanes` (indices into the two lists); GT lanes whose ids are in ``skip_gt`` (lane
    connectors: they overlap in junctions, so have no neighbours) are not judged themselves."""
    gt_to_pred = {gt_lanes[g].id: pred_lanes[p].id for g, p, _ in matches}
    pred_to_gt = {v: k for k, v in gt_to_pred.items()}
    score = LinkScore()
    for g, p, _ in matches:
        gl, pl = gt_lanes[g], pred_lanes[p]
        if gl.id in skip_gt:
            continue
        same = _same_direction(gl.centerline, pl.centerline)
        for side in ("left", "right"):
            pside = side if same else ("right" if side == "left" else "left")
            gn, pn = getattr(gl, f"{side}_neighbor"), getattr(pl, f"{pside}_neighbor")
            if not (gn in gt_to_pred or pn in pred_to_gt):
                continue
            score.total += 1
            right = gn in gt_to_pred and gt_to_pred[gn] == pn
            score.correct += int(right)
            gc, pc = getattr(gl, f"{side}_change"), getattr(pl, f"{pside}_change")
            if right and gc and pc:
                score.change_total += 1
                score.change_correct += int(gc == pc)
    return score


def drivable_counts(pred: np.ndarray, gt: np.ndarray) -> tuple:
    """(intersection, union) cell counts of drivable cells over the cells ``gt`` knows; ``pred`` and
    ``gt`` equal-shaped grids of ``nav_msgs/OccupancyGrid`` values."""
    if pred.shape != gt.shape:
        raise ValueError(f"drivable grids differ in shape: {pred.shape} vs {gt.shape}")
    known = gt != UNKNOWN
    p, g = (pred == FREE) & known, (gt == FREE) & known
    return int((p & g).sum()), int((p | g).sum())


def drivable_iou(pred: np.ndarray, gt: np.ndarray) -> float:
    """IoU of the drivable cells (1.0 when neither has any)."""
    inter, union = drivable_counts(pred, gt)
    return inter / union if union else 1.0
