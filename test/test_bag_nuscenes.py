"""maptr-convert-nuscenes on the generated nuScenes-format fixture."""

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from nuscenes_fixture import make_nuscenes_fixture

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.inputs import load_transforms
from maptr_ros.bag.io import BagReader, BagWriter
from maptr_ros.geometry import transform_points
from maptr_ros.ros_process import resolve_executable
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, MAP_FRAME, ROS_CAMERA_NAMES

pytestmark = pytest.mark.slow


def _run_tool(tool, *args, timeout=300):
    """An installed tool (ament index, like ``ros2 run``)."""
    argv = [str(resolve_executable("maptr_ros", tool)), *map(str, args)]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def _convert(*args, timeout=300):
    return _run_tool("maptr-convert-nuscenes", *args, timeout=timeout)


def _lidar_from_base(nusc, tf, token, stamp_ns):
    """T_lidar(t_lidar)_base(t_stamp) (4x4) through the bag's own transforms."""
    lidar_sd = nusc.get("sample_data", nusc.get("sample", token)["data"]["LIDAR_TOP"])
    t_lidar = lidar_sd["timestamp"] * 1000
    return np.linalg.inv(tf.lookup(MAP_FRAME, LIDAR_FRAME, t_lidar)) @ tf.lookup(
        MAP_FRAME, BASE_FRAME, stamp_ns
    )


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    root = tmp_path_factory.mktemp("nuscenes")
    info = make_nuscenes_fixture(root / "data")
    out = root / "bags"
    run = _convert(
        *[
            "--dataroot",
            info["dataroot"],
            "--version",
            info["version"],
            "--scenes",
            "scene-0061",
            "scene-0103",
            str(out),
        ]
    )
    assert run.returncode == 0, run.stderr
    return info, out


def test_one_bag_per_scene_with_every_stream(converted):
    info, out = converted
    from nuscenes.nuscenes import NuScenes

    nusc = NuScenes(version=info["version"], dataroot=info["dataroot"], verbose=False)
    for scene in ("scene-0061", "scene-0103"):
        bag = out / scene
        assert (bag / "metadata.yaml").is_file()
        reader = BagReader(bag, strict=True)
        n = len(info["sample_tokens"][scene])
        msgs = reader.read()
        assert sum(m.topic == T.GT for m in msgs) == n
        for cam in ROS_CAMERA_NAMES:
            images = [m for m in msgs if m.topic == T.image_topic(cam)]
            infos = [m.decode() for m in msgs if m.topic == T.info_topic(cam)]
            assert len(images) == len(infos) == n
            for tok, img in zip(info["sample_tokens"][scene], images):
                sd = nusc.get("sample_data", nusc.get("sample", tok)["data"][cam.upper()])
                decoded = img.decode()
                # original JPEG bytes, stamped with the sample_data's own timestamp
                assert bytes(decoded.data) == (Path(info["dataroot"]) / sd["filename"]).read_bytes()
                assert M.stamp_ns(decoded.header) == sd["timestamp"] * 1000 == img.log_time
                assert decoded.header.frame_id == cam
                cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
                k = M.intrinsics_of(infos[0])
                np.testing.assert_allclose(k, np.asarray(cs["camera_intrinsic"]))
                assert (infos[0].width, infos[0].height) == tuple(info["image_size"])
        # every camera / lidar sample_data has its own ego pose on /tf, base_link -> sensors static
        tf = load_transforms(reader)
        for tok in info["sample_tokens"][scene]:
            for ch in list(info["cam_names"]) + ["LIDAR_TOP"]:
                sd = nusc.get("sample_data", nusc.get("sample", tok)["data"][ch])
                pose = nusc.get("ego_pose", sd["ego_pose_token"])
                got = tf.lookup(MAP_FRAME, BASE_FRAME, sd["timestamp"] * 1000)
                np.testing.assert_allclose(got[:3, 3], pose["translation"], atol=1e-9)
        static = [m.decode() for m in msgs if m.topic == T.TF_STATIC]
        assert len(static) == 1
        assert {t.child_frame_id for t in static[0].transforms} == set(ROS_CAMERA_NAMES) | {LIDAR_FRAME}


def test_ground_truth_at_key_frames(converted):
    """/map/gt is stamped like the key frame's CAM_FRONT image and, moved back through the bag's
    own transforms into the LiDAR frame at the LiDAR's time, equals the extractor's vectors."""
    from maptr_ros.data.nuscenes import NuScenesSamples

    info, out = converted
    samples = NuScenesSamples(info["dataroot"], info["version"], scenes=["scene-0061"], load_images=False)
    reader = BagReader(out / "scene-0061")
    tf = load_transforms(reader)
    gts = [m.decode() for m in reader.messages([T.GT])]
    assert len(gts) == len(samples)
    for tok, gt in zip(samples.tokens, gts):
        calib = samples.calibration(tok)
        expected = samples.vectors(tok)
        assert M.stamp_ns(gt.header) == calib["cam_timestamps"][0] * 1000  # CAM_FRONT
        assert gt.header.frame_id == BASE_FRAME
        lidar_from_base = _lidar_from_base(samples.nusc, tf, tok, M.stamp_ns(gt.header))
        got = M.elements_of(gt)
        assert [e.class_id for e in got] == [v["cls"] for v in expected]
        for e, v in zip(got, expected):
            assert e.score == 1.0
            np.testing.assert_allclose(
                transform_points(lidar_from_base, e.points)[:, :2], v["pts"], atol=1e-6
            )
    # sample 0 is the hand-computed one of the fixture
    assert len(gts[0].elements) == len(info["expected_sample0"])


ROAD_RECTS = ((494, 400, 506, 600), (506, 511, 560, 519))
"""The fixture's road surface (road segments ∪ lanes), global x0, y0, x1, y1."""


def test_lane_ground_truth_at_key_frames(converted):
    """/map/gt_lanes and /map/gt_drivable come with every /map/gt (same stamp and frame); moved back
    through the bag's transforms into the LiDAR frame, the lanes are the map's (``sample_lane_gt``:
    six with the lane graph N -> CS / CR, ids per token across the bag) and the grid's cells are
    free exactly on the fixture's road rectangles, unknown outside the model's range."""
    from maptr_ros.bag.lane_score import read_lane_topics
    from maptr_ros.bag.nuscenes_gt import sample_lane_gt
    from maptr_ros.data.nuscenes import NuScenesSamples, official_patch
    from maptr_ros.lanes.drivable import FREE, OCCUPIED, UNKNOWN
    from maptr_ros.lanes.nuscenes_gt import LaneIds

    info, out = converted
    samples = NuScenesSamples(info["dataroot"], info["version"], scenes=["scene-0061"], load_images=False)
    bag = out / "scene-0061"
    reader = BagReader(bag)
    tf = load_transforms(reader)
    gt_stamps = [M.stamp_ns(m.decode().header) for m in reader.messages([T.GT])]
    lanes, grids, lane_frame, grid_frame = read_lane_topics(bag, T.GT_LANES, T.GT_DRIVABLE)
    assert sorted(lanes) == sorted(grids) == gt_stamps and len(gt_stamps) == len(samples)
    assert lane_frame == grid_frame == BASE_FRAME
    assert all(m.decode().model_name == T.GT_MODEL_NAME for m in reader.messages([T.GT_LANES]))
    ids, outside = LaneIds(), 0
    for tok, stamp in zip(samples.tokens, gt_stamps):
        calib = samples.calibration(tok)
        want = sample_lane_gt(samples, calib, ids)
        lidar_from_base = _lidar_from_base(samples.nusc, tf, tok, stamp)
        got = lanes[stamp]
        assert len(got) == len(want.lanes) == 6
        for g, w in zip(got, want.lanes):
            assert g.id == w.id and g.directed and g.confidence == 1.0
            for name in ("centerline", "left_border", "right_border"):
                moved = transform_points(lidar_from_base, getattr(g, name))[:, :2]
                np.testing.assert_allclose(moved, getattr(w, name)[:, :2], atol=1e-6)
            assert g.width == pytest.approx(w.width, abs=1e-6)
            assert (g.left_kind, g.right_kind, g.left_neighbor, g.right_neighbor) == (
                w.left_kind,
                w.right_kind,
                w.left_neighbor,
                w.right_neighbor,
            )
            assert (g.successors, g.predecessors) == (w.successors, w.predecessors)
        by_token = {want.names[g.id]: g for g in got}
        n, cs, cr = (by_token[info["lane_tokens"][k]] for k in ("N", "CS", "CR"))
        assert sorted(n.successors) == sorted([cs.id, cr.id])
        # the grid: cell centres -> LiDAR frame -> global, against the rectangles (0.3 m margin
        # around every edge, where a 0.2 m cell may fall either way)
        data, ox, oy, res = grids[stamp]
        assert res == pytest.approx(0.2)
        h, w = data.shape
        gx, gy = np.meshgrid(ox + (np.arange(w) + 0.5) * res, oy + (np.arange(h) + 0.5) * res)
        local = transform_points(lidar_from_base, np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1))
        patch = official_patch(calib["lidar2global"])
        a = np.radians(patch.angle_deg)
        x = patch.x + np.cos(a) * local[:, 0] - np.sin(a) * local[:, 1]
        y = patch.y + np.sin(a) * local[:, 0] + np.cos(a) * local[:, 1]
        cells = data.ravel()
        margin = 0.3
        in_range = (np.abs(local[:, 0]) < 15 - margin) & (np.abs(local[:, 1]) < 30 - margin)
        out_range = (np.abs(local[:, 0]) > 15 + margin) | (np.abs(local[:, 1]) > 30 + margin)
        road = np.zeros(len(x), bool)
        near_edge = np.zeros(len(x), bool)
        for x0, y0, x1, y1 in ROAD_RECTS:
            road |= (x > x0) & (x < x1) & (y > y0) & (y < y1)
            inner = (x > x0 + margin) & (x < x1 - margin) & (y > y0 + margin) & (y < y1 - margin)
            outer = (x > x0 - margin) & (x < x1 + margin) & (y > y0 - margin) & (y < y1 + margin)
            near_edge |= outer & ~inner
        sure = in_range & ~near_edge
        assert np.all(cells[sure & road] == FREE) and np.all(cells[sure & ~road] == OCCUPIED)
        assert np.all(cells[out_range] == UNKNOWN)
        assert (sure & road).sum() > 5000 and (sure & ~road).sum() > 5000
        unknown = cells == UNKNOWN
        assert np.all((np.abs(local[unknown, 0]) > 15) | (np.abs(local[unknown, 1]) > 30))
        outside += int(unknown.sum())
    assert outside > 0  # the grid is the range's bounding box on whole cells: a strip lies outside


def _recording(bag, out, lane_filter=None):
    """A recording whose outputs are ``bag``'s ground truth (``/map/elements`` = ``/map/gt``,
    ``/map/lanes`` = ``/map/gt_lanes`` with the lanes ``lane_filter`` keeps, ``/map/drivable`` =
    ``/map/gt_drivable``)."""
    from rclpy.serialization import serialize_message

    from maptr_ros.bag.typestore import LANE_ARRAY
    from maptr_ros.ros.convert import ns_to_time
    from maptr_ros.ros.lane_messages import lanes_to_msg

    renames = {T.GT: T.ELEMENTS, T.GT_LANES: T.LANES, T.GT_DRIVABLE: T.DRIVABLE}
    with BagWriter(out) as writer:
        for m in BagReader(bag).messages(list(renames)):
            if m.topic == T.GT_LANES and lane_filter is not None:
                from maptr_ros.ros.lane_messages import lane_from_msg

                msg = m.decode()
                kept = [g for g in map(lane_from_msg, msg.lanes) if lane_filter(g)]
                stamp = ns_to_time(M.stamp_ns(msg.header))
                data = serialize_message(lanes_to_msg(kept, stamp, msg.header.frame_id, "road only"))
                writer.write_raw(T.LANES, LANE_ARRAY, m.log_time, data)
            else:
                writer.write_raw(renames[m.topic], m.msgtype, m.log_time, m.data)
    return out


def test_lane_ground_truth_scores_full_marks(converted, tmp_path):
    """maptr-score-bag on a recording whose outputs are the converted bag's own ground truth,
    against the converted bag: lane AP 100 over all lanes, every neighbour link right, drivable IoU
    1; the road-lane AP (connectors and lanes under ``min_lane_length`` left out of the GT) is 100
    for outputs holding just those lanes (the connectors among the outputs would be false
    positives there)."""
    from maptr_ros.bag.lane_score import read_lane_topics, score_lanes
    from maptr_ros.lanes.config import LaneConfig
    from maptr_ros.lanes.lane import KIND_UNKNOWN

    _, out = converted
    bag = out / "scene-0061"
    min_len = LaneConfig().min_lane_length

    def is_road(g):
        return (g.left_kind, g.right_kind) != (KIND_UNKNOWN, KIND_UNKNOWN) and g.length >= min_len

    rec = _recording(bag, tmp_path / "rec")
    run = _run_tool("maptr-score-bag", rec, "--gt", bag, "--json", tmp_path / "report.json")
    assert run.returncode == 0, run.stderr
    lanes = json.loads((tmp_path / "report.json").read_text())["lanes"]
    assert lanes["problems"] == [] and lanes["frames"] == lanes["frames_with_lanes"] == 3
    gts = list(read_lane_topics(bag, T.GT_LANES, T.GT_DRIVABLE)[0].values())
    assert lanes["lane_AP"]["all"]["num_gts"] == sum(map(len, gts)) == 18
    road_gts = sum(is_road(g) for frame in gts for g in frame)
    assert lanes["lane_AP"]["road"]["num_gts"] == road_gts >= 9  # N, N2 and S in each frame
    assert lanes["lane_AP"]["all"]["AP"] == pytest.approx(1.0, abs=1e-6)  # float32 AP
    links = lanes["neighbour_links"]
    assert links["total"] > 0 and links["correct"] == links["total"]
    assert lanes["drivable"] == {"iou": pytest.approx(1.0, abs=1e-12), "frames_with_grid": 3}
    assert "all lanes incl. junction connectors 100.0" in run.stdout and "drivable IoU 1.000" in run.stdout
    road = score_lanes(_recording(bag, tmp_path / "road", is_road), bag)
    assert road["lane_AP"]["road"]["AP"] == pytest.approx(1.0, abs=1e-6)  # float32 AP
    assert road["lane_AP"]["road"]["num_gts"] == road_gts


def test_unknown_scene_is_a_clear_error(converted, tmp_path):
    info, _ = converted
    run = _convert(
        "--dataroot", info["dataroot"], "--version", info["version"], "--scenes", "scene-9999", tmp_path / "x"
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.startswith("maptr-convert-nuscenes: ") and "scene-9999" in run.stderr
    with pytest.raises(ValueError, match="scene-9999"):
        from maptr_ros.bag.nuscenes_to_bag import convert

        convert(info["dataroot"], info["version"], ["scene-9999"], tmp_path / "y", progress=False)


@pytest.mark.parametrize("damage", ["truncated", "empty"])
def test_broken_table_names_the_file(converted, tmp_path, damage):
    """A truncated or empty table (JSON) is one line naming that file, exit 1, no traceback."""
    info, _ = converted
    root = tmp_path / "data"
    shutil.copytree(Path(info["dataroot"]) / info["version"], root / info["version"])
    table = root / info["version"] / "sample_data.json"
    text = table.read_text()
    table.write_text(text[: len(text) // 2] if damage == "truncated" else "")
    run = _convert(
        "--dataroot", root, "--version", info["version"], "--scenes", "scene-0061", tmp_path / "out"
    )
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert str(table) in run.stderr
    assert ("empty" if damage == "empty" else "truncated") in run.stderr
    assert not (tmp_path / "out").exists()
