"""Dense GT (the official BEV / PV mask targets, ``maptr_ros.data.dense_gt``) on hand-made cases."""

import numpy as np
import pytest

from maptr_ros.data.dense_gt import bev_mask, pv_mask, resample_by_arc_length
from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.geometry import lidar2img, scale_intrinsics


def test_bev_mask_official_pixel_mapping():
    # a short horizontal segment at y = 3 m from x = -6 to x = 6: row int(3*200/60+100) = 110,
    # columns int(-6*100/30+50) = 30 .. int(6*100/30+50) = 70
    m = bev_mask([{"cls": 0, "pts": np.array([[-6.0, 3.0], [6.0, 3.0]])}])
    assert m.shape == (1, 200, 100) and m.dtype == np.uint8
    rows = np.flatnonzero(m[0].any(axis=1))
    cols = np.flatnonzero(m[0].any(axis=0))
    assert rows.min() >= 108 and rows.max() <= 112 and 110 in rows
    assert cols.min() >= 28 and cols.max() <= 72 and {30, 70} <= set(cols)
    # thickness 3: a vertical cut through the line is 3..5 pixels tall
    assert 3 <= m[0, :, 50].sum() <= 5


def test_bev_mask_any_size_and_range():
    vec = [(2, np.array([[0.0, -10.0], [0.0, 10.0]]))]
    m = bev_mask(vec, bev_h=100, bev_w=50, pc_range=(-15, -30, -10, 15, 30, 10), thickness=1)
    assert m.shape == (1, 100, 50)
    assert set(np.flatnonzero(m[0].any(axis=0))) == {25}  # x = 0 -> 0*50/30 + 25
    rows = np.flatnonzero(m[0, :, 25])
    assert rows.min() == 33 and rows.max() == 66  # int(-10*100/60+50) = 33, int(10*100/60+50) = 66
    m2 = bev_mask(vec, bev_h=40, bev_w=40, pc_range=(-20, -20, -5, 20, 20, 5), thickness=1)
    assert set(np.flatnonzero(m2[0].any(axis=0))) == {20}
    assert bev_mask([], 10, 20).sum() == 0


def test_pv_mask_projects_a_line_ahead_into_the_front_camera():
    rig = nuscenes_rig()
    K = scale_intrinsics(rig.intrinsics, 0.5)  # 800x450 network input, features at stride 32
    l2i = lidar2img(K, rig.cam2ego, rig.lidar2ego)
    line = {"cls": 0, "pts": np.array([[0.0, 5.0], [0.0, 25.0]])}  # straight ahead, x = 0
    m = pv_mask([line], l2i, 15, 25, 32)
    assert m.shape == (6, 1, 15, 25) and m.dtype == np.uint8
    front = m[0, 0]
    assert front.sum() > 0
    # by hand: the point (0, 15, -1.6) of the line in CAM_FRONT
    p = l2i[0] @ [0.0, 15.0, -1.6, 1.0]
    u, v = p[0] / p[2] / 32, p[1] / p[2] / 32
    assert front[int(v), int(u)] == 1
    cols = np.flatnonzero(front.any(axis=0))
    assert cols.min() >= int(u) - 1 and cols.max() <= int(u) + 1  # a near-vertical thin line
    assert m[3].sum() == 0  # the back camera does not see it (points behind are dropped)


def test_pv_mask_drops_points_behind_and_checks_shapes():
    rig = nuscenes_rig()
    l2i = lidar2img(scale_intrinsics(rig.intrinsics, 0.5), rig.cam2ego, rig.lidar2ego)
    behind = {"cls": 2, "pts": np.array([[-3.0, -20.0], [3.0, -20.0]])}
    m = pv_mask([behind], l2i, 15, 25, 32)
    assert m[0].sum() == 0 and m[3].sum() > 0
    with pytest.raises(ValueError, match="lidar2img"):
        pv_mask([behind], l2i[0], 15, 25, 32)


def test_resample_by_arc_length():
    pts = resample_by_arc_length(np.array([[0.0, 0.0], [0.0, 3.0], [4.0, 3.0]]), 8)
    np.testing.assert_allclose(pts[0], [0, 0])
    np.testing.assert_allclose(pts[-1], [4, 3])
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1)[[0, 1, 5]], 1.0)
