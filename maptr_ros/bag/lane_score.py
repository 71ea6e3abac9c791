"""Scoring a recording's ``/map/lanes`` and ``/map/drivable`` against lane ground truth.

The ground truth is ``/map/gt_lanes`` (``maptr_msgs/LaneArray``) and ``/map/gt_drivable``
(``nav_msgs/OccupancyGrid``), as the demo bag writes them (the recording, or ``--gt BAG``), paired
with the outputs by header stamp; both must be in the same frame. Every GT frame counts (a frame
without an output: no lanes, no drivable cells).

* Lane centerline AP (:func:`maptr_ros.lanes.scoring.lane_ap`, the metric's thresholds) against
  two GT sets: ``road`` (the road lanes at least ``min_lane_length`` in view; lane connectors
  through junctions, the GT lanes whose two border kinds are both unknown, left out) and ``all``.
* Neighbour links (:func:`~maptr_ros.lanes.scoring.neighbour_links`) of the road lanes paired one
  to one (:func:`~maptr_ros.lanes.scoring.match_lanes`).
* Drivable IoU over the cells the GT knows, the GT grid sampled at the output grid's cell centres
  (any resolutions).
"""

from __future__ import annotations

import numpy as np

from maptr_ros.lanes.config import LaneConfig
from maptr_ros.lanes.drivable import UNKNOWN
from maptr_ros.lanes.lane import KIND_UNKNOWN
from maptr_ros.lanes.scoring import (
    MATCH_DISTANCE,
    LinkScore,
    drivable_counts,
    lane_ap,
    match_lanes,
    neighbour_links,
)

from . import messages as M
from . import topics as T
from .io import BagReader


def _lanes(msg) -> list:
    from maptr_ros.ros.lane_messages import lane_from_msg

    return [lane_from_msg(m) for m in msg.lanes]


def _grid(msg) -> tuple:
    """(cells (H, W) int8, origin x, origin y, resolution) of an OccupancyGrid."""
    h, w = int(msg.info.height), int(msg.info.width)
    data = np.asarray(msg.data, dtype=np.int8)
    if data.size != h * w:
        raise ValueError(f"occupancy grid holds {data.size} cells, its info says {w} x {h}")
    o = msg.info.origin.position
    return data.reshape(h, w), float(o.x), float(o.y), float(msg.info.resolution)


def read_lane_topics(path, lanes_topic: str, grid_topic: str) -> tuple:
    """({stamp: [Lane]}, {stamp: grid tuple}, frame of the lanes, frame of the grids) of a bag."""
    lanes, grids, frames = {}, {}, ["", ""]
    for m in BagReader(path).messages([lanes_topic, grid_topic]):
        msg = m.decode()
        stamp = M.stamp_ns(msg.header)
        if m.topic == lanes_topic:
            lanes.setdefault(stamp, _lanes(msg))
            frames[0] = msg.header.frame_id
        else:
            grids.setdefault(stamp, _grid(msg))
            frames[1] = msg.header.frame_id
    return lanes, grids, frames[0], frames[1]


def sample_grid(grid: tuple, like: tuple) -> np.ndarray:
    """``grid``'s cells at the cell centres of ``like`` (both grid tuples of :func:`_grid`, one
    frame); centres outside ``grid``: unknown."""
    data, ox, oy, res = grid
    ldata, lx, ly, lres = like
    h, w = ldata.shape
    cx = lx + (np.arange(w) + 0.5) * lres
    cy = ly + (np.arange(h) + 0.5) * lres
    col = np.floor((cx - ox) / res).astype(int)
    row = np.floor((cy - oy) / res).astype(int)
    out = np.full((h, w), UNKNOWN, dtype=np.int8)
    ok_r, ok_c = (row >= 0) & (row < data.shape[0]), (col >= 0) & (col < data.shape[1])
    out[np.ix_(ok_r, ok_c)] = data[np.ix_(row[ok_r], col[ok_c])]
    return out


def _is_connector(lane) -> bool:
    return lane.left_kind == KIND_UNKNOWN and lane.right_kind == KIND_UNKNOWN


def score_lanes(path, gt_path=None) -> dict | None:
    """The lane and drivable scores of the recording ``path`` (GT from ``gt_path`` or ``path``);
    None when there is no lane GT."""
    gt_lanes, gt_grids, gt_lane_frame, gt_grid_frame = read_lane_topics(
        gt_path or path, T.GT_LANES, T.GT_DRIVABLE
    )
    if not gt_lanes and not gt_grids:
        return None
    lanes, grids, lane_frame, grid_frame = read_lane_topics(path, T.LANES, T.DRIVABLE)
    out: dict = {
        "frames": len(gt_lanes),
        "frames_with_lanes": len(set(lanes) & set(gt_lanes)),
        "problems": [],
    }
    min_len = LaneConfig().min_lane_length
    if gt_lanes and lanes and lane_frame != gt_lane_frame:
        out["problems"].append(f"{T.LANES} in '{lane_frame}', {T.GT_LANES} in '{gt_lane_frame}': not scored")
    elif gt_lanes:
        road, every, preds, links = {}, {}, {}, LinkScore()
        for stamp, gts in gt_lanes.items():
            pred = lanes.get(stamp, [])
            arm = [g for g in gts if not _is_connector(g)]
            road[stamp] = [g.centerline for g in arm if g.length >= min_len]
            every[stamp] = [g.centerline for g in gts]
            preds[stamp] = [(p.confidence, p.centerline) for p in pred]
            pairs = match_lanes([g.centerline for g in arm], [p.centerline for p in pred], MATCH_DISTANCE)
            links = links + neighbour_links(arm, pred, pairs)
        out["lane_AP"] = {"road": lane_ap(road, preds), "all": lane_ap(every, preds)}
        out["neighbour_links"] = {"correct": links.correct, "total": links.total, "accuracy": links.accuracy}
    if gt_grids and grids and grid_frame != gt_grid_frame:
        out["problems"].append(
            f"{T.DRIVABLE} in '{grid_frame}', {T.GT_DRIVABLE} in '{gt_grid_frame}': not scored"
        )
    elif gt_grids:
        inter = union = 0
        for stamp, gt in gt_grids.items():
            pred = grids.get(stamp)
            if pred is None:  # no output: no drivable cells
                known = gt[0] != UNKNOWN
                union += int(((gt[0] == 0) & known).sum())
                continue
            i, u = drivable_counts(pred[0], sample_grid(gt, pred))
            inter, union = inter + i, union + u
        out["drivable"] = {
            "iou": inter / union if union else 1.0,
            "frames_with_grid": len(set(grids) & set(gt_grids)),
        }
    return out


def format_lane_report(lanes: dict, divider_ap: float | None = None) -> list[str]:
    """Summary lines of :func:`score_lanes`'s dict (``divider_ap``: the elements' divider AP)."""
    lines = [f"lanes: {lanes['frames']} lane GT frames, {lanes['frames_with_lanes']} with an output"]
    if "lane_AP" in lanes:
        ap = lanes["lane_AP"]
        div = "" if divider_ap is None else f" (divider AP {100 * divider_ap:.1f})"
        lines.append(
            f"lane centerline AP: road lanes {100 * ap['road']['AP']:.1f} ({ap['road']['num_gts']} GT), "
            f"all lanes incl. junction connectors {100 * ap['all']['AP']:.1f}{div}"
        )
        nl = lanes["neighbour_links"]
        acc = "n/a" if not nl["total"] else f"{100 * nl['accuracy']:.1f} %"
        lines.append(f"neighbour links right: {nl['correct']} / {nl['total']} ({acc})")
    if "drivable" in lanes:
        d = lanes["drivable"]
        lines.append(f"drivable IoU {d['iou']:.3f} over {d['frames_with_grid']} grids")
    lines += [f"WARNING: {p}" for p in lanes["problems"]]
    return lines
