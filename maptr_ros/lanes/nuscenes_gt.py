"""Lane ground truth of a nuScenes sample from the map expansion's ``lane`` / ``lane_connector`` layers.

The lanes and lane connectors of the frame's patch (the map GT's patch,
:func:`maptr_ros.data.nuscenes.official_patch`) as :class:`~maptr_ros.lanes.lane.Lane` objects in
the patch's local frame (the 2-D LiDAR frame of the GT vectors, x right, y forward, z = 0), in a
:class:`~maptr_ros.lanes.synthetic_gt.LaneGroundTruth` shaped like the synthetic world's, so the
scorer treats both alike:

- centerline: the record's 0.5 m ``discretize_lanes`` centre line (driving direction) cut by the
  patch as the centerline GT cuts it (:func:`maptr_ros.data.map_gt.clip_centerlines`); the longest
  piece inside, resampled every 0.5 m; lanes shorter than 1 m in the patch are left out;
- borders: the edges of the record's polygon, found from each centerline point along the normal to
  either side (up to :data:`BORDER_SEARCH` metres); ``width`` = median distance between them; no
  polygon (or no edge found on a side): no border there, width 0;
- border kinds, lanes only: a lane connector carries no paint in the map, so both its kinds stay
  ``KIND_UNKNOWN`` (how the scorer and the demo bag tell connectors). A side is ``KIND_DIVIDER``
  where the lane record lists painted divider segments on it (a ``segment_type`` other than
  ``NIL``) or the border runs along a ``lane_divider`` / ``road_divider`` line (at least half of
  its points within :data:`KIND_TOLERANCE`); else ``KIND_BOUNDARY`` where it runs along the edge of
  the road surface (road segments ∪ lanes, the boundary GT's surface); else unknown. The paint
  style is not taken from the segment types (nuScenes marks ordinary dashed lines
  ``DOUBLE_DASHED_WHITE``), so lane changes are unknown across dividers and forbidden across kerbs;
- neighbours, lanes only: the lane (layer ``lane``) whose polygon holds at least half of the points
  :data:`NEIGHBOUR_PROBE` metres beyond a border that is not a kerb; else 0 (none determinable);
- successors / predecessors: the map's connectivity (``NuScenesMap.get_outgoing_lane_ids`` /
  ``get_incoming_lane_ids``); links to lanes not in the frame are dropped;
- ids: :class:`LaneIds`, one per token, stable across the frames that share one (a bag's scene);
- drivable: the road surface ∩ patch in the local frame (:func:`maptr_ros.data.map_gt.road_surface`:
  its edges are the ``boundary`` GT elements, which the node's drivable grid is built from).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from maptr_ros.data import map_gt

BORDER_SEARCH = 8.0
"""Farthest a lane polygon's edge is looked for from the centerline [m]."""
KIND_TOLERANCE = 0.5
"""A border point lies on a divider line / the road's edge within this distance [m]."""
KIND_SHARE = 0.5
"""Share of a border's points that must lie on a divider / the road's edge (or, for a neighbour,
inside that lane) for the side to count."""
NEIGHBOUR_PROBE = 0.3
"""Distance beyond a border where a neighbour lane's polygon is looked for [m]."""
SURFACE_MARGIN = 10.0
"""The road surface for the kerb test is cut by the patch grown by this much [m] (the patch's own
edges are no kerb)."""
NIL_SEGMENT = "NIL"
CONNECTOR_LAYER = "lane_connector"


class LaneIds:
    """Lane ids (1, 2, ...) by token in first-seen order: the same token keeps its id."""

    def __init__(self):
        self._ids: dict[str, int] = {}

    def __call__(self, token: str) -> int:
        return self._ids.setdefault(token, len(self._ids) + 1)

    def __len__(self) -> int:
        return len(self._ids)


def _longest_piece(parts) -> np.ndarray | None:
    """The longest (n, 2) piece, None when shorter than the GT minimum."""
    from .polylines import arc_lengths
    from .synthetic_gt import MIN_GT_LANE_LENGTH

    def length(p):
        return float(arc_lengths(p)[-1]) if len(p) > 1 else 0.0

    best = max(parts, key=length)
    return best if length(best) >= MIN_GT_LANE_LENGTH else None


def _ring_segments(polygon) -> tuple:
    """(a (S, 3), b (S, 3)) edges of a polygon's rings (local frame)."""
    from .polylines import as_points3, segments

    rings = [polygon.exterior, *polygon.interiors] if polygon.geom_type == "Polygon" else []
    if polygon.geom_type == "MultiPolygon":
        rings = [r for p in polygon.geoms for r in (p.exterior, *p.interiors)]
    a, b, _ = segments([as_points3(np.asarray(r.coords)[:, :2]) for r in rings])
    return a, b


def _fill_missing(dist: np.ndarray, arc: np.ndarray) -> np.ndarray | None:
    """Distances with the misses (inf) interpolated along the arc; None when all missed."""
    ok = np.isfinite(dist)
    if not ok.any():
        return None
    return np.interp(arc, arc[ok], dist[ok]) if not ok.all() else dist


def lane_borders(centerline: np.ndarray, polygon) -> tuple:
    """(left (N, 3) or (0, 3), right (N, 3) or (0, 3), width) of a centerline (N, 3) inside its lane
    polygon (local frame): the polygon's edges along the normals, the ray origins at the two ends
    moved a little inwards along the line so a ray does not run along the end edge."""
    from .polylines import arc_lengths, cast_rays, left_normals, tangents

    empty = np.zeros((0, 3))
    if polygon is None or polygon.is_empty or len(centerline) < 2:
        return empty, empty, 0.0
    seg_a, seg_b = _ring_segments(polygon)
    t = tangents(centerline)
    n = left_normals(t)
    arc = arc_lengths(centerline)
    nudge = min(0.05, arc[-1] / 4.0)
    origins = centerline[:, :2].copy()
    origins[0] += nudge * t[0]
    origins[-1] -= nudge * t[-1]
    out = []
    for sign in (1.0, -1.0):
        dist, _, _ = cast_rays(origins, sign * n, seg_a, seg_b, BORDER_SEARCH)
        out.append(_fill_missing(dist, arc))
    n3 = np.concatenate([n, np.zeros((len(n), 1))], axis=1)
    left = empty if out[0] is None else centerline + out[0][:, None] * n3
    right = empty if out[1] is None else centerline - out[1][:, None] * n3
    width = float(np.median(out[0] + out[1])) if out[0] is not None and out[1] is not None else 0.0
    return left, right, width


def _painted(record: dict, side: str) -> bool:
    """The lane record lists a painted divider segment on ``side`` (``left`` / ``right``)."""
    segs = record.get(f"{side}_lane_divider_segments") or []
    return any(s.get("segment_type", NIL_SEGMENT) != NIL_SEGMENT for s in segs)


def _share_near(points: np.ndarray, geometry) -> float:
    """Share of ``points`` (N, >=2) within :data:`KIND_TOLERANCE` of ``geometry`` (0 when empty)."""
    import shapely

    if geometry is None or geometry.is_empty or not len(points):
        return 0.0
    d = shapely.distance(shapely.points(points[:, :2]), geometry)
    return float(np.mean(d <= KIND_TOLERANCE))


def border_kind(record: dict, side: str, border: np.ndarray, dividers, road_edge) -> int:
    """``KIND_*`` of one side of a lane (see the module docstring): ``dividers`` / ``road_edge``
    shapely lines in the border's frame."""
    from .lane import KIND_BOUNDARY, KIND_DIVIDER, KIND_UNKNOWN

    if _painted(record, side) or _share_near(border, dividers) >= KIND_SHARE:
        return KIND_DIVIDER
    if _share_near(border, road_edge) >= KIND_SHARE:
        return KIND_BOUNDARY
    return KIND_UNKNOWN


def _neighbour(border: np.ndarray, outward: np.ndarray, polygons: dict, own: int) -> int:
    """Id of the lane polygon (``polygons``: id -> local polygon) holding at least
    :data:`KIND_SHARE` of the points just beyond ``border``, else 0."""
    import shapely

    if not len(border):
        return 0
    probe = border[:, :2] + NEIGHBOUR_PROBE * outward
    best, best_share = 0, 0.0
    for lane_id, poly in polygons.items():
        if lane_id == own:
            continue
        share = float(np.mean(shapely.contains_xy(poly, probe[:, 0], probe[:, 1])))
        if share > best_share:
            best, best_share = lane_id, share
    return best if best_share >= KIND_SHARE else 0


def lane_ground_truth(nusc_map, patch: map_gt.Patch, ids: LaneIds | None = None):
    """GT lanes and drivable area of the map (a :class:`~maptr_ros.data.nuscenes.NuScenesMapGT`)
    inside ``patch``, in its local frame -> :class:`~maptr_ros.lanes.synthetic_gt.LaneGroundTruth`
    (``names``: id -> token, ``by_name``: token -> id, ``connectors``: ids of lane connectors,
    ``marked`` empty: the map has no paint extents to give)."""
    from shapely import force_2d
    from shapely.ops import unary_union

    from .lane import KIND_BOUNDARY, Lane, change_across
    from .polylines import as_points3, left_normals, resample, tangents
    from .synthetic_gt import GT_STEP, LaneGroundTruth

    ids = ids if ids is not None else LaneIds()
    wide = replace(patch, height=patch.height + 2 * SURFACE_MARGIN, width=patch.width + 2 * SURFACE_MARGIN)
    records = nusc_map.lane_records(wide.polygon)
    clipped = map_gt.clip_centerlines([lane for _, _, lane in records], patch)
    visible = []
    for layer, rec, lane in records:
        if lane.token not in clipped:
            continue
        piece = _longest_piece(clipped[lane.token][0])
        if piece is not None:
            visible.append((layer, rec, lane, resample(as_points3(piece), GT_STEP)))
    by_token = {lane.token: ids(lane.token) for _, _, lane, _ in visible}
    local_poly = {
        by_token[lane.token]: patch.to_local(force_2d(lane.polygon)) if lane.polygon is not None else None
        for _, _, lane, _ in visible
    }
    lane_polys = {  # the lanes a neighbour may be (connectors overlap in junctions)
        by_token[lane.token]: local_poly[by_token[lane.token]]
        for layer, _, lane, _ in visible
        if layer != CONNECTOR_LAYER and lane.polygon is not None
    }
    roads, lane_areas = nusc_map.surface_polygons(wide.polygon)
    edge = map_gt.road_surface(roads, lane_areas, wide).boundary
    dividers = unary_union(map_gt.divider_instances(nusc_map.divider_lines(wide.polygon), wide))
    lanes, connectors = [], set()
    for layer, rec, lane, c in visible:
        lane_id = by_token[lane.token]
        left, right, width = lane_borders(c, local_poly[lane_id])
        gt = Lane(
            id=lane_id,
            centerline=c,
            left_border=left,
            right_border=right,
            width=width,
            confidence=1.0,
            directed=True,
            successors=[by_token[t] for t in lane.outgoing if t in by_token],
            predecessors=[by_token[t] for t in lane.incoming if t in by_token],
        )
        if layer == CONNECTOR_LAYER:
            connectors.add(lane_id)
        else:
            n = left_normals(tangents(c))
            gt.left_kind = border_kind(rec, "left", left, dividers, edge)
            gt.right_kind = border_kind(rec, "right", right, dividers, edge)
            if gt.left_kind != KIND_BOUNDARY:
                gt.left_neighbor = _neighbour(left, n, lane_polys, lane_id)
            if gt.right_kind != KIND_BOUNDARY:
                gt.right_neighbor = _neighbour(right, -n, lane_polys, lane_id)
            gt.left_change, gt.right_change = change_across(gt.left_kind), change_across(gt.right_kind)
        lanes.append(gt)
    drivable = map_gt.road_surface(roads, lane_areas, patch)  # the wider query holds the patch's
    names = {v: k for k, v in by_token.items()}
    return LaneGroundTruth(
        lanes, names, connectors, {}, drivable, patch.to_local(patch.polygon), dict(by_token)
    )
