"""Tracking end to end on a synthetic drive with the shipped weights: GT instance ids in demo and
converted nuScenes bags, the offline replay (stable track ids, track hits / age, the local map,
temporal figures better than per-frame outputs) and the node through real DDS (``maptr-replay
--start-node``)."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.demo_bag import write_demo_bag
from maptr_ros.bag.io import BagReader
from maptr_ros.bag.offline import replay_offline
from maptr_ros.bag.replay_options import ReplayOptions
from maptr_ros.bag.score import score_bag
from maptr_ros.bag.topics import LOCAL_MAP
from maptr_ros.data.gt_identity import overlap
from maptr_ros.geometry import transform_points
from maptr_ros.ros_process import resolve_executable
from maptr_ros.vocabulary import BASE_FRAME, ODOM_FRAME

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 16
SCALE = 0.25
PARAMS = ["torch_threads:=1"]


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    path = tmp_path_factory.mktemp("tracking") / "drive"
    write_demo_bag(path, frames=FRAMES, image_scale=SCALE, kind="crossing", progress=False)
    return path


def _poses(bag) -> dict:
    """stamp -> map <- base_link (4x4) of the bag's /tf."""
    out = {}
    for m in BagReader(bag).messages([T.TF]):
        for ts in m.decode().transforms:
            t, q = ts.transform.translation, ts.transform.rotation
            from maptr_ros.geometry import transform_from_quat_xyzw

            out[M.stamp_ns(ts.header)] = transform_from_quat_xyzw([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
    return out


def _arrays(bag, topic) -> dict:
    """stamp -> (frame id, [MapElement]) of an element-array topic, and the raw messages."""
    out = {}
    for m in BagReader(bag).messages([topic]):
        msg = m.decode()
        out[M.stamp_ns(msg.header)] = (msg.header.frame_id, M.elements_of(msg), msg)
    return out


def _samples(points):
    from maptr_ros.tracking.association import resample_polyline

    seg = np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1).sum()
    return resample_polyline(points[:, :2], max(2, int(seg / 0.5) + 1))


def _same_id_pieces_overlap(arrays: dict, poses: dict, min_overlap: float) -> int:
    """Checks that elements sharing an id in consecutive frames lie on each other in the map
    frame; returns how many such pairs there were."""
    pairs, prev = 0, {}
    for stamp in sorted(arrays):
        frame, elements, _ = arrays[stamp]
        to_map = poses[stamp] if frame == BASE_FRAME else np.eye(4)
        now = {e.instance_id: _samples(transform_points(to_map, e.points)) for e in elements}
        for ident, pts in now.items():
            if ident in prev:
                pairs += 1
                assert overlap(pts, prev[ident], tol=1.0) >= min_overlap, (stamp, ident)
        prev = now
    return pairs


def test_demo_bag_carries_stable_gt_instance_ids(drive):
    gt = _arrays(drive, T.GT)
    assert len(gt) == FRAMES
    for _, elements, _ in gt.values():
        ids = [e.instance_id for e in elements]
        assert all(i > 0 for i in ids) and len(set(ids)) == len(ids)  # unique within a frame
    # the same ids recur, and the pieces with one id are one element of the world
    assert _same_id_pieces_overlap(gt, _poses(drive), min_overlap=0.5) > 2 * FRAMES


@pytest.fixture(scope="module")
def replays(drive, tmp_path_factory):
    root = tmp_path_factory.mktemp("tracking_offline")
    out = {}
    for on in (True, False):
        rec = root / ("on" if on else "off")
        summary = replay_offline(
            drive, rec, ReplayOptions(node_params=[*PARAMS, f"tracking:={str(on).lower()}"], progress=False)
        )
        out[on] = (rec, summary, score_bag(rec))
    return out


def test_offline_tracking_gives_stable_ids_hits_and_a_local_map(drive, replays):
    rec, summary, report = replays[True]
    assert summary["tracking"] == f"on (ego motion through {ODOM_FRAME})"  # the demo bag's odom frame
    outputs = _arrays(rec, T.ELEMENTS)
    assert len(outputs) == FRAMES
    first = outputs[min(outputs)][1]
    assert first == []  # min_hits 2: nothing is shown after one frame
    ids = {}
    for _, elements, msg in outputs.values():
        for e, m in zip(elements, msg.elements):
            assert e.instance_id > 0 and m.track_hits >= 2 and m.track_age >= m.track_hits
            ids[e.instance_id] = ids.get(e.instance_id, 0) + 1
    assert max(ids.values()) >= FRAMES - 2  # an element followed over the whole drive, one id
    assert _same_id_pieces_overlap(outputs, _poses(drive), min_overlap=0.5) > FRAMES
    local = _arrays(rec, LOCAL_MAP)
    assert local and all(frame == ODOM_FRAME for frame, _, _ in local.values())
    last = local[max(local)][1]
    assert 0 < len(last) <= 200 and all(e.instance_id > 0 for e in last)
    # per-frame outputs: no ids; tracking: ids that follow the GT and less jitter
    off_rec, off_summary, off = replays[False]
    assert off_summary["tracking"] == "off (tracking is false)"
    assert all(e.instance_id == 0 for _, els, _ in _arrays(off_rec, T.ELEMENTS).values() for e in els)
    t_on, t_off = report["temporal"], off["temporal"]
    assert t_on["identity"]["id_switches"] < t_off["identity"]["id_switches"]
    assert t_on["jitter"]["mean_jitter_m"] < t_off["jitter"]["mean_jitter_m"]
    assert off["temporal"]["consistency_mAP"]["mAP"] == pytest.approx(off["accuracy"]["all_frames"]["mAP"])


def test_node_tracks_through_dds(drive, tmp_path, ros_env, replays):
    """maptr-replay starts map_node (tracking on by default) and replays the drive over DDS."""
    rec = tmp_path / "live"
    argv = [
        str(resolve_executable("maptr_ros", "maptr-replay")),
        str(drive),
        "--out",
        str(rec),
        "--start-node",
        "--rate",
        "0.1",
        "--drain",
        "2",
        "--domain-id",
        ros_env["ROS_DOMAIN_ID"],
        "--no-progress",
    ] + [x for p in [*PARAMS, "image_qos:=reliable"] for x in ("--node-param", p)]
    run = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=400)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    outputs = _arrays(rec, T.ELEMENTS)
    assert len(outputs) >= 3
    ids: dict = {}
    for _, elements, _ in outputs.values():
        for e in elements:
            assert e.instance_id > 0 and e.hits >= 2
            ids[e.instance_id] = ids.get(e.instance_id, 0) + 1
    assert ids and max(ids.values()) >= len(outputs) - 2  # one element, one id, over the outputs
    assert _same_id_pieces_overlap(outputs, _poses(drive), min_overlap=0.5) >= len(outputs)
    report = score_bag(rec)
    assert report["temporal"]["tracked_outputs"] == sum(len(v[1]) for v in outputs.values())


def test_converted_nuscenes_bags_carry_stable_gt_instance_ids(tmp_path):
    from nuscenes_fixture import make_nuscenes_fixture

    info = make_nuscenes_fixture(tmp_path / "data")
    out = tmp_path / "bags"
    argv = [
        str(resolve_executable("maptr_ros", "maptr-convert-nuscenes")),
        "--dataroot",
        str(info["dataroot"]),
        "--version",
        info["version"],
        "--scenes",
        "scene-0061",
        "--keyframes-only",
        str(out),
    ]
    run = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    bag = out / "scene-0061"
    gt = _arrays(bag, T.GT)
    assert len(gt) == len(info["sample_tokens"]["scene-0061"])
    assert any(elements for _, elements, _ in gt.values())
    for _, elements, _ in gt.values():
        ids = [e.instance_id for e in elements]
        assert all(i > 0 for i in ids) and len(set(ids)) == len(ids)
    poses = {}
    for m in BagReader(bag).messages([T.TF]):
        from maptr_ros.geometry import transform_from_quat_xyzw

        for ts in m.decode().transforms:
            t, q = ts.transform.translation, ts.transform.rotation
            poses[M.stamp_ns(ts.header)] = transform_from_quat_xyzw([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
    # GT at the anchor camera's stamp: the nearest ego pose (the converter's rule: base_link there)
    stamps = np.array(sorted(poses))
    near = {s: poses[int(stamps[np.argmin(np.abs(stamps - s))])] for s in gt}
    assert _same_id_pieces_overlap(gt, near, min_overlap=0.5) >= 1
