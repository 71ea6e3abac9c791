"""nuScenes map GT and sample reading through nuscenes-devkit on the generated tiny dataset."""

import json
import math

import numpy as np
import pytest
from nuscenes_fixture import CAM_DT_US, SPEED, build_map, make_nuscenes_fixture
from shapely.geometry import LineString, Polygon

from maptr_ros.data import map_gt
from maptr_ros.data.nuscenes import NuScenesSamples, official_patch
from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.eval import formats
from maptr_ros.tools import eval as cli
from maptr_ros.tools.nuscenes_gt import main as nuscenes_main


@pytest.fixture(scope="module")
def fx(tmp_path_factory):
    return make_nuscenes_fixture(tmp_path_factory.mktemp("nuscenes"))


@pytest.fixture(scope="module")
def ds(fx):
    return NuScenesSamples(fx["dataroot"], fx["version"], split="all")


def _same_ring(a, b):
    """Closed rings equal up to the start vertex, same orientation."""
    a, b = np.asarray(a)[:-1], np.asarray(b)[:-1]
    if len(a) != len(b):
        return False
    return any(np.allclose(np.roll(a, k, axis=0), b, atol=1e-6) for k in range(len(a)))


def test_sample0_vectors_match_hand_computed(fx, ds):
    token = fx["sample_tokens"]["scene-0061"][0]
    vec = ds.sample(token)["vectors"]
    by_cls = {c: [v["pts"] for v in vec if v["cls"] == c] for c in range(4)}
    exp = {
        c: [np.array(p) for cc, p in fx["expected_sample0"] if cc == c and not isinstance(p, str)]
        for c in range(4)
    }
    assert [v["cls"] for v in vec] == sorted(v["cls"] for v in vec)  # grouped by class
    # dividers: road divider first, then the lane divider (official layer order)
    assert len(by_cls[0]) == 2
    np.testing.assert_allclose(by_cls[0][0], exp[0][1], atol=1e-6)
    np.testing.assert_allclose(by_cls[0][1], exp[0][0], atol=1e-6)
    # ped crossings: closed clockwise rings, the second cut at y = 30 and kept closed
    assert len(by_cls[1]) == 2
    for got, want in zip(by_cls[1], exp[1]):
        assert _same_ring(got, want), got
        assert not Polygon(got).exterior.is_ccw
    # boundaries: the union's exterior opened at the shrunk patch box; lane-polygon corners on
    # the curb stay as vertices ((13, 11), (6, 5), (13, 19))
    want_b = [
        exp[2][0],
        np.array([[14.8, 11.0], [13.0, 11.0], [6.0, 11.0], [6.0, 5.0], [6.0, -29.8]]),
        np.array([[6.0, 29.8], [6.0, 19.0], [13.0, 19.0], [14.8, 19.0]]),
    ]
    assert len(by_cls[2]) == 3
    for want in want_b:
        assert any(g.shape == want.shape and np.allclose(g, want, atol=1e-6) for g in by_cls[2]), want
    # centerlines: straight path, the turn, the southbound lane (driving direction)
    assert len(by_cls[3]) == 3
    np.testing.assert_allclose(by_cls[3][0], exp[3][0], atol=1e-6)
    np.testing.assert_allclose(by_cls[3][2], exp[3][1], atol=1e-6)
    turn = by_cls[3][1]
    np.testing.assert_allclose(turn[:2], [[3, -30], [3, 5]], atol=1e-6)
    np.testing.assert_allclose(turn[-1], [15, 15], atol=1e-6)
    arc = turn[2:-1]
    assert len(arc) >= 3
    np.testing.assert_allclose(np.hypot(arc[:, 0] - 13, arc[:, 1] - 5), 10.0, atol=2e-3)
    # simplify(0.2): the discretised quarter circle stays within 0.2 m of the polyline
    circle = np.stack(
        [13 - 10 * np.cos(np.linspace(0, np.pi / 2, 50)), 5 + 10 * np.sin(np.linspace(0, np.pi / 2, 50))], 1
    )
    assert max(LineString(turn).distance(LineString([p, p]).centroid) for p in circle) <= 0.2 + 1e-3


def _map_geometries():
    """Shapely geometries straight from the fixture's map JSON (no devkit)."""
    m = build_map()
    nodes = {n["token"]: (n["x"], n["y"]) for n in m["node"]}
    polys = {p["token"]: Polygon([nodes[t] for t in p["exterior_node_tokens"]]) for p in m["polygon"]}
    lines = {l["token"]: LineString([nodes[t] for t in l["node_tokens"]]) for l in m["line"]}
    return m, polys, lines


def _discretise(path):
    """The devkit's 0.5 m discretisation of our straight lines and right quarter circle."""
    L = sum(path["segment_length"])
    n = int(max(math.ceil(L / 0.5) + 1.5, 2))
    s = np.linspace(0, L, n)
    x, y, yaw = path["start_pose"]
    if path["shape"] == "LSL":
        return np.stack([x + s * math.cos(yaw), y + s * math.sin(yaw)], 1)
    r = path["radius"]
    cx, cy = x + r * math.sin(yaw), y - r * math.cos(yaw)  # centre to the right
    ang = yaw + math.pi / 2 - s / r
    return np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang)], 1)


@pytest.mark.parametrize("scene, idx", [("scene-0061", 1), ("scene-0061", 2), ("scene-0103", 1)])
def test_rotated_samples_match_rules_on_raw_geometry(fx, ds, scene, idx):
    token = fx["sample_tokens"][scene][idx]
    s = ds.sample(token)
    x, y, heading = fx["lidar_poses"][token]
    np.testing.assert_allclose(s["lidar2global"][:2, 3], [x, y], atol=1e-9)
    assert map_gt.patch_from_lidar2global(s["lidar2global"]).angle_deg == pytest.approx(heading - 90.0)
    # the reader takes the angle through a quaternion like the official converter: the same
    # patch to 1e-12 deg, but GEOS results can differ in degenerate vertices, so use that one
    patch = official_patch(s["lidar2global"])
    assert patch.angle_deg == pytest.approx(heading - 90.0)
    m, polys, lines = _map_geometries()
    lanes = [
        map_gt.LaneRecord(
            r["token"],
            _discretise(m["arcline_path_3"][r["token"]][0]),
            polygon=polys[r["polygon_token"]],
            incoming=m["connectivity"][r["token"]]["incoming"],
            outgoing=m["connectivity"][r["token"]]["outgoing"],
        )
        for layer in ("lane_connector", "lane")
        for r in m[layer]
    ]
    want = map_gt.vectorize_local_map(
        patch,
        dividers=[lines[r["line_token"]] for layer in ("road_divider", "lane_divider") for r in m[layer]],
        ped_crossings=[polys[r["polygon_token"]] for r in m["ped_crossing"]],
        road_polygons=[polys[r["polygon_token"]] for r in m["road_segment"]],
        lane_polygons=[polys[r["polygon_token"]] for r in m["lane"]],
        lanes=lanes,
    )
    got = s["vectors"]
    assert [v["cls"] for v in got] == [v["cls"] for v in want] and len(got) > 3
    for g, w in zip(got, want):
        np.testing.assert_allclose(g["pts"], w["pts"], atol=2e-3)


def test_empty_sample_has_no_vectors(fx, ds):
    assert ds.sample(fx["sample_tokens"]["scene-0103"][0])["vectors"] == []


def test_sample_dict_calibration_and_images(fx, ds):
    token = fx["sample_tokens"]["scene-0061"][1]
    s = ds.sample(token)
    rig = nuscenes_rig()
    n = len(fx["cam_names"])
    assert s["token"] == token and s["scene"] == "scene-0061" and s["cam_names"] == fx["cam_names"]
    assert s["intrinsics"].shape == (n, 3, 3) and s["cam2ego"].shape == (n, 4, 4)
    K = rig.intrinsics.copy()
    K[:, :2] *= 0.1
    np.testing.assert_allclose(s["intrinsics"], K, atol=1e-9)
    np.testing.assert_allclose(s["cam2ego"], rig.cam2ego, atol=1e-6)
    np.testing.assert_allclose(s["lidar2ego"], rig.lidar2ego, atol=1e-9)
    w, h = fx["image_size"]
    assert len(s["images"]) == n and all(im.shape == (h, w, 3) and im.dtype == np.uint8 for im in s["images"])
    assert s["images"][0][h // 2, 2].tolist() == pytest.approx([0, 0, 255], abs=30)  # BGR red edge
    # nuScenes cameras are not simultaneous: their own tokens, timestamps and ego poses
    dts = np.array([CAM_DT_US[c] for c in fx["cam_names"]])
    np.testing.assert_array_equal(s["cam_timestamps"] - s["timestamp"], dts)
    assert len(set(s["cam_tokens"])) == n and s["lidar_token"] not in s["cam_tokens"]
    heading = math.radians(fx["lidar_poses"][token][2])
    shift = s["cam_ego2global"][:, :2, 3] - s["ego2global"][:2, 3]
    np.testing.assert_allclose(
        shift, SPEED * dts[:, None] * 1e-6 * [math.cos(heading), math.sin(heading)], atol=1e-6
    )
    expect = np.linalg.inv(s["lidar2global"]) @ s["cam_ego2global"] @ s["cam2ego"]
    np.testing.assert_allclose(s["cam2lidar"], expect, atol=1e-9)
    assert all(p.endswith(".jpg") for p in s["image_paths"]) and s["lidar_path"].endswith(".pcd.bin")


def test_splits_and_no_images(fx):
    train = NuScenesSamples(fx["dataroot"], fx["version"], split="train", load_images=False)
    val = NuScenesSamples(fx["dataroot"], fx["version"], split="val", nusc=train.nusc)
    assert train.tokens == fx["sample_tokens"]["scene-0061"]
    assert val.tokens == fx["sample_tokens"]["scene-0103"]
    assert train[0]["images"] is None and len(train[0:2]) == 2
    gt = val.ground_truth(1)
    assert gt["images"] is None and gt["token"] == val.tokens[1] and len(gt["vectors"]) > 0
    with pytest.raises(ValueError, match="unknown split"):
        NuScenesSamples(fx["dataroot"], fx["version"], split="nope", nusc=train.nusc)
    with pytest.raises(ValueError, match="no nuScenes tables"):
        NuScenesSamples(fx["dataroot"], "v1.0-trainval")


def test_gt_json_and_perfect_predictions_score_one(fx, tmp_path, capsys):
    gt_path, calib_path = tmp_path / "gt.json", tmp_path / "calib.json"
    assert (
        nuscenes_main(
            [
                "--dataroot",
                fx["dataroot"],
                "--version",
                fx["version"],
                "--split",
                "all",
                "--out",
                str(gt_path),
                "--calib-out",
                str(calib_path),
            ]
        )
        == 0
    )
    doc = json.loads(gt_path.read_text())
    tokens = [t for sc in fx["scene_names"] for t in fx["sample_tokens"][sc]]
    assert [g["sample_token"] for g in doc["GTs"]] == tokens
    first = doc["GTs"][0]["vectors"]
    assert {v["cls_name"] for v in first} == {"divider", "ped_crossing", "boundary"}  # no centerline
    assert all(v["pts_num"] == len(v["pts"]) for v in first)
    calib = json.loads(calib_path.read_text())
    assert calib["samples"][0]["token"] == tokens[0] and len(calib["samples"][0]["intrinsics"]) == 6
    # the GT itself as predictions scores AP 1 on every class
    gts, _ = formats.read_gt_json(str(gt_path))
    preds = {t: [(c, 1.0, p) for c, p in items] for t, items in gts.items()}
    formats.write_results_json(str(tmp_path / "pred.json"), preds, ("divider", "ped_crossing", "boundary"))
    out = tmp_path / "m.json"
    assert cli.main(["--gt", str(gt_path), "--pred", str(tmp_path / "pred.json"), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["mAP"] == pytest.approx(1.0)


def test_fixture_sweeps_chain_in_time_order(tmp_path):
    from nuscenes.nuscenes import NuScenes

    info = make_nuscenes_fixture(tmp_path / "nusc", image_scale=0.05, sweeps_per_sample=2)
    nusc = NuScenes(info["version"], info["dataroot"], verbose=False)
    first = nusc.get("sample", info["sample_tokens"]["scene-0061"][0])
    for ch in ("CAM_FRONT", "LIDAR_TOP"):
        chain, tok = [], first["data"][ch]
        while tok:
            sd = nusc.get("sample_data", tok)
            chain.append(sd)
            tok = sd["next"]
        assert [sd["is_key_frame"] for sd in chain] == [True, False, False] * 2 + [True]
        stamps = [sd["timestamp"] for sd in chain]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    ds = NuScenesSamples(info["dataroot"], info["version"], scenes=["scene-0061"], nusc=nusc)
    s = ds[1]
    assert s["images"][0].shape == (45, 80, 3)
    np.testing.assert_allclose(s["lidar2global"][:2, 3], info["lidar_poses"][s["token"]][:2], atol=1e-9)


# ------------------------------------------------------------------------------------------
# lane ground truth (the converter's /map/gt_lanes, /map/gt_drivable)


def _lane_gt(fx, ds, scene, idx, ids=None):
    from maptr_ros.bag.nuscenes_gt import sample_lane_gt

    return sample_lane_gt(ds, ds.calibration(fx["sample_tokens"][scene][idx]), ids)


def test_sample0_lanes_match_the_map(fx, ds):
    """Sample 0 (local = global - (500, 500)): the six lanes and connectors of the fixture with
    their centre lines (driving direction), polygon edges, kinds, neighbours and links."""
    from maptr_ros.lanes.lane import (
        CHANGE_FORBIDDEN,
        CHANGE_UNKNOWN,
        KIND_BOUNDARY,
        KIND_DIVIDER,
        KIND_UNKNOWN,
    )

    gt = _lane_gt(fx, ds, "scene-0061", 0)
    tok = fx["lane_tokens"]
    by = {name: next(g for g in gt.lanes if gt.names[g.id] == t) for name, t in tok.items()}
    assert len(gt.lanes) == 6 and sorted(gt.by_name) == sorted(tok.values())
    assert gt.connectors == {by["CS"].id, by["CR"].id}
    assert sorted(g.id for g in gt.lanes) == list(range(1, 7))
    # centre lines cut by the patch (|y| <= 30), in driving direction, ~0.5 m apart
    straight = {
        "N": ((3, -30), (3, 5)),
        "CS": ((3, 5), (3, 15)),
        "N2": ((3, 15), (3, 30)),
        "S": ((-3, 30), (-3, -30)),
    }
    for name, (a, b) in straight.items():
        c = by[name].centerline
        np.testing.assert_allclose(c[[0, -1], :2], [a, b], atol=1e-6)
        np.testing.assert_allclose(c[:, 0], a[0], atol=1e-6)
        np.testing.assert_allclose(c[:, 2], 0.0)
        assert np.all(np.abs(np.diff(c[:, 1])) <= 0.5 + 1e-9) and np.ptp(np.sign(np.diff(c[:, 1]))) == 0
    arc = by["CR"].centerline  # quarter circle of radius 10 about (13, 5); 0.5 m chords: sagitta 3 mm
    np.testing.assert_allclose(arc[[0, -1], :2], [[3, 5], [13, 15]], atol=1e-6)
    np.testing.assert_allclose(np.hypot(arc[:, 0] - 13, arc[:, 1] - 5), 10.0, atol=5e-3)
    np.testing.assert_allclose(by["E"].centerline[[0, -1], :2], [[13, 15], [15, 15]], atol=1e-6)
    # borders: the polygons' edges; N [0, 6] x, S [-6, 0] x (left = +x driving south)
    for name, left_x, right_x in (("N", 0, 6), ("CS", 0, 6), ("N2", 0, 6), ("S", 0, -6)):
        lane = by[name]
        np.testing.assert_allclose(lane.left_border[:, 0], left_x, atol=1e-6)
        np.testing.assert_allclose(lane.right_border[:, 0], right_x, atol=1e-6)
        np.testing.assert_allclose(lane.left_border[:, 1], lane.centerline[:, 1], atol=1e-6)
        assert lane.width == pytest.approx(6.0, abs=1e-6)
    np.testing.assert_allclose(by["E"].left_border[:, 1], 19.0, atol=1e-6)
    np.testing.assert_allclose(by["E"].right_border[:, 1], 11.0, atol=1e-6)
    # kinds: the divider x = 500 (N: its record's painted segments; S: only NIL segments, the
    # divider layer's line), the kerbs; connectors none (the scorer's connector rule)
    for name in ("N", "N2", "S"):
        assert (by[name].left_kind, by[name].right_kind) == (KIND_DIVIDER, KIND_BOUNDARY), name
        assert (by[name].left_change, by[name].right_change) == (CHANGE_UNKNOWN, CHANGE_FORBIDDEN)
    assert (by["E"].left_kind, by["E"].right_kind) == (KIND_BOUNDARY, KIND_BOUNDARY)
    for name in ("CS", "CR"):
        assert (by[name].left_kind, by[name].right_kind) == (KIND_UNKNOWN, KIND_UNKNOWN)
        assert by[name].left_neighbor == by[name].right_neighbor == 0
    # neighbours across the divider (S: N holds 35 of its 60 m, more than half); none across kerbs
    assert by["N"].left_neighbor == by["S"].id and by["N2"].left_neighbor == by["S"].id
    assert by["S"].left_neighbor == by["N"].id
    assert all(by[n].right_neighbor == 0 for n in ("N", "N2", "S", "E"))
    # lane graph: N -> CS -> N2, N -> CR -> E
    assert sorted(by["N"].successors) == sorted([by["CS"].id, by["CR"].id])
    assert by["CS"].successors == [by["N2"].id] and by["CR"].successors == [by["E"].id]
    assert by["N2"].predecessors == [by["CS"].id] and by["E"].predecessors == [by["CR"].id]
    assert by["N"].predecessors == [] and by["S"].successors == by["S"].predecessors == []
    assert all(g.directed and g.confidence == 1.0 for g in gt.lanes)
    # drivable: main road |x| <= 6 over the 60 m, side road x 6..15, y 11..19 (patch-cut)
    assert gt.drivable.area == pytest.approx(12 * 60 + 9 * 8, abs=1e-6)
    from shapely.geometry import Point

    assert gt.drivable.contains(Point(10, 15)) and not gt.drivable.contains(Point(10, 0))


def test_lane_ids_stable_across_frames_and_empty_frame(fx, ds):
    from maptr_ros.lanes.nuscenes_gt import LaneIds

    ids = LaneIds()
    frames = [_lane_gt(fx, ds, "scene-0061", i, ids) for i in range(3)]
    for gt in frames:
        for lane in gt.lanes:
            assert gt.by_name[gt.names[lane.id]] == lane.id
            assert ids(gt.names[lane.id]) == lane.id  # the registry gives the same id again
    tokens = [set(gt.by_name) for gt in frames]
    common = set.intersection(*tokens)
    assert common and all(len({gt.by_name[t] for gt in frames}) == 1 for t in common)
    far = _lane_gt(fx, ds, "scene-0103", 0)
    assert far.lanes == [] and far.drivable.is_empty


def test_border_kind_rules():
    """A painted segment of the record makes a divider even away from the divider layer's lines;
    NIL segments do not; the road's edge makes a kerb; anything else is unknown."""
    from maptr_ros.lanes.lane import KIND_BOUNDARY, KIND_DIVIDER, KIND_UNKNOWN
    from maptr_ros.lanes.nuscenes_gt import border_kind

    border = np.stack([np.zeros(11), np.linspace(0, 10, 11), np.zeros(11)], 1)
    divider, edge = LineString([(0.3, -5), (0.3, 15)]), LineString([(-0.4, 0), (-0.4, 6)])
    far = LineString([(5, 0), (5, 10)])
    painted = {"left_lane_divider_segments": [{"node_token": "a", "segment_type": "SINGLE_SOLID_WHITE"}]}
    nil = {"left_lane_divider_segments": [{"node_token": "a", "segment_type": "NIL"}]}
    assert border_kind(painted, "left", border, far, far) == KIND_DIVIDER
    assert border_kind(painted, "right", border, far, far) == KIND_UNKNOWN
    assert border_kind(nil, "left", border, divider, far) == KIND_DIVIDER
    assert border_kind(nil, "left", border, far, edge) == KIND_BOUNDARY  # 7 of 11 points within 0.5 m
    assert border_kind({}, "left", border, far, LineString([(-0.4, 0), (-0.4, 4)])) == KIND_UNKNOWN
