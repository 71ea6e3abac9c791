"""Ground-truth lanes and drivable area of a synthetic frame, from the layout that made it.

The layout knows every lane exactly (:mod:`maptr_ros.data.synthetic.layout`): arm lanes at
lateral offsets of their road's reference line, lane connectors through junctions, the paint of
every divider and the road surface. This module cuts them by the frame's patch and moves them into
the 2-D LiDAR frame of the GT vectors (:mod:`maptr_ros.data.map_gt`'s patch rules, x right,
y forward), as :class:`~maptr_ros.lanes.lane.Lane` objects:

- centerline in driving direction, borders at half the lane width to either side (the outermost
  lanes' outer border is the lane's edge; the kerb lies a shoulder beyond it);
- border kinds from the paint (the centre divider's style, dashed lane dividers, the road
  boundary outside the outermost lanes), lane-change states from the kinds;
- left / right neighbours within a road (across the centre divider too: that lane drives the
  other way), none for lane connectors (they overlap in the junction);
- successors / predecessors from the layout's lane graph;
- the part of each arm lane that runs alongside painted dividers (``marked``): where borders
  exist to see it by; near junctions the paint stops before the lane does.

Only the longest piece of a lane inside the patch is kept; lanes shorter than 1 m in it are left
out, and links to lanes left out are dropped.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString
from shapely.ops import unary_union

from ..data.map_gt import Patch, divider_instances, patch_from_lidar2global
from .lane import KIND_BOUNDARY, KIND_DIVIDER_DASHED, STYLE_KINDS, Lane, change_across
from .polylines import as_points3, left_normals, resample, tangents

MIN_GT_LANE_LENGTH = 1.0
GT_STEP = 0.5
_ARM_LANE = re.compile(r"^a(\d+)([fb])(\d+)$")


@dataclass
class LaneGroundTruth:
    """GT of one frame: ``lanes`` (ids 1..n), ``names`` (id -> the layout's lane id), ``connectors``
    (ids of lane connectors), ``marked`` (id -> (M, 3) part of an arm lane alongside paint; absent
    where none), ``drivable`` (shapely road surface in the local frame), ``patch`` (the local
    patch polygon), ``by_name`` (the layout's lane id -> id)."""

    lanes: list
    names: dict
    connectors: set
    marked: dict
    drivable: object
    patch: object = None
    by_name: dict = field(default_factory=dict)


def _local_longest(line: LineString, patch: Patch):
    cut = line.intersection(patch.polygon)
    if cut.is_empty:
        return None
    local = patch.to_local(cut)
    parts = [g for g in getattr(local, "geoms", [local]) if isinstance(g, LineString) and not g.is_empty]
    if not parts:
        return None
    best = max(parts, key=lambda g: g.length)
    return best if best.length >= MIN_GT_LANE_LENGTH else None


def _centre_styles(layout) -> list:
    """Per arm: the paint style of its centre divider (None where it has none)."""
    road_dividers = [d for d in layout.dividers if d.is_road_divider]
    out = []
    for arm in layout.arms:
        mid = LineString(arm.ref).interpolate(0.5, normalized=True)
        best = min(road_dividers, key=lambda d: d.line.distance(mid), default=None)
        out.append(best.style if best is not None and best.line.distance(mid) < 1.0 else None)
    return out


def _arm_links(name: str, layout, centre_styles) -> tuple:
    """(left neighbour name, right neighbour name, left kind, right kind) of arm lane ``name``."""
    m = _ARM_LANE.match(name)
    a, direction, i = int(m[1]), m[2], int(m[3])
    arm = layout.arms[a]
    n_same = arm.n_fwd if direction == "f" else arm.n_bwd
    n_other = arm.n_bwd if direction == "f" else arm.n_fwd
    other = "b" if direction == "f" else "f"
    if i > 0:
        left, left_kind = f"a{a}{direction}{i - 1}", KIND_DIVIDER_DASHED
    else:
        left = f"a{a}{other}0" if n_other > 0 else None
        left_kind = STYLE_KINDS.get(centre_styles[a], KIND_BOUNDARY) if n_other > 0 else KIND_BOUNDARY
    if i + 1 < n_same:
        right, right_kind = f"a{a}{direction}{i + 1}", KIND_DIVIDER_DASHED
    else:
        right, right_kind = None, KIND_BOUNDARY
    return left, right, left_kind, right_kind


def layout_lane_ground_truth(layout, lidar2global) -> LaneGroundTruth:
    """GT lanes and drivable area of ``layout`` around the frame whose LiDAR pose is
    ``lidar2global`` (4, 4)."""
    patch = patch_from_lidar2global(lidar2global)
    centre_styles = _centre_styles(layout)
    paint = divider_instances([d.line for d in layout.dividers], patch)
    paint_union = unary_union(paint) if paint else None
    visible = {}
    for name, lane in layout.lanes.items():
        local = _local_longest(lane.line, patch)
        if local is not None:
            visible[name] = (local, lane)
    ids = {name: k + 1 for k, name in enumerate(visible)}
    lanes, marked, connectors = [], {}, set()
    for name, (local, lane) in visible.items():
        c = resample(np.asarray(local.coords), GT_STEP)
        n = np.concatenate([left_normals(tangents(c)), np.zeros((len(c), 1))], axis=1)
        half = lane.width / 2.0
        gt = Lane(
            id=ids[name],
            centerline=c,
            left_border=c + half * n,
            right_border=c - half * n,
            width=float(lane.width),
            confidence=1.0,
            directed=True,
            successors=[ids[s] for s in lane.successors if s in ids],
            predecessors=[ids[p] for p in lane.predecessors if p in ids],
        )
        if lane.is_connector:
            connectors.add(gt.id)
        else:
            left, right, gt.left_kind, gt.right_kind = _arm_links(name, layout, centre_styles)
            gt.left_neighbor, gt.right_neighbor = ids.get(left, 0), ids.get(right, 0)
            gt.left_change, gt.right_change = change_across(gt.left_kind), change_across(gt.right_kind)
            if paint_union is not None:
                along = local.intersection(paint_union.buffer(half + 0.3, cap_style="flat"))
                parts = [g for g in getattr(along, "geoms", [along]) if isinstance(g, LineString)]
                if parts and max(p.length for p in parts) > GT_STEP:
                    marked[gt.id] = resample(np.asarray(max(parts, key=lambda g: g.length).coords), GT_STEP)
        lanes.append(gt)
    drivable = patch.to_local(layout.drivable.intersection(patch.polygon))
    local_patch = patch.to_local(patch.polygon)
    names = {v: k for k, v in ids.items()}
    return LaneGroundTruth(lanes, names, connectors, marked, drivable, local_patch, dict(ids))


def frame_lidar2global(dataset, i: int) -> tuple:
    """(scene, lidar2global (4, 4)) of sample ``i`` of a ``SyntheticDataset`` (a flat drive: the
    body tilt of 3-D maps is not applied)."""
    scene, _, ego2global = dataset.frame_pose(i)
    return scene, ego2global @ dataset.scene_rig(scene).lidar2ego


def lane_ground_truth(dataset, i: int) -> LaneGroundTruth:
    """GT lanes and drivable area of sample ``i`` of a ``SyntheticDataset``."""
    scene, lidar2global = frame_lidar2global(dataset, i)
    return layout_lane_ground_truth(scene.layout, lidar2global)


def divider_styles(layout, lidar2global, elements, tol: float = 0.25) -> list:
    """Per element: the paint style (``"dashed"`` | ``"solid"`` | ``"double"``) of the layout
    divider a divider element lies on (mean distance of its points within ``tol`` metres), else
    None; elements in the local frame of the frame ``lidar2global``."""
    patch = patch_from_lidar2global(lidar2global)
    painted = []
    for d in layout.dividers:
        for piece in divider_instances([d.line], patch):
            painted.append((piece, d.style))
    out = []
    for e in elements:
        style = None
        if e.class_name == "divider" and painted:
            pts = shapely.points(as_points3(e.points)[:, :2])
            dists = [float(np.mean(shapely.distance(line, pts))) for line, _ in painted]
            k = int(np.argmin(dists))
            style = painted[k][1] if dists[k] <= tol else None
        out.append(style)
    return out
