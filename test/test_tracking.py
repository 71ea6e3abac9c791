"""Tracker units: association, gating, births / deaths with hysteresis, ego motion, field of
view, smoothing that keeps polygons closed and centerlines directed, the local map."""

from __future__ import annotations

import numpy as np

from maptr_ros.elements import MapElement
from maptr_ros.geometry import transform_from_rotation, yaw_matrix
from maptr_ros.tracking.association import associate, chamfer, cost_matrix, resample_polyline
from maptr_ros.tracking.local_map import LocalMap
from maptr_ros.tracking.smoothing import nearest_on_polyline, smooth_points
from maptr_ros.tracking.tracker import Tracker, TrackerConfig

DIVIDER, PED, BOUNDARY, CENTER = 0, 1, 2, 3


def line(x, y0=-20.0, y1=20.0, n=20):
    return np.stack([np.full(n, float(x)), np.linspace(y0, y1, n)], axis=1)


def el(cls, pts, score=0.8):
    return MapElement.make(cls, pts, score)


def square(cx, cy, h=2.0, n=20):
    t = np.linspace(0, 2 * np.pi, n)  # first point repeated at the end
    return np.stack([cx + h * np.cos(t), cy + h * np.sin(t)], axis=1)


def test_chamfer_hand_worked():
    a = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([[0.0, 1.0], [1.0, 1.0], [5.0, 1.0]])
    # a -> b: 1, 1 (mean 1); b -> a: 1, 1, sqrt(16 + 1) (mean (2 + 4.1231) / 3)
    assert np.isclose(chamfer(a, b), 0.5 * (1.0 + (2.0 + np.sqrt(17.0)) / 3.0))


def test_resample_keeps_ends_and_spacing():
    r = resample_polyline([[0, 0, 0], [10, 0, 0]], 11)
    assert np.allclose(r[:, 0], np.arange(11))
    ring = resample_polyline([[0, 0], [1, 0], [1, 1], [0, 1]], 9, closed=True)
    assert np.allclose(ring[0], ring[-1]) and np.allclose(ring[2], [1, 0])


def test_association_by_class_and_gate():
    tracks = [resample_polyline(line(0)), resample_polyline(line(3.5))]
    dets = [resample_polyline(line(3.7)), resample_polyline(line(0.2)), resample_polyline(line(9))]
    cost = cost_matrix(tracks, [DIVIDER, DIVIDER], dets, [DIVIDER, BOUNDARY, DIVIDER])
    assert np.isinf(cost[0, 1]) and np.isinf(cost[1, 1])  # across classes: never
    matches, lost, born = associate(cost, gate=1.0)
    assert matches == [(1, 0)] and lost == [0] and born == [1, 2]
    # the assignment is global (bipartite), not greedy: track 0 would greedily take det 0
    cost = np.array([[1.0, 2.0], [1.1, 10.0]])
    assert associate(cost, gate=5.0)[0] == [(0, 1), (1, 0)]


def test_birth_with_hysteresis_ids_never_reused():
    tr = Tracker(TrackerConfig(min_hits=2, max_misses=1, coast=False))
    assert tr.step([el(DIVIDER, line(0))]) == []  # tentative: 1 hit
    out = tr.step([el(DIVIDER, line(0.1))])
    assert [e.instance_id for e in out] == [1] and (out[0].hits, out[0].age) == (2, 2)
    assert tr.step([]) == []  # a miss (coast off): not shown, still alive
    assert [e.instance_id for e in tr.step([el(DIVIDER, line(0.05))])] == [1]
    tr.step([])
    tr.step([])  # two misses > max_misses 1: ended
    assert tr.tracks == []
    tr.step([el(DIVIDER, line(0))])
    out = tr.step([el(DIVIDER, line(0))])
    assert [e.instance_id for e in out] == [2]  # a new id, 1 is never reused


def test_tentative_track_dies_on_first_miss_and_min_hits_one_shows_at_once():
    tr = Tracker(TrackerConfig(min_hits=3, max_misses=5))
    tr.step([el(DIVIDER, line(0))])
    tr.step([])
    assert tr.tracks == []  # a flicker never shows
    tr = Tracker(TrackerConfig(min_hits=1))
    assert [e.instance_id for e in tr.step([el(PED, square(0, 5)), el(DIVIDER, line(3))])] == [1, 2]


def test_coasting_track_is_shown_with_decayed_score():
    tr = Tracker(TrackerConfig(min_hits=1, max_misses=2, coast=True, coast_score_scale=0.5))
    tr.step([el(DIVIDER, line(0), 0.8)])
    out = tr.step([])
    assert [e.instance_id for e in out] == [1] and np.isclose(out[0].score, 0.4)
    assert np.isclose(tr.step([])[0].score, 0.2)
    assert tr.step([]) == [] and tr.tracks == []


def test_ego_motion_moves_tracks():
    # the ego drives 5 m forward (model frame: y forward) and turns 10 degrees: a static divider
    # at x = 2 appears moved; with the motion the track still matches, without it it would not
    prev_from_now = transform_from_rotation(yaw_matrix(np.radians(10.0)), (0.0, 5.0, 0.0))
    now_from_prev = np.linalg.inv(prev_from_now)
    world = el(DIVIDER, line(2.0))
    seen_now = world.moved(now_from_prev)
    tr = Tracker(TrackerConfig(min_hits=1, gate_m=0.5, smoothing=0.5))
    tr.step([world])
    out = tr.step([seen_now], now_from_prev)
    assert [e.instance_id for e in out] == [1]
    assert np.allclose(out[0].points, seen_now.points, atol=1e-9)  # the track agrees exactly
    assert tr.ego_motion
    tr2 = Tracker(TrackerConfig(min_hits=1, gate_m=0.5))
    tr2.step([world])
    out2 = tr2.step([seen_now], None)  # no ego motion: tracked in the ego frame
    assert not tr2.ego_motion and [e.instance_id for e in out2] == [2, 1]  # a new track; 1 coasts


def test_leaving_the_field_of_view_drops_the_element():
    fov = (-15.0, -30.0, 15.0, 30.0)
    tr = Tracker(TrackerConfig(min_hits=1, max_misses=5, fov=fov))
    tr.step([el(DIVIDER, line(0, -29, -10))])
    back = transform_from_rotation(np.eye(3), (0.0, -15.0, 0.0))  # the ego drove 15 m ahead
    assert tr.step([], back) == []  # mostly behind the range: not shown
    assert len(tr.tracks) == 1
    tr.step([], back)  # wholly outside: ended
    assert tr.tracks == []


def test_smoothing_halves_lateral_noise_keeps_extent():
    track = line(0.0, -10, 10)
    det = line(0.4, -10, 12)  # 0.4 m off, and 2 m longer (entered the range)
    out = smooth_points(det, track, alpha=0.5)
    inside = det[:, 1] <= 10
    assert np.allclose(out[inside, 0], 0.2) and np.allclose(out[~inside], det[~inside])
    assert np.allclose(out[:, 1], det[:, 1])  # the detection's order and extent stay


def test_smoothing_keeps_polygons_closed_and_centerlines_directed():
    tr = Tracker(TrackerConfig(min_hits=1, smoothing=0.5))
    ped, cl = square(0, 10), line(3, -10, 10)
    tr.step([el(PED, ped), el(CENTER, cl)])
    rng = np.random.default_rng(0)
    for _ in range(5):
        noisy = ped + rng.normal(0, 0.1, ped.shape)
        noisy[-1] = noisy[0]  # a closed detection (first point repeated)
        out = tr.step([el(PED, noisy), el(CENTER, cl + rng.normal(0, 0.1, cl.shape))])
        p, c = out
        assert p.closed and np.allclose(p.points[0], p.points[-1])  # still closed
        assert c.directed and np.all(np.diff(c.points[:, 1]) > 0)  # still in driving direction
        assert [p.instance_id, c.instance_id] == [1, 2]
    _, at_end = nearest_on_polyline(np.array([[0.0, 5.0], [0.0, -50.0]]), line(0), closed=False)
    assert at_end.tolist() == [False, True]


def test_smoothing_reduces_jitter_of_a_noisy_static_element():
    rng = np.random.default_rng(1)
    truth = line(1.0)
    raw, smooth = [], []
    tr = Tracker(TrackerConfig(min_hits=1, smoothing=0.3))
    for _ in range(40):
        det = truth + np.c_[rng.normal(0, 0.2, len(truth)), np.zeros(len(truth))]
        raw.append(det)
        smooth.append(tr.step([el(DIVIDER, det)])[0].points[:, :2])
    jit = lambda seq: np.mean([np.abs(a[:, 0] - b[:, 0]).mean() for a, b in zip(seq, seq[1:])])  # noqa: E731
    assert jit(smooth) < 0.5 * jit(raw)


def test_local_map_merges_bounds_and_keeps_reborn_elements_once():
    m = LocalMap(radius_m=50.0, max_elements=2, gate_m=1.0)
    a = MapElement.make(DIVIDER, line(0, 0, 10), instance_id=1)
    b = MapElement.make(PED, square(5, 5), instance_id=2)
    m.update([a, b], (0, 0))
    m.update([], (0, 0))  # no track updated: the map keeps them
    assert [e.instance_id for e in m.elements()] == [1, 2]
    reborn = MapElement.make(DIVIDER, line(0.2, 0, 10), instance_id=7)  # the same divider, new track
    m.update([reborn], (0, 0))
    assert [e.instance_id for e in m.elements()] == [1, 2]
    assert np.allclose(m.entries[1].points[:, 0], 0.2)
    far = MapElement.make(BOUNDARY, line(0, 30, 40), instance_id=9)
    m.update([far], (0, 0))  # 3 elements > max 2: the farthest goes
    assert sorted(m.entries) == [1, 2]
    m.update([], (0, 200))  # everything out of the radius
    assert m.elements() == []


def test_duplicate_tracks_of_one_element_merge_into_the_older():
    tr = Tracker(TrackerConfig(min_hits=1, merge_m=1.0))
    tr.step([el(DIVIDER, line(0))])
    out = tr.step([el(DIVIDER, line(0.05), 0.9), el(DIVIDER, line(0.3), 0.6), el(DIVIDER, line(3.5))])
    assert [e.instance_id for e in out] == [1, 3]  # the duplicate's new track 2 ends, 3.5 m away stays
    assert sorted(t.track_id for t in tr.tracks) == [1, 3]
    tr = Tracker(TrackerConfig(min_hits=1, merge_m=0.0))  # off
    tr.step([el(DIVIDER, line(0)), el(DIVIDER, line(0.3))])
    assert len(tr.tracks) == 2


def test_vectorised_costs_equal_the_pairwise_chamfer():
    """The vectorised form computes squared distances as |x|^2 + |y|^2 - 2 x.y: for points of norm
    <= r each is off by at most ~16 eps r^2 (a few roundings of terms of size r^2, in any BLAS's
    summation order), so a distance near 0 is off by at most sqrt(16 eps) r (6e-8 r: 0.6 um at
    10 m) and a larger one d by far less (16 eps r^2 / 2d)."""
    from maptr_ros.tracking.association import chamfer_matrix

    rng = np.random.default_rng(3)
    tracks = [rng.normal(size=(20, 3)) * 5 for _ in range(7)]
    dets = [rng.normal(size=(20, 3)) * 5 for _ in range(5)]
    r = max(np.linalg.norm(p[:, :2], axis=1).max() for p in tracks + dets)
    tol = np.sqrt(16 * np.finfo(np.float64).eps) * r
    tc, dc = [0, 1, 2, 0, 1, 2, 0], [0, 0, 1, 2, 2]
    cost = cost_matrix(tracks, tc, dets, dc)
    want = [[chamfer(t, d) if a == b else np.inf for d, b in zip(dets, dc)] for t, a in zip(tracks, tc)]
    np.testing.assert_allclose(cost, want, rtol=0, atol=tol)
    self_cost = np.diag(chamfer_matrix(np.stack(tracks), np.stack(tracks)))
    assert np.all(self_cost >= 0) and np.all(self_cost <= tol), (self_cost, tol)
    shifted = chamfer_matrix(np.stack(tracks), np.stack(tracks) + [0.01, 0.0, 0.0])
    np.testing.assert_allclose(np.diag(shifted), 0.01, rtol=0, atol=1e-9)  # a cm is far above the floor
    assert cost_matrix([], [], dets, dc).shape == (0, 5) and cost_matrix(tracks, tc, [], []).shape == (7, 0)
