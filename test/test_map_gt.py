"""The official map GT rules (``tools/maptrv2/custom_nusc_map_converter.py``) on hand-built
geometries with hand-computed vectors."""

import math

import numpy as np
import pytest
from shapely.geometry import LineString, Polygon, box

from maptr_ros.data import map_gt
from maptr_ros.data.map_gt import LaneRecord, Patch, patch_from_lidar2global, vectorize_local_map


def _pose(x, y, yaw_deg, z=1.8):
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = [x, y, z]
    return T


def _coords(line):
    return np.asarray(line.coords)


def test_patch_from_pose_and_local_frame():
    T = _pose(100.0, 200.0, 90.0)
    p = patch_from_lidar2global(T)
    assert (p.x, p.y) == (100.0, 200.0)
    assert p.angle_deg == pytest.approx(90.0)
    # lidar x axis = global +y, lidar y axis = global -x
    loc = _coords(p.to_local(LineString([(100, 200), (100, 210), (90, 200)])))
    np.testing.assert_allclose(loc, [[0, 0], [10, 0], [0, 10]], atol=1e-9)
    # the patch spans x in [-15, 15] and y in [-30, 30] locally
    np.testing.assert_allclose(p.to_local(p.polygon).bounds, (-15, -30, 15, 30), atol=1e-9)


def test_local_frame_matches_inverse_pose_for_any_yaw():
    T = _pose(-37.5, 12.25, 33.0)
    p = patch_from_lidar2global(T)
    g = np.array([[-30.0, 20.0], [-40.0, 5.0], [-35.0, 14.0]])
    loc = _coords(p.to_local(LineString(g)))
    homo = np.c_[g, np.full(3, 1.8), np.ones(3)]
    expected = (np.linalg.inv(T) @ homo.T).T[:, :2]
    np.testing.assert_allclose(loc, expected, atol=1e-9)


def test_divider_clipped_and_split():
    p = Patch(0.0, 0.0, 0.0)  # identity: local = global
    # a U-shaped line leaving the patch at y=30 (twice) -> two parts, no merging
    u = LineString([(-5, 20), (-5, 40), (5, 40), (5, 20)])
    straight = LineString([(-20, 0), (20, 0)])
    outside = LineString([(20, 0), (30, 0)])
    vec = vectorize_local_map(p, dividers=[u, straight, outside], class_ids=[map_gt.DIVIDER])
    assert [v["cls"] for v in vec] == [0, 0, 0]
    np.testing.assert_allclose(vec[0]["pts"], [[-5, 20], [-5, 30]])
    np.testing.assert_allclose(vec[1]["pts"], [[5, 30], [5, 20]])
    np.testing.assert_allclose(vec[2]["pts"], [[-15, 0], [15, 0]])
    assert vec[0]["pts"].dtype == np.float64


def test_ped_crossing_union_clockwise_closed():
    p = Patch(0.0, 0.0, 0.0)
    a = Polygon([(0, 0), (4, 0), (4, 2), (0, 2)])  # counter-clockwise input
    b = Polygon([(2, 0), (6, 0), (6, 2), (2, 2)])  # overlaps a -> one union polygon
    invalid = Polygon([(10, 10), (12, 12), (12, 10), (10, 12)])  # bow-tie, skipped
    vec = vectorize_local_map(p, ped_crossings=[a, b, invalid], class_ids=[map_gt.PED_CROSSING])
    assert len(vec) == 1
    pts = vec[0]["pts"]
    np.testing.assert_array_equal(pts[0], pts[-1])  # closed ring
    ring = LineString(pts)
    assert not Polygon(pts).exterior.is_ccw  # clockwise
    assert Polygon(pts).equals(box(0, 0, 6, 2))
    assert ring.length == pytest.approx(16.0)


def test_ped_crossing_hole_is_ccw_and_edge_kept_closed_by_larger_box():
    p = Patch(0.0, 0.0, 0.0)
    ring_poly = Polygon([(0, 0), (0, 6), (6, 6), (6, 0)], holes=[[(2, 2), (4, 2), (4, 4), (2, 4)]])
    vec = vectorize_local_map(p, ped_crossings=[ring_poly], class_ids=[map_gt.PED_CROSSING])
    assert len(vec) == 2
    np.testing.assert_array_equal(vec[0]["pts"][0], vec[0]["pts"][-1])
    assert not Polygon(vec[0]["pts"]).exterior.is_ccw  # the exterior, clockwise
    assert Polygon(vec[0]["pts"]).equals(box(0, 0, 6, 6))
    assert Polygon(vec[1]["pts"]).equals(box(2, 2, 4, 4))
    assert Polygon(vec[1]["pts"]).exterior.is_ccw  # the hole, counter-clockwise
    # a crossing cut by the patch edge: polygon ∩ patch closes it at x=15, the ±15.2 box keeps it
    edge = box(13, 0, 17, 3)
    vec = vectorize_local_map(p, ped_crossings=[edge], class_ids=[map_gt.PED_CROSSING])
    assert len(vec) == 1
    pts = vec[0]["pts"]
    np.testing.assert_array_equal(pts[0], pts[-1])
    assert Polygon(pts).equals(box(13, 0, 15, 3))


def test_boundary_opened_at_border_and_closed_inside():
    p = Patch(0.0, 0.0, 0.0)
    road = box(-5, -50, 5, 50)  # a road through the whole patch
    lane = box(5, -10, 8, 10)  # a lane bulging out of it -> union
    island = box(10, 20, 12, 22)  # a small road piece fully inside
    vec = vectorize_local_map(
        p, road_polygons=[road, island], lane_polygons=[lane], class_ids=[map_gt.BOUNDARY]
    )
    lines = [v["pts"] for v in vec]
    assert all(v["cls"] == 2 for v in vec)
    assert len(lines) == 3
    closed = [l for l in lines if np.array_equal(l[0], l[-1])]
    open_ = [l for l in lines if not np.array_equal(l[0], l[-1])]
    assert len(closed) == 1 and Polygon(closed[0]).equals(box(10, 20, 12, 22))
    assert not Polygon(closed[0]).exterior.is_ccw
    # the two open sides end on the shrunk box y = ±29.8, clockwise: left side goes up
    left = next(l for l in open_ if l[0][0] < 0)
    right = next(l for l in open_ if l[0][0] > 0)
    np.testing.assert_allclose(left, [[-5, -29.8], [-5, 29.8]])
    np.testing.assert_allclose(right, [[5, 29.8], [5, 10], [8, 10], [8, -10], [5, -10], [5, -29.8]])


def test_boundary_empty():
    assert vectorize_local_map(Patch(0, 0, 0), road_polygons=[box(100, 100, 110, 110)]) == []


def test_centerline_paths_through_fork():
    p = Patch(0.0, 0.0, 90.0)  # lidar x = global +y, lidar y (forward) = global -x
    # in global: lane A drives along -x from x=20 to x=0 at y=0; forks into B (straight on to
    # x=-40, leaves the patch) and C (turns to +y, ends at (0... )).
    a = LaneRecord(
        "A",
        np.array([[20.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        polygon=box(0, -1, 20, 1),
        outgoing=["B", "C"],
    )
    b = LaneRecord(
        "B", np.array([[0.0, 0.0], [-20.0, 0.0], [-40.0, 0.0]]), polygon=box(-40, -1, 0, 1), incoming=["A"]
    )
    c = LaneRecord(
        "C",
        np.array([[0.0, 0.0], [-5.0, 5.0], [-5.0, 10.0]]),
        polygon=box(-6, 0, 0, 10),
        incoming=["A"],
        outgoing=["far"],
    )
    far = LaneRecord("far", np.array([[500.0, 0.0], [510.0, 0.0]]), polygon=box(500, -1, 510, 1))
    vec = vectorize_local_map(p, lanes=[a, b, c, far], class_ids=[map_gt.CENTERLINE])
    paths = sorted((v["pts"] for v in vec), key=lambda x: x[-1][0])
    assert len(paths) == 2 and all(v["cls"] == 3 for v in vec)
    # straight: local (0,-20) -> (0, 30) [clipped at global x=-30]; simplify drops collinear points
    np.testing.assert_allclose(paths[0], [[0, -20], [0, 30]], atol=1e-9)
    # turn: (0,-20) -> (0,0) -> (5,5) -> (10,5)
    np.testing.assert_allclose(paths[1], [[0, -20], [0, 0], [5, 5], [10, 5]], atol=1e-9)


def test_centerline_skips_lane_whose_polygon_misses_patch_and_keeps_direction():
    p = Patch(0.0, 0.0, 0.0)
    inside = LaneRecord("L", np.array([[3.0, 10.0], [3.0, 0.0], [3.0, -10.0]]))
    no_area = LaneRecord("M", np.array([[1.0, 0.0], [2.0, 0.0]]), polygon=box(100, 100, 101, 101))
    vec = vectorize_local_map(p, lanes=[inside, no_area], class_ids=[map_gt.CENTERLINE])
    assert len(vec) == 1
    np.testing.assert_allclose(vec[0]["pts"], [[3, 10], [3, -10]])


def test_class_order_and_unknown_class():
    p = Patch(0.0, 0.0, 0.0)
    vec = vectorize_local_map(
        p,
        dividers=[LineString([(0, 0), (0, 5)])],
        ped_crossings=[box(1, 1, 2, 2)],
        road_polygons=[box(-3, -3, 3, 3)],
        lanes=[LaneRecord("L", np.array([[0.0, -2.0], [0.0, 2.0]]))],
    )
    assert [v["cls"] for v in vec] == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="unknown map class"):
        vectorize_local_map(p, class_ids=[7])
