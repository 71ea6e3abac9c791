"""Synthetic world: rig, determinism, splits, tokens/timestamps, GT drawn from the painted geometry."""

import numpy as np
import pytest
from shapely.geometry import Point
from shapely.ops import unary_union

from maptr_ros.data.rig import load_rig_yaml, nuscenes_rig
from maptr_ros.data.synthetic import SyntheticDataset, make_scene
from maptr_ros.data.synthetic.dataset import ego_pose_matrix
from maptr_ros.data.synthetic.paint import divider_paint
from maptr_ros.data.synthetic.renderer import Renderer
from maptr_ros.geometry import lidar2img
from maptr_ros.vocabulary import CAM_NAMES

SCALE = 0.16


def test_rig_matches_yaml_and_frames():
    rig = nuscenes_rig()
    yml = load_rig_yaml("config/rig_nuscenes.yaml")
    assert yml.cam_names == rig.cam_names == CAM_NAMES
    np.testing.assert_allclose(yml.cam2ego, rig.cam2ego, atol=1e-8)
    np.testing.assert_allclose(yml.intrinsics, rig.intrinsics, atol=1e-8)
    np.testing.assert_allclose(yml.lidar2ego, rig.lidar2ego, atol=1e-8)
    # lidar x = -ego y, lidar y = ego x
    np.testing.assert_allclose(rig.lidar2ego[:3, :3] @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(rig.lidar2ego[:3, :3] @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    # optical axes: front looks along +x, back along -x, optical y points down
    yaw = {n: np.degrees(np.arctan2(T[1, 2], T[0, 2])) for n, T in zip(rig.cam_names, rig.cam2ego)}
    assert abs(yaw["CAM_FRONT"]) < 2 and abs(abs(yaw["CAM_BACK"]) - 180) < 2
    assert 45 < yaw["CAM_FRONT_LEFT"] < 65 and -65 < yaw["CAM_FRONT_RIGHT"] < -45
    assert all(T[2, 1] < -0.99 for T in rig.cam2ego)
    small = rig.scaled(SCALE)
    assert (small.width, small.height) == (256, 144)
    np.testing.assert_allclose(small.intrinsics[:, :2], rig.intrinsics[:, :2] * SCALE)


def test_rig_yaml_errors_name_the_file(tmp_path):
    bad = tmp_path / "rig.yaml"
    bad.write_text("cameras: [{name: A, intrinsics: [[1, 0], [0, 1]], cam2ego: [[1]]}]\nlidar2ego: [[1]]\n")
    with pytest.raises(ValueError, match="rig.yaml"):
        load_rig_yaml(str(bad))


def test_sample_contract_tokens_and_timestamps():
    ds = SyntheticDataset("train", num_scenes=2, frames_per_scene=3, seed=5, image_scale=SCALE)
    assert len(ds) == 6
    s = ds[1]
    assert s["cam_names"] == list(CAM_NAMES)
    assert len(s["images"]) == 6 and all(
        im.shape == (144, 256, 3) and im.dtype == np.uint8 for im in s["images"]
    )
    assert s["intrinsics"].shape == (6, 3, 3) and s["cam2ego"].shape == (6, 4, 4)
    assert s["lidar2ego"].shape == (4, 4) and s["ego2global"].shape == (4, 4)
    assert s["depth"].shape == (6, 144, 256) and s["depth"].dtype == np.float32
    assert s["vectors"] and {v["cls"] for v in s["vectors"]} <= {0, 1, 2, 3}
    assert all(v["pts"].dtype == np.float64 and v["pts"].shape[1] == 2 for v in s["vectors"])
    assert any(v["cls"] == 2 for v in s["vectors"])  # the ego is on a road: boundaries in range
    gts = [ds.ground_truth(i) for i in range(len(ds))]
    assert len({g["token"] for g in gts}) == 6
    assert gts[1]["timestamp"] - gts[0]["timestamp"] == 83333
    assert gts[2]["timestamp"] - gts[0]["timestamp"] == 166667
    assert gts[0]["scene"] != gts[3]["scene"]
    again = SyntheticDataset("train", num_scenes=2, frames_per_scene=3, seed=5, image_scale=SCALE)
    assert again.ground_truth(4)["token"] == gts[4]["token"]


def test_deterministic_by_seed():
    a = SyntheticDataset("val", num_scenes=1, frames_per_scene=2, seed=3, image_scale=SCALE)[1]
    b = SyntheticDataset("val", num_scenes=1, frames_per_scene=2, seed=3, image_scale=SCALE)[1]
    c = SyntheticDataset("val", num_scenes=1, frames_per_scene=2, seed=4, image_scale=SCALE)[1]
    for x, y in zip(a["images"], b["images"]):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a["depth"], b["depth"])
    assert len(a["vectors"]) == len(b["vectors"])
    for u, v in zip(a["vectors"], b["vectors"]):
        assert u["cls"] == v["cls"]
        np.testing.assert_array_equal(u["pts"], v["pts"])
    assert not np.array_equal(a["ego2global"], c["ego2global"])


def test_splits_never_share_a_layout():
    train = [make_scene(0, "train", i, 5).layout for i in range(6)]
    val = [make_scene(0, "val", i, 5).layout for i in range(6)]
    for t in train:
        for v in val:
            assert t.name != v.name
            # different layouts: the road surfaces hardly overlap (they are placed independently)
            assert not np.allclose(t.center, v.center)
            assert t.drivable.symmetric_difference(v.drivable).area > 0.5 * t.drivable.area
    kinds = {lay.kind for lay in train + val}
    assert len(kinds) >= 2


def test_drive_is_a_12hz_trajectory_on_the_road():
    scene = make_scene(1, "train", 0, 24, kind="crossing")
    step = np.linalg.norm(np.diff(scene.poses[:, :2], axis=0), axis=1)
    assert np.all(step > 1.5 / 12) and np.all(step < 13.0 / 12)  # 1.5 .. 13 m/s
    for x, y, _ in scene.poses:
        assert scene.layout.drivable.contains(Point(x, y))


def test_drives_are_smooth():
    """No jumps: bounded yaw rate and acceleration over many drives (turns and lane changes)."""
    for j in range(16):
        poses = make_scene(0, "train", j, 40).poses  # scene 12 once had a lane-change jump
        yaw_rate = np.abs(np.diff(np.unwrap(poses[:, 2]))) * 12
        speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) * 12
        assert yaw_rate.max() < np.deg2rad(60), j
        assert np.abs(np.diff(speed)).max() * 12 < 4.0, j


def _marking_geometry(layout, colour):
    polys = [p for d in layout.dividers if d.color == colour for p in divider_paint(d)]
    return unary_union(polys)


@pytest.mark.parametrize("seed", [2, 6])
def test_gt_vectors_land_on_painted_pixels(seed):
    """Project GT dividers / boundaries into the cameras: the rendered pixels are paint / kerb."""
    scene = make_scene(seed, "train", 0, 2, kind="road")
    layout = scene.layout
    rig = nuscenes_rig()
    renderer = Renderer(rig, 0.5, supersample=1, noise=0.0)
    ego2global = ego_pose_matrix(scene.poses[0])
    images, depth = renderer.render(layout, ego2global, [], np.random.default_rng(0))
    ds = SyntheticDataset("train", 1, 2, seed=seed, image_scale=0.5, kind="road")
    vectors = ds.ground_truth(0)["vectors"]
    lidar2global = ego2global @ rig.lidar2ego
    P = lidar2img(renderer.rig.intrinsics, renderer.rig.cam2ego, rig.lidar2ego)
    ground_z = -rig.lidar2ego[2, 3]
    paint = unary_union([p for d in layout.dividers for p in divider_paint(d)])
    asphalt = np.asarray(layout.style["asphalt"]) * layout.style["light"]
    checked = {0: 0, 2: 0}
    for v in vectors:
        if v["cls"] not in checked:
            continue
        line_pts = v["pts"]
        seg = np.linalg.norm(np.diff(line_pts, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(seg)])
        t = np.linspace(0, s[-1], 60)
        pts = np.stack([np.interp(t, s, line_pts[:, 0]), np.interp(t, s, line_pts[:, 1])], axis=1)
        for x, y in pts:
            if not 4.0 < y < 14.0:  # ahead of the car, in CAM_FRONT, well resolved
                continue
            g = lidar2global @ [x, y, ground_z, 1.0]
            if v["cls"] == 0 and not paint.contains(Point(g[0], g[1]).buffer(0.02)):
                continue  # gap of a dashed line
            uvw = P[0] @ [x, y, ground_z, 1.0]
            u, w = uvw[0] / uvw[2], uvw[1] / uvw[2]
            iu, iv = int(round(u)), int(round(w))
            if not (0 <= iu < images[0].shape[1] and 0 <= iv < images[0].shape[0]):
                continue
            if v["cls"] == 0:  # paint: much brighter than the asphalt (white) or yellow, within 1 px
                win = images[0][max(iv - 1, 0) : iv + 2, max(iu - 1, 0) : iu + 2].reshape(-1, 3).astype(float)
                is_white = win.mean(axis=1).max() > asphalt.mean() + 50
                is_yellow = (win[:, 2] - win[:, 0]).max() > 60
                assert is_white or is_yellow, (win, asphalt)
            else:  # boundary: asphalt on the road side, the (brighter) kerb band just outside
                k = min(np.searchsorted(s, np.interp(y, pts[:, 1], t)), len(line_pts) - 1)
                d = line_pts[max(k, 1)] - line_pts[max(k, 1) - 1]
                n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
                sides = []
                for off in (0.2, -0.2):
                    q = np.array([x, y]) + off * n
                    gq = lidar2global @ [q[0], q[1], ground_z, 1.0]
                    pq = P[0] @ [q[0], q[1], ground_z, 1.0]
                    iu2, iv2 = int(round(pq[0] / pq[2])), int(round(pq[1] / pq[2]))
                    if not (1 <= iu2 < images[0].shape[1] - 1 and 1 <= iv2 < images[0].shape[0] - 1):
                        break
                    win = images[0][iv2 - 1 : iv2 + 2, iu2 - 1 : iu2 + 2].reshape(-1, 3).astype(float)
                    sides.append((layout.drivable.contains(Point(gq[0], gq[1])), win.mean()))
                if len(sides) < 2:
                    continue
                assert sides[0][0] != sides[1][0]  # one side on the road, one off it
                road = [m for inside, m in sides if inside][0]
                kerb = [m for inside, m in sides if not inside][0]
                assert kerb > road + 25, (road, kerb)
                assert abs(depth[0][iv, iu] - uvw[2]) < 0.05 * uvw[2]
            checked[v["cls"]] += 1
    assert checked[0] >= 5 and checked[2] >= 2, checked


def test_depth_maps():
    scene = make_scene(4, "train", 0, 2)
    renderer = Renderer(nuscenes_rig(), 0.2, noise=0.0)
    ego2global = ego_pose_matrix(scene.poses[0])
    from maptr_ros.data.synthetic.trajectory import Vehicle

    p = ego2global @ [10.0, 0.0, 0.0, 1.0]
    car = Vehicle(p[0], p[1], scene.poses[0, 2], (4.5, 1.9, 1.6), (40.0, 40.0, 200.0))
    _, depth_empty = renderer.render(scene.layout, ego2global, [], np.random.default_rng(0))
    images, depth = renderer.render(scene.layout, ego2global, [car], np.random.default_rng(0))
    d0 = depth_empty[0]
    H, W = d0.shape
    assert np.all(d0[: H // 3] == 0)  # sky above the horizon
    # ground depth along the optical axis from the camera height: z = h * f / (v - cy) for a level camera
    rig = renderer.rig
    K, T = rig.intrinsics[0], rig.cam2ego[0]
    v = H - 5
    u = int(K[0, 2])
    ray = T[:3, :3] @ np.linalg.solve(K, [u, v, 1.0])
    expect = -T[2, 3] / ray[2]
    assert abs(d0[v, u] - expect) < 1e-3 * expect
    # the car in front: depth ~ 10 m - 1.7 m (camera ahead of the ego origin) - half its length
    col = depth[0][:, int(K[0, 2])]
    hit = col[(col > 0) & (col < depth_empty[0][:, int(K[0, 2])] - 0.5)]
    assert len(hit) > 3
    assert abs(hit.min() - (10.0 - T[0, 3] - 2.25)) < 0.3
    rows = np.flatnonzero((col > 0) & (col < depth_empty[0][:, int(K[0, 2])] - 0.5))
    body = images[0][rows, int(K[0, 2])].astype(int)
    assert np.any((body[:, 2] > 100) & (body[:, 0] < 90))  # the red body of the car


def test_layout_does_not_depend_on_the_drive_length():
    a = make_scene(7, "val", 2, 3).layout
    b = make_scene(7, "val", 2, 40).layout
    assert a.kind == b.kind and a.drivable.equals(b.drivable) and len(a.dividers) == len(b.dividers)
