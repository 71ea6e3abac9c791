"""Randomised appearance of the synthetic world: every knob changes the image and never the
ground truth, the style holdout is never drawn by the train family, the fixed world is unchanged."""

import numpy as np
import pytest
from shapely.geometry import Point
from synthetic_golden import assert_close_to_golden, load_golden, render_appearance_sample

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.data.synthetic import SyntheticDataset, make_scene
from maptr_ros.data.synthetic.appearance import (
    EDGES,
    FAMILIES,
    apply,
    apply_appearance,
    is_cream,
    is_grey_gravel,
    is_holdout_style,
    sample_appearance,
)
from maptr_ros.data.synthetic.dataset import Scene, _vectorise, ego_pose_matrix
from maptr_ros.data.synthetic.layout import generate_layout
from maptr_ros.data.synthetic.paint import paint_color
from maptr_ros.data.synthetic.renderer import Renderer
from maptr_ros.data.synthetic.trajectory import place_vehicles


def _small_scene():
    """A small 4-way crossing (60 m arms, cheap to paint), the ego 15 m before it on a two-lane
    arm, a zebra ahead, buildings, parked vehicles and a sidewalk."""
    layout = generate_layout(np.random.default_rng(4), "appearance-test", "crossing", min_arm_length=60.0)
    pts = np.asarray(layout.lanes["a0b0"].line.coords)
    k = len(pts) - 31
    d = pts[k + 1] - pts[k]
    poses = np.array([[pts[k][0], pts[k][1], np.arctan2(d[1], d[0])]])
    vehicles = place_vehicles(layout, poses, np.random.default_rng(4), density=0.1)
    return Scene("appearance-test", layout, poses, vehicles)


@pytest.fixture(scope="module")
def scene():
    return _small_scene()


@pytest.fixture(scope="module")
def scene_gt():
    """The GT of a never painted copy of ``scene``."""
    return _gt(_small_scene(), nuscenes_rig())


@pytest.fixture(scope="module")
def renderer():
    return Renderer(nuscenes_rig(), 0.1, supersample=1, noise=0.0)


def _render(renderer, scene, vehicles=True) -> np.ndarray:
    images, _ = renderer.render(
        scene.layout,
        ego_pose_matrix(scene.poses[0]),
        scene.vehicles if vehicles else [],
        np.random.default_rng(0),
    )
    return np.stack(images)


def _geometry(layout) -> tuple:
    """Everything about a layout that is ground truth (or placement), as comparable values."""
    return (
        [(d.line.wkb, d.is_road_divider) for d in layout.dividers],
        [c.polygon.wkb for c in layout.crossings],
        layout.drivable.wkb,
        [
            (k, v.line.wkb, v.width, tuple(v.successors), tuple(v.predecessors))
            for k, v in layout.lanes.items()
        ],
        [(b.corners.tobytes(), b.height) for b in layout.buildings],
        [(a.ref.tobytes(), a.normal.tobytes()) for a in layout.arms],
    )


def _gt(scene, rig) -> list:
    """GT vectors of the scene's first pose, built from the layout as it is now."""
    scene.layout.__dict__.pop("_gt_inputs", None)
    lidar2global = ego_pose_matrix(scene.poses[0]) @ rig.lidar2ego
    return [(v["cls"], v["pts"].tobytes()) for v in _vectorise(scene.layout, lidar2global, True)]


BASE = dict(
    edge="kerb",
    sidewalk=True,
    buildings=True,
    vehicles=True,
    patches=0,
    wear=0.0,
    crossing_wear=0.0,
    paint_contrast=1.0,
    center_style="solid",
    center_color="white",
    lane_style="dashed",
    lane_color="white",
    dash=3.0,
    period=6.0,
    line_width=0.15,
    texture_gain=0.1,
    sky="clear",
    shadow=0.35,
    shadow_offset=0.0,
)

# (knobs of the base this case needs, the knob forced to another value)
KNOBS = [
    ({}, dict(asphalt=np.array([40.0, 45.0, 60.0]))),
    ({}, dict(texture_gain=0.0)),
    ({}, dict(patches=4)),
    ({}, dict(white=np.array([175.0, 178.0, 180.0]))),
    (dict(center_color="yellow"), dict(yellow=np.array([20.0, 150.0, 200.0]))),
    ({}, dict(paint_contrast=0.7)),
    ({}, dict(center_style="double")),
    ({}, dict(center_style="dashed")),
    ({}, dict(center_color="yellow")),
    ({}, dict(lane_style="solid")),
    ({}, dict(lane_style="double")),
    ({}, dict(lane_color="yellow")),
    ({}, dict(dash=1.2, period=3.0)),
    ({}, dict(line_width=0.25)),
    ({}, dict(wear=0.5)),
    ({}, dict(crossing_color="yellow")),
    ({}, dict(crossing_wear=0.4)),
    ({}, dict(edge="none")),
    ({}, dict(edge="line")),
    ({}, dict(edge="wall")),
    ({}, dict(kerb=np.array([120.0, 120.0, 125.0]))),
    (dict(edge="none"), dict(shoulder=np.array([150.0, 150.0, 150.0]))),
    (dict(edge="none"), dict(shoulder_width=2.5)),
    ({}, dict(ground=np.array([90.0, 160.0, 200.0]))),
    (dict(edge="line"), dict(edge_line_color="yellow")),
    (dict(edge="line"), dict(edge_line_width=0.25)),
    (dict(edge="line"), dict(edge_line_inset=0.2)),
    (dict(edge="wall"), dict(wall=np.array([90.0, 90.0, 200.0]))),
    (dict(edge="wall"), dict(wall_width=0.6)),
    (dict(edge="wall"), dict(wall_height=1.1)),
    ({}, dict(sidewalk=False)),
    ({}, dict(sidewalk_color=np.array([200.0, 100.0, 100.0]))),
    ({}, dict(light=0.7)),
    ({}, dict(sun=2.0)),
    ({}, dict(sun_z=0.25)),
    ({}, dict(shadow=0.8)),
    ({}, dict(shadow_offset=1.5)),
    ({}, dict(ambient=0.4)),
    ({}, dict(sky="overcast", sky_top=np.array([180.0, 180.0, 180.0]))),
    ({}, dict(sky_bottom=np.array([110.0, 160.0, 235.0]))),
    ({}, dict(fog=40.0)),
    ({}, dict(buildings=False)),
]


@pytest.mark.parametrize("base_changes,knob", KNOBS, ids=[",".join(k) for _, k in KNOBS])
def test_each_knob_changes_the_image_never_the_ground_truth(scene, scene_gt, renderer, base_changes, knob):
    geometry = _geometry(scene.layout)
    base = sample_appearance(np.random.default_rng(7), "train").replace(**{**BASE, **base_changes})
    apply(scene.layout, base)
    before = _render(renderer, scene)
    apply(scene.layout, base.replace(**knob))
    after = _render(renderer, scene)
    assert not np.array_equal(before, after), f"forcing {knob} did not change the image"
    assert _geometry(scene.layout) == geometry
    assert _gt(scene, nuscenes_rig()) == scene_gt
    apply(scene.layout, base)  # painting is a function of the appearance: no state is left behind
    assert np.array_equal(_render(renderer, scene), before)


def test_vehicles_knob_is_in_the_style(scene):
    base = sample_appearance(np.random.default_rng(7), "train")
    for on in (True, False):
        apply(scene.layout, base.replace(vehicles=on, buildings=not on))
        assert scene.layout.style["vehicles"] is on and scene.layout.style["buildings"] is (not on)


@pytest.mark.parametrize("family", FAMILIES)
def test_apply_appearance_keeps_geometry_and_gt_and_is_reproducible(family):
    rig = nuscenes_rig()
    for j, kind in enumerate(("road", "crossing")):
        s = make_scene(1, "train", j, 2, kind=kind)
        geometry, gt = _geometry(s.layout), _gt(s, rig)
        dividers, crossings, drivable = list(s.layout.dividers), list(s.layout.crossings), s.layout.drivable
        apply_appearance(s.layout, np.random.default_rng(j), family)
        assert s.layout.style["family"] == family
        assert _geometry(s.layout) == geometry
        assert all(a is b for a, b in zip(s.layout.dividers, dividers)) and s.layout.drivable is drivable
        assert all(a is b for a, b in zip(s.layout.crossings, crossings))
        assert _gt(s, rig) == gt
        other = make_scene(1, "train", j, 2, kind=kind)
        apply_appearance(other.layout, np.random.default_rng(j), family)
        assert [(d.style, d.color, d.width, d.phase, d.wear) for d in other.layout.dividers] == [
            (d.style, d.color, d.width, d.phase, d.wear) for d in s.layout.dividers
        ]


def test_unknown_family_is_refused():
    with pytest.raises(ValueError, match="family"):
        sample_appearance(np.random.default_rng(0), "test")


def test_train_family_never_draws_the_holdout_look():
    rng = np.random.default_rng(2026)
    edges = dict.fromkeys(EDGES, 0)
    curbless_grass = 0
    for _ in range(500):
        a = sample_appearance(rng, "train")
        edges[a.edge] += 1
        assert a.palette == "train"
        for paint in (a.white, a.yellow):
            faded = a.asphalt + a.paint_contrast * (paint - a.asphalt)
            assert not is_cream(paint) and not is_cream(faded), (paint, faded)
        assert a.shoulder_kind != "grey_gravel" and not is_grey_gravel(a.shoulder), a.shoulder
        curbless_grass += a.edge in ("none", "line") and a.shoulder_kind == "grass"
    # the failure case (no kerb: a painted edge line or bare asphalt onto grass) is trained on
    assert min(edges.values()) > 30 and curbless_grass > 50, edges
    for _ in range(100):
        a = sample_appearance(rng, "holdout")
        assert a.palette == "cream" and is_cream(a.white) and is_cream(a.yellow)
        assert a.edge == "line" and a.shoulder_kind == "grey_gravel" and is_grey_gravel(a.shoulder)


def test_painted_styles_tell_the_families_apart():
    layout = make_scene(0, "train", 1, 2).layout
    assert not is_holdout_style(layout.style)  # the fixed world's own paint
    rng = np.random.default_rng(5)
    for family in FAMILIES:
        for _ in range(30):
            apply_appearance(layout, rng, family)
            assert is_holdout_style(layout.style) is (family == "holdout")
            assert paint_color(layout.style, "white").shape == (3,)


@pytest.mark.parametrize("edge", EDGES)
def test_every_road_edge_shows_a_cue_at_the_gt_boundary(edge):
    """Top-down texture (no texture noise): just outside the drivable edge (the GT road boundary) the
    colour differs clearly from the asphalt a metre inside; a painted edge line is brighter than the
    asphalt."""
    renderer = Renderer(nuscenes_rig(), 0.16, supersample=1, noise=0.0)
    grid = renderer.near
    for j in range(6):
        layout = generate_layout(np.random.default_rng(40 + j), "edge-test", min_arm_length=60.0)
        pts = np.asarray(layout.lanes["a0f0"].line.coords)
        k = len(pts) // 3 if layout.kind == "road" else 20
        d = pts[k + 1] - pts[k]
        s = Scene("edge-test", layout, np.array([[pts[k][0], pts[k][1], np.arctan2(d[1], d[0])]]), [])
        family = "holdout" if edge == "line" and j % 2 else "train"
        app = sample_appearance(np.random.default_rng(j), family).replace(
            edge=edge, texture_gain=0.0, patches=0
        )
        apply(s.layout, app)
        ego2global = ego_pose_matrix(s.poses[0])
        atlas = np.zeros(renderer.atlas_shape, np.uint8)
        renderer._draw_texture(atlas, grid, s.layout, ego2global, [])
        g2e = np.linalg.inv(ego2global)

        def colour(p, g2e=g2e, atlas=atlas):
            e = g2e[:2, :2] @ p + g2e[:2, 3]
            col, row = grid.ego_to_px(e[0], e[1])
            return atlas[int(round(row)), int(round(col))].astype(float)

        jumps, lines = [], []
        for geom in s.layout.drivable.geoms:
            ring = np.asarray(geom.exterior.coords)
            for i in range(1, len(ring) - 1, 3):
                p = ring[i]
                if np.linalg.norm(p - ego2global[:2, 3]) > 25.0:
                    continue
                t = ring[i + 1] - ring[i - 1]
                if np.linalg.norm(t) < 1e-6:
                    continue
                n = np.array([-t[1], t[0]]) / np.linalg.norm(t)
                if not geom.contains(Point(*(p + 0.05 * n))):
                    n = -n  # n points into the road
                if not geom.contains(Point(*(p + 1.5 * n))):
                    continue  # a narrow spot (corner)
                inside, outside = colour(p + 1.0 * n), colour(p - 0.15 * n)
                jumps.append(np.linalg.norm(inside - outside))
                if edge == "line":
                    lines.append(colour(p + s.layout.style["edge_line_inset"] * n).mean() - inside.mean())
        assert len(jumps) > 10
        assert np.median(jumps) > 30.0, (edge, j, np.median(jumps))
        if edge == "line":
            assert np.median(lines) > 40.0, (j, np.median(lines))


def test_fixed_world_renders_as_before():
    """The fixed world never sees apply_appearance and renders as before it existed (the stored
    golden, ``test/data``, within the tolerances of ``synthetic_golden``: last-bit differences of
    other CPUs pass, a changed look does not); the new style keys at their defaults change nothing."""
    golden = load_golden()
    now = render_appearance_sample()
    assert_close_to_golden(
        now["images"], now["depth"], golden["appearance_images"], golden["appearance_depth"], "val[1]"
    )
    ds = SyntheticDataset("val", 1, 2, image_scale=0.04)
    scene, _, ego2global = ds.frame_pose(1)
    layout = scene.layout
    plain, _ = ds.renderer.render(layout, ego2global, scene.vehicles, np.random.default_rng(3))
    layout.style.update(
        edge="kerb", shadow=0.35, shadow_offset=0.0, sun_z=0.6, buildings=True, asphalt_patches=[]
    )
    for div in layout.dividers:
        div.wear = 0.0
    defaults, _ = Renderer(ds.base_rig, ds.image_scale).render(
        layout, ego2global, scene.vehicles, np.random.default_rng(3)
    )
    assert all(np.array_equal(a, b) for a, b in zip(plain, defaults))


def test_gt_dividers_lie_on_their_paint_in_every_look():
    """Top-down texture (no texture noise): where a GT divider's paint is (all line styles, wear,
    palettes, faded paint), the texture has the paint's colour, not the asphalt's."""
    from shapely.ops import unary_union

    from maptr_ros.data.synthetic.paint import divider_paint

    renderer = Renderer(nuscenes_rig(), 0.16, supersample=1, noise=0.0)
    grid = renderer.near
    rig = nuscenes_rig()
    checked = 0
    for j in range(6):
        layout = generate_layout(np.random.default_rng(60 + j), "paint-test", "road", min_arm_length=60.0)
        pts = np.asarray(layout.lanes["a0f0"].line.coords)
        k = len(pts) // 3
        d = pts[k + 1] - pts[k]
        scene = Scene("paint-test", layout, np.array([[pts[k][0], pts[k][1], np.arctan2(d[1], d[0])]]), [])
        app = sample_appearance(np.random.default_rng(j), FAMILIES[j % 2]).replace(
            texture_gain=0.0, patches=0
        )
        app = app.replace(lane_style=("dashed", "solid", "double")[j % 3], wear=0.4 if j >= 3 else 0.0)
        apply(layout, app)
        ego2global = ego_pose_matrix(scene.poses[0])
        atlas = np.zeros(renderer.atlas_shape, np.uint8)
        renderer._draw_texture(atlas, grid, layout, ego2global, [])
        lidar2global = ego2global @ rig.lidar2ego
        g2e = np.linalg.inv(ego2global)
        asphalt = layout.style["asphalt"]
        gt_points = [p for v in _vectorise(layout, lidar2global, False) if v["cls"] == 0 for p in v["pts"]]
        for div in layout.dividers:
            paint = unary_union(divider_paint(div))
            colour = paint_color(layout.style, div.color)
            for x, y in gt_points:
                g = lidar2global @ [x, y, 0.0, 1.0]
                if not paint.contains(Point(g[0], g[1]).buffer(0.04)):
                    continue  # a gap, worn away, or another divider's paint
                e = g2e[:2, :2] @ g[:2] + g2e[:2, 3]
                col, row = grid.ego_to_px(e[0], e[1])
                px = atlas[int(round(row)), int(round(col))].astype(float)
                assert np.linalg.norm(px - colour) < np.linalg.norm(px - asphalt), (j, px)
                checked += 1
    assert checked > 50
