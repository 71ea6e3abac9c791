"""Vector map ground truth by the official MapTRv2 rules (pure shapely, no dataset code).

Both the nuScenes reader and the synthetic world describe their map around one frame as plain
shapely geometries in *global* coordinates and call :func:`vectorize_local_map`, which returns
the sample ``vectors`` list of ``docs/DESIGN.md``: ``[{"cls": int, "pts": (n, 2) float64}, ...]``
in the 2-D LiDAR-yaw frame (x right, y forward, metres), classes in the order
divider (0), ped_crossing (1), boundary (2), centerline (3).

Rules (the official converter, github.com/hustvl/MapTR, branch maptrv2, commit e03f097:
``tools/maptrv2/custom_nusc_map_converter.py``):

* patch: centre = lidar2global translation, angle = yaw of the LiDAR x axis, a 30 m (x) by 60 m (y)
  box rotated by that angle; every geometry is cut by the patch in global coordinates, then
  rotated by -angle about the centre and translated to the origin.
* divider: ``line ∩ patch``, multi-lines split, no merging.
* ped_crossing: valid polygons ∩ patch -> union -> exteriors clockwise, holes counter-clockwise
  -> ``∩ box(±15.2, ±30.2)`` -> ``linemerge`` of multi-lines.
* boundary: union(union(road segments), union(lanes)) -> same ring handling -> ``∩ box(±14.8, ±29.8)``.
* centerline: lanes / lane connectors whose polygon meets the patch; their discretised centre
  lines (xy rounded to 3 decimals) ∩ patch, to the local frame; a directed graph over the rounded
  points with lane-to-lane links; every simple path from a root to a leaf,
  ``simplify(0.2, preserve_topology=True)``.

Where the official code would raise on a degenerate intersection (a line touching the patch in
a single point gives a point or a geometry collection), only the line parts are kept.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np
from shapely import affinity, ops
from shapely.geometry import LinearRing, LineString, MultiLineString, Polygon, box
from shapely.geometry.base import BaseGeometry

from ..vocabulary import CLASS_IDS, PC_RANGE

DIVIDER, PED_CROSSING, BOUNDARY, CENTERLINE = (
    CLASS_IDS[n] for n in ("divider", "ped_crossing", "boundary", "centerline")
)
ALL_CLASS_IDS = (DIVIDER, PED_CROSSING, BOUNDARY, CENTERLINE)

PATCH_HEIGHT = PC_RANGE[4] - PC_RANGE[1]  # 60 m along the local y axis (forward)
PATCH_WIDTH = PC_RANGE[3] - PC_RANGE[0]  # 30 m along the local x axis (right)
PED_MARGIN = 0.2  # ped crossings are cut by a box 0.2 m *larger* than the patch
BOUNDARY_MARGIN = -0.2  # boundaries by a box 0.2 m *smaller* (opens rings at the border)
CENTERLINE_SIMPLIFY = 0.2
ROUND_DECIMALS = 3


@dataclass(frozen=True)
class Patch:
    """The local map window: centre (x, y) in global metres, yaw of the LiDAR x axis in degrees."""

    x: float
    y: float
    angle_deg: float
    height: float = PATCH_HEIGHT
    width: float = PATCH_WIDTH

    @property
    def polygon(self) -> Polygon:
        """The patch in global coordinates (the nuScenes ``get_patch_coord`` box)."""
        rect = box(
            self.x - self.width / 2.0,
            self.y - self.height / 2.0,
            self.x + self.width / 2.0,
            self.y + self.height / 2.0,
        )
        return affinity.rotate(rect, self.angle_deg, origin=(self.x, self.y), use_radians=False)

    def to_local(self, geom: BaseGeometry) -> BaseGeometry:
        """Global -> 2-D LiDAR-yaw frame (rotate by -angle about the centre, then translate)."""
        geom = affinity.rotate(geom, -self.angle_deg, origin=(self.x, self.y), use_radians=False)
        return affinity.affine_transform(geom, [1.0, 0.0, 0.0, 1.0, -self.x, -self.y])


def patch_from_lidar2global(
    lidar2global: np.ndarray, height: float = PATCH_HEIGHT, width: float = PATCH_WIDTH
) -> Patch:
    """Patch of a frame from its lidar2global (4, 4) pose.

    The angle is the yaw of the rotated LiDAR x axis, ``atan2(R[1,0], R[0,0])`` (what
    ``quaternion_yaw`` computes), in degrees.
    """
    T = np.asarray(lidar2global, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"lidar2global must be (4, 4), got {T.shape}")
    yaw = math.atan2(T[1, 0], T[0, 0])
    return Patch(float(T[0, 3]), float(T[1, 3]), math.degrees(yaw), height, width)


# ------------------------------------------------------------------------------------------
# geometry helpers


def _parts(geom: BaseGeometry, kind: type) -> list:
    """Geometries of one ``kind`` (LineString or Polygon) inside a geometry, in GEOS order."""
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, kind):
        return [LineString(geom.coords)] if kind is LineString else [geom]  # a LinearRing -> LineString
    out: list = []
    for g in getattr(geom, "geoms", ()):
        out.extend(_parts(g, kind))
    return out


def _line_parts(geom: BaseGeometry) -> list[LineString]:
    """LineStrings of a geometry (points and polygons dropped)."""
    return _parts(geom, LineString)


def _polygon_parts(geom: BaseGeometry) -> list[Polygon]:
    return _parts(geom, Polygon)


def _as_2d(geom: BaseGeometry) -> BaseGeometry:
    from shapely import force_2d

    return force_2d(geom)


def _clip(geoms: Iterable[BaseGeometry], patch: Patch, kind: type, valid_only: bool) -> list:
    """Each geometry ∩ patch (global coords), to the local frame, its parts of ``kind``."""
    patch_poly = patch.polygon
    out: list = []
    for geom in geoms:
        if geom is None or geom.is_empty or (valid_only and not geom.is_valid):
            continue
        cut = _as_2d(geom).intersection(patch_poly)
        if not cut.is_empty:
            out.extend(_parts(patch.to_local(cut), kind))
    return out


def _clip_polygons(polygons: Iterable[Polygon], patch: Patch) -> list[Polygon]:
    """Valid polygons ∩ patch, to the local frame (invalid polygons are skipped, as officially)."""
    return _clip(polygons, patch, Polygon, valid_only=True)


def _rings_to_instances(union: BaseGeometry, local_box: Polygon) -> list[LineString]:
    """Exteriors clockwise, holes counter-clockwise, each ∩ local_box, multi-lines merged."""
    polys = _polygon_parts(union)
    exteriors = [p.exterior for p in polys]
    interiors = [ring for p in polys for ring in p.interiors]
    results: list[BaseGeometry] = []
    for ring, want_ccw in [(r, False) for r in exteriors] + [(r, True) for r in interiors]:
        if ring.is_ccw != want_ccw:
            ring = LinearRing(list(ring.coords)[::-1])
        lines = ring.intersection(local_box)
        if isinstance(lines, MultiLineString):
            lines = ops.linemerge(lines)
        elif not isinstance(lines, LineString) and not lines.is_empty:
            parts = _line_parts(lines)
            lines = ops.linemerge(parts) if len(parts) > 1 else (parts[0] if parts else lines)
        results.append(lines)
    instances: list[LineString] = []
    for lines in results:
        instances.extend(_line_parts(lines))
    return instances


def _local_box(patch: Patch, margin: float) -> Polygon:
    mx, my = patch.width / 2.0 + margin, patch.height / 2.0 + margin
    return box(-mx, -my, mx, my)


# ------------------------------------------------------------------------------------------
# per class


def divider_instances(lines: Iterable[LineString], patch: Patch) -> list[LineString]:
    """Dividers: each line ∩ patch in the local frame; multi-lines split into their parts."""
    return _clip(lines, patch, LineString, valid_only=False)


def ped_crossing_instances(polygons: Iterable[Polygon], patch: Patch) -> list[LineString]:
    """Ped crossings: clipped polygons -> union -> oriented rings ∩ box(±15.2, ±30.2) -> linemerge."""
    clipped = _clip_polygons(polygons, patch)
    if not clipped:
        return []
    return _rings_to_instances(ops.unary_union(clipped), _local_box(patch, PED_MARGIN))


def boundary_instances(
    road_polygons: Iterable[Polygon], lane_polygons: Iterable[Polygon], patch: Patch
) -> list[LineString]:
    """Boundaries: union of road segments ∪ union of lanes -> rings ∩ box(±14.8, ±29.8)."""
    roads = _clip_polygons(road_polygons, patch)
    lanes = _clip_polygons(lane_polygons, patch)
    if not roads and not lanes:
        return []
    parts = [ops.unary_union(g) for g in (roads, lanes) if g]
    union = ops.unary_union(parts)
    return _rings_to_instances(union, _local_box(patch, BOUNDARY_MARGIN))


@dataclass
class LaneRecord:
    """One lane or lane connector for centerline GT.

    ``centerline``: (n, 2|3) discretised centre line in driving direction (global metres);
    ``polygon``: its area (None = no area check, the line alone decides);
    ``incoming`` / ``outgoing``: tokens of the lanes that end at its start / start at its end.
    """

    token: str
    centerline: np.ndarray
    polygon: Polygon | None = None
    incoming: Sequence[str] = ()
    outgoing: Sequence[str] = ()


def clip_centerlines(
    lanes: Iterable[LaneRecord], patch: Patch
) -> dict[str, tuple[list[np.ndarray], LaneRecord]]:
    """token -> (local parts (n, 2) of the centre line inside the patch, record) of the lanes the
    patch meets: the centerline GT's cut (valid polygon meeting the patch, xy rounded to 3
    decimals), before the lane graph joins them; the lane GT uses it too
    (:mod:`maptr_ros.lanes.nuscenes_gt`)."""
    patch_poly = patch.polygon
    out: dict[str, tuple[list[np.ndarray], LaneRecord]] = {}
    for lane in lanes:
        if lane.polygon is not None:
            if not lane.polygon.is_valid or lane.polygon.intersection(patch_poly).is_empty:
                continue
        pts = np.asarray(lane.centerline, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[0] < 2:
            continue
        line = LineString(pts[:, :2].round(ROUND_DECIMALS))
        if line.is_empty:
            continue
        cut = line.intersection(patch_poly)
        if cut.is_empty:
            continue
        parts = [np.asarray(p.coords).round(ROUND_DECIMALS) for p in _line_parts(patch.to_local(cut))]
        if parts:
            out[lane.token] = (parts, lane)
    return out


def centerline_instances(lanes: Iterable[LaneRecord], patch: Patch) -> list[LineString]:
    """Centerline paths (driving direction) through the lane graph inside the patch.

    Nodes are local points rounded to 3 decimals; edges join consecutive points of each part,
    a predecessor's end to a lane's start and a lane's end to a successor's start (only for
    linked lanes also in the patch). Paths: ``all_simple_paths`` from every node without
    incoming edges to the nodes without outgoing edges, each simplified by 0.2 m.
    """
    clipped = clip_centerlines(lanes, patch)
    graph = nx.DiGraph()
    for _token, (parts, lane) in clipped.items():
        start_pt, end_pt = tuple(parts[0][0]), tuple(parts[-1][-1])
        for part in parts:
            for a, b in zip(part[:-1], part[1:]):
                graph.add_edge(tuple(a), tuple(b))
        for pred in lane.incoming:
            if pred in clipped:
                graph.add_edge(tuple(clipped[pred][0][-1][-1]), start_pt)
        for succ in lane.outgoing:
            if succ in clipped:
                graph.add_edge(end_pt, tuple(clipped[succ][0][0][0]))
    roots = [v for v, d in graph.in_degree() if d == 0]
    leaves = [v for v, d in graph.out_degree() if d == 0]
    out: list[LineString] = []
    for root in roots:
        for path in nx.all_simple_paths(graph, root, leaves):
            out.append(LineString(path).simplify(CENTERLINE_SIMPLIFY, preserve_topology=True))
    return out


# ------------------------------------------------------------------------------------------
# all classes


def vectorize_local_map(
    patch: Patch,
    dividers: Iterable[LineString] = (),
    ped_crossings: Iterable[Polygon] = (),
    road_polygons: Iterable[Polygon] = (),
    lane_polygons: Iterable[Polygon] = (),
    lanes: Iterable[LaneRecord] = (),
    class_ids: Sequence[int] = ALL_CLASS_IDS,
) -> list[dict]:
    """Sample ``vectors`` of one frame: ``[{"cls": id, "pts": (n, 2) float64}, ...]``.

    Inputs are global-frame shapely geometries: ``dividers`` (road dividers then lane dividers,
    the official order), ``ped_crossings``, ``road_polygons`` (road segments), ``lane_polygons``,
    ``lanes`` (:class:`LaneRecord`, lane connectors then lanes). Output grouped by class in
    ``class_ids`` order, raw vertices (closed rings repeat their first point).
    """
    builders = {
        DIVIDER: lambda: divider_instances(dividers, patch),
        PED_CROSSING: lambda: ped_crossing_instances(ped_crossings, patch),
        BOUNDARY: lambda: boundary_instances(road_polygons, lane_polygons, patch),
        CENTERLINE: lambda: centerline_instances(lanes, patch),
    }
    vectors: list[dict] = []
    for cid in class_ids:
        if cid not in builders:
            raise ValueError(f"unknown map class id {cid}; expected one of {ALL_CLASS_IDS}")
        for line in builders[cid]():
            vectors.append({"cls": int(cid), "pts": np.asarray(line.coords, dtype=np.float64)[:, :2]})
    return vectors


# ------------------------------------------------------------------------------------------
# the road surface of the lane ground truth (maptr_ros.lanes.nuscenes_gt)


def road_surface(
    road_polygons: Iterable[Polygon], lane_polygons: Iterable[Polygon], patch: Patch
) -> BaseGeometry:
    """The road surface of the boundary GT in the local frame: union of the valid road segments
    and lanes ∩ patch (its edges inside the patch are the boundaries of
    :func:`boundary_instances`); an empty polygon where none."""
    parts = _clip_polygons(road_polygons, patch) + _clip_polygons(lane_polygons, patch)
    return ops.unary_union(parts) if parts else Polygon()
