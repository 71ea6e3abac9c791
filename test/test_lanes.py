"""Lanes, the lane graph and the drivable grid (maptr_ros.lanes): hand-made geometry with known
answers, then the synthetic world's GT elements against its GT lanes and road surface."""

import numpy as np
import pytest

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.data.synthetic import SyntheticDataset
from maptr_ros.elements import MapElement, elements_from_vectors
from maptr_ros.geometry import transform_from_rotation, yaw_matrix
from maptr_ros.lanes.config import LaneConfig
from maptr_ros.lanes.drivable import FREE, OCCUPIED, UNKNOWN, drivable_grid, polygon_grid
from maptr_ros.lanes.ids import LaneIds
from maptr_ros.lanes.lane import (
    CHANGE_ALLOWED,
    CHANGE_FORBIDDEN,
    CHANGE_UNKNOWN,
    KIND_BOUNDARY,
    KIND_DIVIDER,
    KIND_DIVIDER_DASHED,
    KIND_DIVIDER_SOLID,
    KIND_UNKNOWN,
    Lane,
)
from maptr_ros.lanes.lane_map import build_lane_map, derive_lanes, vehicle_forward
from maptr_ros.lanes.scoring import (
    chamfer_matrix,
    drivable_iou,
    lane_ap,
    match_lanes,
    neighbour_links,
)
from maptr_ros.lanes.synthetic_gt import divider_styles, frame_lidar2global, lane_ground_truth
from maptr_ros.vocabulary import CLASS_IDS

PC_RANGE = (-15.0, -30.0, -10.0, 15.0, 30.0, 10.0)


def line(x, y0=-30.0, y1=30.0, n=20):
    y = np.linspace(y0, y1, n)
    return np.stack([np.full(n, float(x)), y], axis=1)


def element(name, pts, score=1.0, instance_id=0):
    return MapElement.make(CLASS_IDS[name], pts, score, instance_id=instance_id)


def straight_road(score=1.0, ids=(0, 0, 0, 0, 0)):
    """Kerbs at x = -8.0 and +8.0, dividers at -3.5, 0 (centre) and +3.5: four lanes, the outer two
    1.0 m wider than the inner (a shoulder)."""
    xs = (-8.0, -3.5, 0.0, 3.5, 8.0)
    names = ("boundary", "divider", "divider", "divider", "boundary")
    return [element(n, line(x), score, i) for n, x, i in zip(names, xs, ids)]


def by_x(lanes):
    return sorted(lanes, key=lambda l: float(np.mean(l.centerline[:, 0])))


# ------------------------------------------------------------------------------ hand-made geometry


def test_lanes_between_borders_of_a_straight_road():
    lanes = by_x(derive_lanes(straight_road(), LaneConfig()))
    assert len(lanes) == 4
    centres = [float(np.mean(l.centerline[:, 0])) for l in lanes]
    # inner lanes half-way; outer lanes keep half the inner lanes' width from their divider
    np.testing.assert_allclose(centres, [-5.25, -1.75, 1.75, 5.25], atol=0.05)
    np.testing.assert_allclose([l.width for l in lanes], [4.5, 3.5, 3.5, 4.5], atol=0.05)
    for lane in lanes:
        assert not lane.directed and lane.centerline[-1, 1] > lane.centerline[0, 1]  # along +y
        assert lane.length > 55.0
    a, b, c, d = lanes  # left of the order = -x for lanes running along +y
    assert (a.left_kind, a.right_kind) == (KIND_BOUNDARY, KIND_DIVIDER)
    assert (a.left_neighbor, a.right_neighbor) == (0, b.id)
    assert (b.left_neighbor, b.right_neighbor) == (a.id, c.id)
    assert (c.left_neighbor, c.right_neighbor) == (b.id, d.id)
    assert (d.left_neighbor, d.right_neighbor) == (c.id, 0)
    assert a.left_change == CHANGE_FORBIDDEN and a.right_change == CHANGE_UNKNOWN


def test_paint_styles_decide_lane_changes():
    styles = [None, "dashed", "solid", "dashed", None]
    a, b, c, d = by_x(derive_lanes(straight_road(), LaneConfig(), styles=styles))
    assert b.left_kind == KIND_DIVIDER_DASHED and b.right_kind == KIND_DIVIDER_SOLID
    assert (b.left_change, b.right_change) == (CHANGE_ALLOWED, CHANGE_FORBIDDEN)
    assert (c.left_change, c.right_change) == (CHANGE_FORBIDDEN, CHANGE_ALLOWED)
    assert a.right_change == CHANGE_ALLOWED and a.left_change == CHANGE_FORBIDDEN


def test_lane_limits_and_confidence():
    els = straight_road()
    els[2] = element("divider", line(0.0), score=0.4)  # the centre divider, less sure
    lanes = by_x(derive_lanes(els, LaneConfig()))
    assert [round(l.confidence, 3) for l in lanes] == [1.0, 0.4, 0.4, 1.0]
    # the outer lanes are 4.5 m wide: too wide for a lane, too narrow for two of 2.3 m
    assert len(derive_lanes(els, LaneConfig(min_lane_width=2.3, max_lane_width=4.0))) == 2
    short = [element("divider", line(0.0, 0.0, 3.0, 4)), element("divider", line(3.5, 0.0, 3.0, 4))]
    assert derive_lanes(short, LaneConfig(min_lane_length=4.0)) == []


def test_a_missed_divider_leaves_two_lanes_in_a_gap():
    """Without the centre divider the dividers at -3.5 and +3.5 leave a 7 m gap: too wide for one
    lane, so two whose divider was missed, half-way between, each other's neighbours; no border
    found between them (kind and lane change unknown, width 0) and half the confidence."""
    els = straight_road()
    del els[2]
    lanes = by_x(derive_lanes(els, LaneConfig()))
    assert len(lanes) == 4
    a, b, c, d = lanes
    np.testing.assert_allclose([np.mean(l.centerline[:, 0]) for l in (b, c)], [-1.75, 1.75], atol=0.05)
    assert (b.left_neighbor, b.right_neighbor, c.left_neighbor, c.right_neighbor) == (a.id, c.id, b.id, d.id)
    assert a.right_neighbor == b.id and d.left_neighbor == c.id
    assert (b.left_kind, b.right_kind, c.left_kind, c.right_kind) == (
        KIND_DIVIDER,
        KIND_UNKNOWN,
        KIND_UNKNOWN,
        KIND_DIVIDER,
    )
    assert b.right_change == CHANGE_UNKNOWN and len(b.right_border) == 0 and len(b.left_border) > 50
    assert b.width == 0.0 and b.confidence == pytest.approx(0.5) and a.confidence == 1.0
    assert b.length > 55.0


def test_gap_lanes_keep_the_frame_lane_width_beside_a_divider():
    """Divider to kerb 8.5 m: the missed divider lies one lane width (3.5 m, the divider-to-divider
    lane) from the divider and the kerb-side lane keeps half that width from it (a shoulder
    beyond). Kerb to kerb 8 m without paint: the missed divider half-way, each lane 1.75 m from it.
    Borders 11.5 m apart (more than two lanes of 5.5 m) bound no lane."""
    names = ("boundary", "divider", "divider", "boundary")
    els = [element(n, line(x)) for n, x in zip(names, (-8.0, -3.5, 0.0, 8.5))]
    lanes = by_x(derive_lanes(els, LaneConfig()))
    centres = [float(np.mean(l.centerline[:, 0])) for l in lanes]
    np.testing.assert_allclose(centres, [-5.25, -1.75, 1.75, 5.25], atol=0.05)
    kerbs = [element("boundary", line(x)) for x in (-4.0, 4.0)]
    lanes = by_x(derive_lanes(kerbs, LaneConfig()))
    np.testing.assert_allclose([np.mean(l.centerline[:, 0]) for l in lanes], [-1.75, 1.75], atol=0.05)
    assert (lanes[0].right_neighbor, lanes[1].left_neighbor) == (lanes[1].id, lanes[0].id)
    far = [element("boundary", line(x)) for x in (-5.75, 5.75)]
    assert derive_lanes(far, LaneConfig()) == []


def test_gap_lane_ids_follow_their_tracked_borders():
    els = [element("boundary", line(-4.0), instance_id=7), element("boundary", line(4.0), instance_id=8)]
    ids = LaneIds()
    first = {round(float(l.centerline[0, 0])): l.id for l in derive_lanes(els, ids=ids)}
    again = {round(float(l.centerline[0, 0])): l.id for l in derive_lanes(els, ids=ids)}
    assert first == again and len(set(first.values())) == 2


def test_a_lane_found_twice_is_kept_once():
    """The centre divider ends 2 m before a zebra; the kerbs go on to 8 m. The two lanes continue
    across the zebra, and beyond the divider's end the kerbs alone leave a gap of two lanes on the
    same lines: those repeat the continued lanes and go. Without the zebra they stay (the lanes go
    on beyond the paint, in two pieces each)."""
    kerbs = [element("boundary", line(x, -30.0, 8.0)) for x in (-4.25, 4.25)]
    divider = element("divider", line(0.0, -30.0, 0.0))
    zebra = np.array([[-4.25, 2.0], [4.25, 2.0], [4.25, 6.0], [-4.25, 6.0], [-4.25, 2.0]])
    a, b = by_x(derive_lanes([*kerbs, divider, element("ped_crossing", zebra)], LaneConfig()))
    assert (a.right_neighbor, b.left_neighbor) == (b.id, a.id)
    for lane in (a, b):
        assert lane.centerline[-1, 1] == pytest.approx(6.0) and lane.confidence == 1.0
        assert KIND_UNKNOWN not in (lane.left_kind, lane.right_kind)
    pieces = derive_lanes([*kerbs, divider], LaneConfig())
    assert len(pieces) == 4
    assert sorted(l.confidence for l in pieces) == [0.5, 0.5, 1.0, 1.0]


def test_lanes_continue_across_a_ped_crossing():
    els = [
        element(n, line(x, -30.0, 10.0))
        for n, x in zip(("boundary", "divider", "boundary"), (-4.0, 0.0, 4.0))
    ]
    zebra = np.array([[-4.0, 12.0], [4.0, 12.0], [4.0, 16.0], [-4.0, 16.0], [-4.0, 12.0]])
    far = zebra + np.array([0.0, 6.0])  # beyond crossing_gap: the lanes stop at their paint
    for crossing, end in ((zebra, 16.0), (far, 10.0)):
        lanes = derive_lanes([*els, element("ped_crossing", crossing)], LaneConfig(crossing_gap=3.0))
        assert len(lanes) == 2
        for lane in lanes:
            assert lane.centerline[-1, 1] == pytest.approx(end, abs=1e-6)
            assert lane.left_border[-1, 1] == pytest.approx(end, abs=1e-6)
            assert lane.centerline[0, 1] == pytest.approx(-30.0)
    assert (
        derive_lanes([*els, element("ped_crossing", zebra)], LaneConfig(crossing_gap=0.0))[0].centerline[
            -1, 1
        ]
        == 10.0
    )


def test_a_lane_crosses_along_its_heading_not_along_a_hooked_end():
    """The predicted divider's last 1.5 m hooks 0.8 m aside (a line's end is its least sure part):
    the lanes still cross the zebra straight on, along their heading over the last metres (along
    the last segment they would drift 0.3 m per metre across it)."""
    hooked = np.concatenate([line(0.0, -30.0, 8.5, 20), [[0.8, 10.0]]])
    zebra = np.array([[-4.0, 12.0], [4.0, 12.0], [4.0, 16.0], [-4.0, 16.0], [-4.0, 12.0]])
    els = [
        element("boundary", line(-4.0, -30.0, 10.0)),
        element("divider", hooked),
        element("boundary", line(4.0, -30.0, 10.0)),
        element("ped_crossing", zebra),
    ]
    lanes = derive_lanes(els, LaneConfig())
    assert len(lanes) == 2
    for lane in lanes:
        c = lane.centerline
        assert c[-1, 1] == pytest.approx(16.0)
        across = c[c[:, 1] >= 12.0]
        drift = abs(across[-1, 0] - across[0, 0]) / (across[-1, 1] - across[0, 1])
        assert drift < 0.05  # tolerance: 3 degrees off +y


def test_lane_ids_follow_tracked_borders():
    ids = LaneIds()
    first = {
        tuple(l.centerline[0, :1].round(1)): l.id
        for l in derive_lanes(straight_road(ids=(1, 2, 3, 4, 5)), ids=ids)
    }
    again = {
        tuple(l.centerline[0, :1].round(1)): l.id
        for l in derive_lanes(straight_road(ids=(1, 2, 3, 4, 5)), ids=ids)
    }
    assert first == again and sorted(first.values()) == [1, 2, 3, 4]
    other = derive_lanes(straight_road(ids=(1, 2, 3, 4, 9)), ids=ids)  # a new right kerb track
    assert len({l.id for l in other} & set(first.values())) == 3
    untracked = derive_lanes(straight_road(), ids=ids)
    assert not {l.id for l in untracked} & set(first.values())
    lanes = untracked  # links follow the renumbering
    assert all(l.left_neighbor in {0} | {m.id for m in lanes} for l in lanes)


def test_centerline_paths_become_a_lane_graph():
    cfg = LaneConfig()
    y = np.linspace(-30.0, 0.0, 31)
    shared = np.stack([np.zeros_like(y), y], axis=1)
    t = np.linspace(0.0, np.pi / 2, 20)[1:]
    left = np.concatenate([shared, np.stack([-10 + 10 * np.cos(t), 10 * np.sin(t)], axis=1)])  # turns left
    straight = np.concatenate([shared, np.stack([np.zeros(15), np.arange(1.0, 16.0)], axis=1)])
    after = np.stack([np.zeros(10), np.linspace(16.5, 29.0, 10)], axis=1)  # a separate piece 0.5 m on
    els = [
        element("centerline", left, 0.9),
        element("centerline", straight, 0.8),
        element("centerline", after, 0.7),
    ]
    els += [element("divider", line(-1.75)), element("boundary", line(1.75 + 0.3))]
    lanes = derive_lanes(els, cfg)
    assert all(l.directed for l in lanes)
    first = min(lanes, key=lambda l: l.centerline[0, 1])
    assert first.centerline[0, 1] == pytest.approx(-30.0) and first.predecessors == []
    assert len(first.successors) == 2  # the paths part: a left turn and straight on
    branches = {l.id: l for l in lanes if l.id in first.successors}
    turn = min(branches.values(), key=lambda l: l.centerline[-1, 0])
    on = max(branches.values(), key=lambda l: l.centerline[-1, 0])
    assert turn.centerline[-1, 0] < -5.0 and turn.successors == [] and turn.predecessors == [first.id]
    tail = next(l for l in lanes if l.centerline[0, 1] > 16.0)
    assert on.successors == [tail.id] and tail.predecessors == [on.id]  # linked by end points
    assert len(lanes) == 4
    assert first.left_kind == KIND_DIVIDER and first.right_kind == KIND_BOUNDARY
    assert first.width == pytest.approx(3.5 + 0.3, abs=0.05)


def test_centerline_neighbours_either_direction():
    y = np.linspace(-30.0, 30.0, 30)
    fwd = [np.stack([np.full_like(y, x), y], axis=1) for x in (1.75, 5.25)]
    bwd = np.stack([np.full_like(y, -1.75), y[::-1]], axis=1)
    els = [element("centerline", p) for p in (*fwd, bwd)]
    els += [element("divider", line(x)) for x in (0.0, 3.5)] + [
        element("boundary", line(x)) for x in (-3.5, 7.0)
    ]
    lanes = by_x(derive_lanes(els, LaneConfig(), styles=[None] * 3 + ["solid", "dashed", None, None]))
    b, f0, f1 = lanes
    assert (f0.left_neighbor, f0.right_neighbor) == (b.id, f1.id)
    assert (f1.left_neighbor, f1.right_neighbor) == (f0.id, 0)
    assert (b.left_neighbor, b.right_neighbor) == (f0.id, 0)  # driving -y: its left is +x
    assert (f0.left_change, f0.right_change) == (CHANGE_FORBIDDEN, CHANGE_ALLOWED)


def test_drivable_grid_of_a_straight_road():
    grid = drivable_grid(straight_road(), PC_RANGE, LaneConfig(resolution=0.5))
    f = grid.frame
    assert grid.data.shape == (120, 60) and (f.origin_x, f.origin_y) == (-15.0, -30.0)
    x, y = f.centres_model()
    inside = np.abs(x) < 8.0
    assert np.all(grid.data[inside] == FREE) and np.all(grid.data[~inside] == OCCUPIED)
    assert np.all(drivable_grid([], PC_RANGE).data == UNKNOWN)  # no boundary seen: nothing known
    assert build_lane_map(straight_road(), PC_RANGE, LaneConfig(enable_drivable=False)).drivable is None
    assert build_lane_map(straight_road(), PC_RANGE, LaneConfig(enable_lanes=False)).lanes == []


def test_drivable_grid_in_a_turned_output_frame():
    out_from_model = transform_from_rotation(yaw_matrix(np.pi / 4), (10.0, -4.0, 0.0))
    grid = drivable_grid(straight_road(), PC_RANGE, LaneConfig(resolution=0.25), out_from_model)
    f = grid.frame
    # the range's bounding box in the output frame; the corners outside the range are unknown
    assert f.width == f.height == pytest.approx(round(45 / np.sqrt(2) * 2 / 0.25), abs=2)
    assert grid.data[0, 0] == UNKNOWN and grid.data[-1, -1] == UNKNOWN

    def cell(px, py):  # the cell holding output-frame point (px, py)
        return grid.data[int((py - f.origin_y) / f.resolution), int((px - f.origin_x) / f.resolution)]

    def out(mx, my):
        return (out_from_model @ np.array([mx, my, 0.0, 1.0]))[:2]

    assert cell(*out(0.0, 20.0)) == FREE and cell(*out(-7.5, -25.0)) == FREE
    assert cell(*out(12.0, 0.0)) == OCCUPIED and cell(*out(-10.0, 10.0)) == OCCUPIED


def test_scores_on_known_answers():
    gt = np.full((4, 4), OCCUPIED, np.int8)
    gt[:, :2] = FREE
    pred = gt.copy()
    pred[0, 2] = FREE
    pred[3, 0] = UNKNOWN
    assert drivable_iou(pred, gt) == pytest.approx(7 / 9)
    assert drivable_iou(gt, gt) == 1.0
    lines = [line(x) for x in (0.0, 3.5, 7.0)]
    res = lane_ap({"t": lines}, {"t": [(0.9, l + 0.1) for l in lines] + [(0.5, line(20.0))]})
    assert res["AP"] == pytest.approx(1.0) and res["num_dets"] == 4
    gl = [
        Lane(1, lines[0], right_neighbor=2),
        Lane(2, lines[1], left_neighbor=1, right_neighbor=3),
        Lane(3, lines[2], left_neighbor=2),
    ]
    pl = [
        Lane(7, lines[2][::-1], right_neighbor=8),
        Lane(8, lines[1][::-1], left_neighbor=7, right_neighbor=0),
        Lane(9, lines[0] + 0.2),
    ]
    m = match_lanes([l.centerline for l in gl], [l.centerline for l in pl])
    assert sorted((g, p) for g, p, _ in m) == [(0, 2), (1, 1), (2, 0)]
    score = neighbour_links(gl, pl, m)  # reversed lanes: sides swap; lane 8 misses its link to 9
    assert (score.correct, score.total) == (2, 4)
    assert chamfer_matrix([lines[0]], [lines[0] + np.array([0.5, 0.0])])[0, 0] == pytest.approx(0.5)


def test_config_checks():
    assert LaneConfig.from_dict({"resolution": 0.1}).resolution == 0.1
    with pytest.raises(ValueError, match="resolution"):
        LaneConfig(resolution=0.0).check()
    with pytest.raises(ValueError, match="min_lane_width"):
        LaneConfig(min_lane_width=6.0).check()
    with pytest.raises(ValueError, match="unknown option"):
        LaneConfig.from_dict({"resolutoin": 0.1})


# ------------------------------------------------------------------------------ synthetic world GT

FRAMES = {  # kind -> (scenes, frames) of the val split with layouts of that kind
    "road": ((0, 3), (0, 5, 9)),  # scene 3 curves (about 40 degrees over the patch)
    "tjunction": ((0, 1), (0, 5, 9)),
    "crossing": ((0, 1), (0, 3, 6, 9)),
}


def _frames():
    for kind, (scenes, frames) in FRAMES.items():
        for scene in scenes:
            for k in frames:
                yield kind, scene, k


def _length(points):
    return float(np.linalg.norm(np.diff(points[:, :2], axis=0), axis=1).sum())


@pytest.fixture(scope="module")
def worlds():
    return {kind: SyntheticDataset("val", 4, 10, seed=0, with_depth=False, kind=kind) for kind in FRAMES}


@pytest.mark.parametrize("kind,scene,k", list(_frames()))
def test_gt_elements_give_every_lane_and_the_road(worlds, kind, scene, k):
    ds = worlds[kind]
    i = scene * ds.frames_per_scene + k
    sample = ds.ground_truth(i)
    elements = [e for e in elements_from_vectors(sample["vectors"]) if e.class_name != "centerline"]
    scene_obj, lidar2global = frame_lidar2global(ds, i)
    styles = divider_styles(scene_obj.layout, lidar2global, elements)
    cfg = LaneConfig()
    out = build_lane_map(elements, PC_RANGE, cfg, styles=styles)
    gt = lane_ground_truth(ds, i)
    assert drivable_iou(out.drivable.data, polygon_grid(gt.drivable, out.drivable.frame).data) >= 0.97
    # every arm lane with paint alongside for a lane length (and 2 m more) is found
    marked = [l for l in gt.lanes if l.id in gt.marked]
    matches = match_lanes([l.centerline for l in marked], [l.centerline for l in out.lanes], 1.0)
    found = {g for g, _, _ in matches}
    expected = [g for g, l in enumerate(marked) if _length(gt.marked[l.id]) >= cfg.min_lane_length + 2]
    assert expected, "a frame without a lane to find checks nothing"
    missing = [gt.names[marked[g].id] for g in expected if g not in found]
    assert not missing, f"lanes not found: {missing}"
    links = neighbour_links(marked, out.lanes, matches, gt.connectors)
    assert links.correct == links.total
    assert links.change_correct == links.change_total and links.change_total == links.total
    if kind != "road" or len(out.lanes) > 1:
        assert links.total > 0


def test_gt_frames_cover_curves_and_junctions(worlds):
    """The frames above hold a curved road and arms meeting at junctions (else they test less)."""
    road = worlds["road"]
    curv = []
    for scene in FRAMES["road"][0]:
        lanes = lane_ground_truth(road, scene * 10).lanes
        t = [np.diff(l.centerline[:, :2], axis=0) for l in lanes]
        heading = [np.unwrap(np.arctan2(d[:, 1], d[:, 0])) for d in t]
        curv.append(max(float(np.ptp(h)) for h in heading))
    assert max(curv) > np.radians(20)
    for kind in ("tjunction", "crossing"):
        gt = lane_ground_truth(worlds[kind], 9)
        assert gt.connectors


@pytest.mark.parametrize(
    "kind,scene,k", [("road", 0, 5), ("road", 3, 5), ("crossing", 0, 9), ("tjunction", 1, 0)]
)
def test_gt_centerlines_give_lanes_and_links(worlds, kind, scene, k):
    """4-class input (GT centerlines): the lanes are the centerlines' pieces; on a road every lane
    is found, in junctions links are mostly right (a path that no other path shares stays one lane
    from its arm into the junction, so there the pieces need not be the GT's lanes)."""
    ds = worlds[kind]
    i = scene * ds.frames_per_scene + k
    elements = elements_from_vectors(ds.ground_truth(i)["vectors"])
    lanes = derive_lanes(elements, LaneConfig())
    gt = lane_ground_truth(ds, i)
    assert all(l.directed for l in lanes)
    matches = match_lanes([l.centerline for l in gt.lanes], [l.centerline for l in lanes])
    links = neighbour_links(gt.lanes, lanes, matches, gt.connectors)
    arm = [g for g, l in enumerate(gt.lanes) if l.id not in gt.connectors and l.length > 10.0]
    found = {g for g, _, _ in matches}
    if kind == "road":
        assert [gt.names[gt.lanes[g].id] for g in arm if g not in found] == []
        assert links.total > 0 and links.correct == links.total
    else:
        assert links.total > 0 and links.correct >= 0.75 * links.total
        assert any(len(l.successors) > 1 for l in lanes)  # the paths part in the junction


def test_a_repeated_boundary_does_not_flip_the_road():
    """A kerb predicted twice (a lower-scoring copy 0.3 m off) would be crossed twice; the copy is
    dropped, so the pavement behind it stays not drivable."""
    els = [*straight_road(), element("boundary", line(-8.3), score=0.4)]
    grid = drivable_grid(els, PC_RANGE, LaneConfig(resolution=0.5))
    x, _ = grid.frame.centres_model()
    assert np.all(grid.data[x < -8.5] == OCCUPIED) and np.all(grid.data[np.abs(x) < 8.0] == FREE)
    assert len(derive_lanes(els)) == 4


def test_vehicle_forward_in_the_model_frame():
    np.testing.assert_allclose(vehicle_forward(nuscenes_rig().lidar2ego), (0.0, 1.0), atol=0.02)
    np.testing.assert_allclose(vehicle_forward(np.eye(4)), (1.0, 0.0))  # AV2: the model frame is the ego's
    # the lanes of a road along the model's x axis run along +x with that forward
    els = [
        element(n, line(x)[:, ::-1]) for n, x in zip(("boundary", "divider", "boundary"), (-4.0, 0.0, 4.0))
    ]
    for lane in derive_lanes(els, forward=vehicle_forward(np.eye(4))):
        assert lane.centerline[-1, 0] > lane.centerline[0, 0]
