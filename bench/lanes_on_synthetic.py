"""Lanes and drivable grid of a model's predictions on synthetic frames, scored against the
layout's ground truth: drivable IoU, lane centerline AP (next to the divider AP of the same
predictions), neighbour-link accuracy.

    .venv/bin/python bench/lanes_on_synthetic.py --demo            # the demo drive (48 frames)
    .venv/bin/python bench/lanes_on_synthetic.py --scenes 10 --frames-per-scene 4 --world fixed

The network runs with every score kept (for the element AP); the lanes and the grid take the
elements at or above ``--score-threshold`` (the node's default), as the node would publish them
without tracking (per-frame elements; the node's path, ``maptr-demo --offline``, tracks them).
Lane GT sets (``lane_AP``): ``arm`` every road lane in view (lane connectors through junctions
left out: a 3-class model sees no border there), ``arm_long`` those at least ``min_lane_length`` in
view (the set ``maptr-score-bag`` scores as ``road``), ``arm_painted`` those with at least
``min_lane_length`` of painted divider alongside (what borders can show), ``all`` connectors
included. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from machine import describe_machine

from maptr_ros.bag.demo_bag import DEMO_FRAMES, DEMO_IMAGE_SCALE, DEMO_KIND, DEMO_SEED
from maptr_ros.data.synthetic import SyntheticDataset
from maptr_ros.eval.chamfer_ap import evaluate
from maptr_ros.lanes.config import LaneConfig
from maptr_ros.lanes.drivable import drivable_grid, polygon_grid
from maptr_ros.lanes.lane_map import derive_lanes
from maptr_ros.lanes.scoring import (
    MATCH_DISTANCE,
    LinkScore,
    drivable_counts,
    lane_ap,
    match_lanes,
    neighbour_links,
)
from maptr_ros.lanes.synthetic_gt import lane_ground_truth
from maptr_ros.pipeline import MapPipeline
from maptr_ros.vocabulary import DEFAULT_SCORE_THRESHOLD


def _length(points) -> float:
    return float(np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1).sum())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model-file", default=None, help="default: the shipped weights")
    p.add_argument("--demo", action="store_true", help="the demo drive (maptr-demo's scene)")
    p.add_argument("--world", default="fixed", choices=("fixed", "randomised"))
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=10)
    p.add_argument("--frames-per-scene", type=int, default=4)
    p.add_argument("--score-threshold", type=float, default=DEFAULT_SCORE_THRESHOLD)
    a = p.parse_args()
    pipe = MapPipeline(a.model_file, score_threshold=0.0)
    names = list(pipe.class_names)
    if a.demo:
        ds = SyntheticDataset(
            "val", 1, DEMO_FRAMES, DEMO_SEED, DEMO_IMAGE_SCALE, with_depth=False, kind=DEMO_KIND
        )
    else:
        ds = SyntheticDataset(
            a.split, a.scenes, a.frames_per_scene, 0, pipe.cfg.img_scale, with_depth=False, world=a.world
        )
    cfg = LaneConfig(min_score=a.score_threshold)
    el_gts, el_preds, lane_preds = {}, {}, {}
    lane_gts = {"arm": {}, "arm_long": {}, "arm_painted": {}, "all": {}}
    links, inter, union, ious, t_lanes, t_grid = LinkScore(), 0, 0, [], [], []
    for i in range(len(ds)):
        s = ds[i]
        res = pipe.run(
            s["images"], dict(intrinsics=s["intrinsics"], cam2ego=s["cam2ego"], lidar2ego=s["lidar2ego"])
        )
        tok = s["token"]
        el_gts[tok] = [
            (int(v["cls"]), np.asarray(v["pts"])[:, :2]) for v in s["vectors"] if v["cls"] < len(names)
        ]
        el_preds[tok] = [(e.class_id, e.score, e.points[:, :2]) for e in res.elements]
        t0 = time.perf_counter()
        lanes = derive_lanes(res.elements, cfg)
        t1 = time.perf_counter()
        grid = drivable_grid(res.elements, pipe.cfg.pc_range, cfg)
        t2 = time.perf_counter()
        t_lanes.append(t1 - t0)
        t_grid.append(t2 - t1)
        gt = lane_ground_truth(ds, i)
        arm = [l for l in gt.lanes if l.id not in gt.connectors]
        long_enough = cfg.min_lane_length
        lane_gts["arm"][tok] = [l.centerline for l in arm]
        lane_gts["arm_long"][tok] = [l.centerline for l in arm if l.length >= long_enough]
        lane_gts["arm_painted"][tok] = [
            l.centerline for l in arm if l.id in gt.marked and _length(gt.marked[l.id]) >= long_enough
        ]
        lane_gts["all"][tok] = [l.centerline for l in gt.lanes]
        lane_preds[tok] = [(l.confidence, l.centerline) for l in lanes]
        marked = [l for l in arm if l.id in gt.marked]
        m = match_lanes([l.centerline for l in marked], [l.centerline for l in lanes], MATCH_DISTANCE)
        links = links + neighbour_links(marked, lanes, m, gt.connectors)
        gi, gu = drivable_counts(grid.data, polygon_grid(gt.drivable, grid.frame).data)
        inter, union = inter + gi, union + gu
        ious.append(gi / gu if gu else 1.0)
    el = evaluate(el_gts, el_preds, names)
    out = {
        "frames": len(ds),
        "data": "demo drive" if a.demo else f"{a.world} {a.split} {a.scenes}x{a.frames_per_scene}",
        "score_threshold": a.score_threshold,
        "drivable_iou": inter / union if union else 1.0,
        "drivable_iou_mean_per_frame": float(np.mean(ious)),
        "lane_AP": {name: lane_ap(gts, lane_preds) for name, gts in lane_gts.items()},
        "element_AP": el["AP_class"],
        "neighbour_links": {"correct": links.correct, "total": links.total, "accuracy": links.accuracy},
        "lane_change": {"correct": links.change_correct, "total": links.change_total},
        "ms_lanes_median": 1e3 * float(np.median(t_lanes)),
        "ms_grid_median": 1e3 * float(np.median(t_grid)),
    }
    out["machine"], out["matmul_peaks_gflops"] = describe_machine()  # CPU, peaks, load average
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
