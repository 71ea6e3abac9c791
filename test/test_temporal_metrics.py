"""Temporal figures of the scorer on hand-worked drives: id switches, fragmentations, jitter,
consistency-aware mAP; GT instance identities across frames."""

from __future__ import annotations

import numpy as np
import pytest

from maptr_ros.data.gt_identity import GtIdentities, local_to_global, overlap
from maptr_ros.elements import MapElement
from maptr_ros.eval.temporal import (
    Frame,
    consistency_map,
    identity_metrics,
    jitter,
    match_frame,
    polyline_jitter,
)
from maptr_ros.geometry import transform_from_rotation

NAMES = ["divider", "ped_crossing", "boundary"]


def line(x, y0=-10.0, y1=10.0, n=20):
    return np.stack([np.full(n, float(x)), np.linspace(y0, y1, n)], axis=1)


def gt(x, gid, cls=0):
    return MapElement.make(cls, line(x), 1.0, instance_id=gid)


def pred(x, tid, score=0.9, cls=0):
    return MapElement.make(cls, line(x), score, instance_id=tid)


def test_match_frame_one_to_one_by_class_within_the_distance():
    g = [gt(0, 1), gt(3.5, 2), gt(0, 3, cls=2)]
    p = [pred(0.2, 0), pred(3.0, 0), pred(0.1, 0, cls=1), pred(9.0, 0)]
    assert match_frame(g, p, 1.0) == {0: 0, 1: 1}  # class 1 has no GT, x = 9 is too far


def test_id_switches_and_fragmentations_hand_worked():
    # GT 1 over 6 frames; tracks: 5, 5, 6 (switch), -, 6 (fragment), 7 (switch)
    tracks = [5, 5, 6, None, 6, 7]
    frames = [Frame([gt(0, 1)], [] if t is None else [pred(0.1, t)]) for t in tracks]
    m = identity_metrics(frames)
    assert (m["id_switches"], m["fragmentations"], m["matches"]) == (2, 1, 5)
    assert m["id_switches_per_100"] == pytest.approx(200 / 6)
    # untracked (instance_id 0): a new track every frame: 4 switches over 5 matches
    frames = [Frame([gt(0, 1)], [] if t is None else [pred(0.1, 0)]) for t in tracks]
    assert identity_metrics(frames)["id_switches"] == 4


def test_jitter_hand_worked_with_ego_motion():
    # a static divider at x = 1 in the world; the ego moves 2 m forward (y) between frames;
    # predictions 0.1 m left, then 0.3 m right of it: jitter 0.4 m
    pose0 = np.eye(4)
    pose1 = transform_from_rotation(np.eye(3), (0.0, 2.0, 0.0))
    f0 = Frame([gt(1.0, 1)], [MapElement.make(0, line(0.9, -10, 10), 0.9)], pose0)
    f1 = Frame(
        [MapElement.make(0, line(1.0, -12, 8), 1.0, instance_id=1)],
        [MapElement.make(0, line(1.3, -12, 8), 0.9)],
        pose1,
    )
    j = jitter([f0, f1])
    assert j["pairs"] == 1 and j["ego_motion"]
    assert j["mean_jitter_m"] == pytest.approx(0.4, abs=1e-6)
    # without the ego motion the same numbers would be taken as if the ego stood still
    f0.pose = f1.pose = None
    assert not jitter([f0, f1])["ego_motion"]
    # the part beyond the other line's end is not jitter
    assert polyline_jitter(line(0, 0, 10), line(0.5, 5, 20)) == pytest.approx(0.5)


def test_consistency_map_hand_worked():
    # two GT dividers in 2 frames: in frame 0 track 1 is on GT 10 and track 2 on GT 20; in frame 1
    # track 1 jumped onto GT 20 and a new track 3 is on GT 10
    f0 = Frame([gt(0, 10), gt(3.5, 20)], [pred(0, 1, 0.9), pred(3.5, 2, 0.8)])
    f1 = Frame([gt(0, 10), gt(3.5, 20)], [pred(3.5, 1, 0.9), pred(0, 3, 0.8)])
    per_frame = consistency_map([f0, f1], NAMES)
    # divider: 4 predictions, scores 0.9, 0.9, 0.8, 0.8; track 1's second TP (on GT 20) is not
    # consistent -> TPs in score order: f0 t1 (TP), f1 t1 (FP), f0 t2 (TP), f1 t3 (TP)
    # precision/recall: (1, 1/4), (1/2, 1/4), (2/3, 2/4), (3/4, 3/4) -> VOC area AP = 1/4 + 0.75 * 2/4
    assert per_frame["AP_class"]["divider"] == pytest.approx(0.25 + 0.75 * 0.5, abs=1e-6)
    # the same outputs untracked: every TP counts (the per-frame AP, 1.0)
    for f in (f0, f1):
        for p in f.preds:
            p.instance_id = 0
    assert consistency_map([f0, f1], NAMES)["AP_class"]["divider"] == pytest.approx(1.0)


def test_gt_identities_follow_clipped_pieces_across_frames():
    from shapely.geometry import LineString, box

    from maptr_ros.data.map_gt import patch_from_lidar2global, vectorize_local_map

    ids = GtIdentities()
    divs = [LineString([(x, -200), (x, 200)]) for x in (0.0, 3.5, 7.0)]
    crossing = box(-5, 40, 10, 44)
    seen = []
    for k in range(30):  # the ego drives north 2 m a frame: lidar x axis east, y north
        pose = np.eye(4)
        pose[:3, 3] = (1.0, 2.0 * k, 0.0)
        v = vectorize_local_map(patch_from_lidar2global(pose), dividers=divs, ped_crossings=[crossing])
        ids.assign(v, pose)
        seen.append(
            {
                (int(d["cls"]), round(float(local_to_global(d["pts"], pose)[:, 0].mean()), 1)): d[
                    "instance_id"
                ]
                for d in v
            }
        )
    divider_ids = {key: i for s in seen for key, i in s.items() if key[0] == 0}
    assert sorted(divider_ids.values()) == [1, 2, 3]  # one id per divider over 30 frames
    crossing_ids = {i for s in seen for key, i in s.items() if key[0] == 1}
    assert len(crossing_ids) == 1  # the crossing entered, grew and left: one identity
    # overlap() takes sampled points: 2 of the 3 points of [0, 10] lie on [5, 30] (the other way 1 of 2)
    assert overlap(np.array([[0.0, 0], [0, 5], [0, 10]]), np.array([[0.0, 5], [0, 30]])) == pytest.approx(
        2 / 3
    )


def test_a_duplicate_next_to_the_tracked_output_is_no_id_switch():
    # GT 1 followed by track 5; from frame 1 on a duplicate (track 6) sits nearer to the GT
    frames = [Frame([gt(0, 1)], [pred(0.3, 5)])] + [
        Frame([gt(0, 1)], [pred(0.3, 5), pred(0.05, 6)]) for _ in range(3)
    ]
    assert identity_metrics(frames)["id_switches"] == 0
    assert match_frame([gt(0, 1)], [pred(0.3, 5), pred(0.05, 6)]) == {0: 1}  # nearest without history
    assert match_frame([gt(0, 1)], [pred(0.3, 5), pred(0.05, 6)], keep=[(0, 0)]) == {0: 0}
