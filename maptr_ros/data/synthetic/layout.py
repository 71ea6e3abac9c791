"""Procedural road layouts of the synthetic world, as shapely geometry in a global frame (metres).

A layout is one of: a single straight or curved road, a T-junction (3 arms) or a 4-way crossing.
Every road ("arm") is described by a reference polyline and lateral offsets ``d`` (positive = left
of the reference direction). Traffic drives on the right: lanes driving along the reference ("fwd",
away from the junction) lie at d < 0, lanes driving against it ("bwd", into the junction) at d > 0.

What a layout holds is exactly what gets painted and what the ground truth is made of:
``drivable`` (road surface; its edge is the road boundary / kerb), ``dividers`` (painted line
centres with their paint style), ``crossings`` (zebra crossing polygons and their stripes) and
``lanes`` (directed lane centrelines with their successors, connectors through junctions included).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import LineString, MultiPolygon, Polygon
from shapely.ops import unary_union

from ..dense_gt import resample_by_step
from . import exact

STEP = 0.5  # spacing of reference polylines [m]


@dataclass
class Divider:
    """A painted divider: ``line`` is its centre (the GT), ``style`` 'dashed' | 'solid' | 'double',
    ``color`` 'white' | 'yellow', ``width`` of one painted line [m], dash ``period``/``dash`` and the
    arc length ``phase`` where the first dash starts [m]; ``wear`` the fraction of paint missing
    (pieces dropped at random, drawn from ``wear_seed``; 0 = intact)."""

    line: LineString
    style: str
    color: str
    width: float = 0.15
    dash: float = 3.0
    period: float = 9.0
    phase: float = 0.0
    is_road_divider: bool = False
    wear: float = 0.0
    wear_seed: int = 0


@dataclass
class Crossing:
    """A zebra crossing: ``polygon`` (the GT) and the painted ``stripes`` inside it (paint
    ``color`` 'white' | 'yellow'; ``wear``: holes of missing paint, drawn from ``wear_seed``)."""

    polygon: Polygon
    stripes: list
    color: str = "white"
    wear: float = 0.0
    wear_seed: int = 0


@dataclass
class Lane:
    """A directed lane centreline (driving direction) with its lane-graph links."""

    id: str
    line: LineString
    width: float
    successors: list = field(default_factory=list)
    predecessors: list = field(default_factory=list)
    is_connector: bool = False

    @property
    def polygon(self) -> Polygon:
        return self.line.buffer(self.width / 2, cap_style="flat")


@dataclass
class Arm:
    """One road: reference polyline ``ref`` (M,2) at STEP spacing, unit left normals ``normal`` (M,2),
    ``n_fwd``/``n_bwd`` lanes of ``lane_width``, ``shoulder`` beyond the outer lanes."""

    ref: np.ndarray
    normal: np.ndarray
    n_fwd: int
    n_bwd: int
    lane_width: float
    shoulder: float

    @property
    def d_right(self) -> float:
        return -(self.n_fwd * self.lane_width + self.shoulder)

    @property
    def d_left(self) -> float:
        return self.n_bwd * self.lane_width + self.shoulder

    @property
    def length(self) -> float:
        return STEP * (len(self.ref) - 1)

    def lane_offset(self, fwd: bool, i: int) -> float:
        """Lateral offset of lane ``i`` (0 = next to the centre line) of the fwd / bwd direction."""
        return -(i + 0.5) * self.lane_width if fwd else (i + 0.5) * self.lane_width

    def offset_points(self, d, s0: float = 0.0, s1: float | None = None) -> np.ndarray:
        """Points (K,2) at lateral offset ``d`` (scalar or per-point array) for s in [s0, s1]."""
        i0, i1 = self.index_range(s0, s1)
        d = np.broadcast_to(np.asarray(d, dtype=np.float64), (i1 - i0,)) if np.ndim(d) == 0 else d
        return self.ref[i0:i1] + self.normal[i0:i1] * np.asarray(d)[:, None]

    def index_range(self, s0: float, s1: float | None):
        s1 = self.length if s1 is None else s1
        i0 = int(np.clip(round(s0 / STEP), 0, len(self.ref) - 1))
        i1 = int(np.clip(round(s1 / STEP), 0, len(self.ref) - 1)) + 1
        return i0, i1

    def strip(self, d0: float, d1: float, s0: float = 0.0, s1: float | None = None) -> Polygon:
        """Polygon between offsets d0 and d1 over s in [s0, s1]."""
        a = self.offset_points(d0, s0, s1)
        b = self.offset_points(d1, s0, s1)
        return Polygon(np.concatenate([a, b[::-1]]))


@dataclass
class Layout:
    """A synthetic road layout (global frame, metres)."""

    name: str
    kind: str  # 'road' | 'tjunction' | 'crossing'
    arms: list
    drivable: MultiPolygon
    dividers: list
    crossings: list
    lanes: dict
    center: np.ndarray
    style: dict
    buildings: list = field(default_factory=list)


def _reference(origin, heading, length, rng, curvy: bool) -> tuple:
    """Reference polyline (M,2) and left normals (M,2): straight start, then a gentle curve."""
    n = int(round(length / STEP)) + 1
    s = np.arange(n) * STEP
    kappa = np.zeros(n)
    if curvy:
        s_start = rng.uniform(10.0, 60.0)
        s_len = rng.uniform(30.0, 90.0)
        k = rng.choice([-1.0, 1.0]) * rng.uniform(1 / 150.0, 1 / 50.0)
        k = np.sign(k) * min(abs(k), np.deg2rad(55.0) / s_len)  # at most ~55 deg of turn
        kappa[(s >= s_start) & (s < s_start + s_len)] = k
    theta = heading + np.concatenate([[0.0], np.cumsum(kappa[:-1] * STEP)])
    t = np.stack([exact.cos(theta), exact.sin(theta)], axis=1)
    pts = np.asarray(origin, dtype=np.float64) + np.concatenate(
        [[[0.0, 0.0]], np.cumsum(t[:-1] * STEP, axis=0)]
    )
    normal = np.stack([-t[:, 1], t[:, 0]], axis=1)
    return pts, normal


def _bezier(p0, t0, p3, t3, n: int = 200) -> np.ndarray:
    """Cubic Bezier from p0 (heading t0) to p3 (heading t3), resampled every STEP metres."""
    chord = np.linalg.norm(p3 - p0)
    L = 0.42 * chord
    c1, c2 = p0 + t0 * L, p3 - t3 * L
    u = np.linspace(0.0, 1.0, n)[:, None]
    v = 1 - u
    pts = exact.cube(v) * p0 + 3 * (v * v) * u * c1 + 3 * v * (u * u) * c2 + exact.cube(u) * p3
    return resample_by_step(pts, STEP)


_GROUND_COLORS = [
    np.array(c, dtype=np.float64)
    for c in (
        (40, 120, 60),
        (30, 95, 50),
        (60, 140, 90),  # grass (BGR)
        (50, 95, 140),
        (70, 120, 160),
        (40, 75, 110),  # dirt / sand
    )
]


def _style(rng) -> dict:
    """Paint and texture parameters of one layout."""
    return {
        "asphalt": rng.uniform(50, 100) * np.array([1.0, 1.0, 1.0]) + rng.uniform(-6, 6, 3),
        "kerb": rng.uniform(170, 215) * np.array([1.0, 1.0, 1.0]) + rng.uniform(-8, 8, 3),
        "sidewalk": rng.uniform(120, 175) * np.array([1.0, 1.0, 1.0]) + rng.uniform(-10, 10, 3),
        "ground": _GROUND_COLORS[rng.integers(len(_GROUND_COLORS))] + rng.uniform(-15, 15, 3),
        "white": rng.uniform(200, 245) * np.array([1.0, 1.0, 1.0]),
        "yellow": np.array([30, 175, 220]) + rng.uniform(-20, 20, 3),
        "kerb_width": rng.uniform(0.25, 0.45),
        "sidewalk_width": 0.0 if rng.random() < 0.25 else rng.uniform(2.0, 4.5),
        "texture_gain": rng.uniform(0.06, 0.22),
        "sky_top": np.array([200, 140, 80]) + rng.uniform(-40, 40, 3),
        "sky_bottom": np.array([230, 210, 190]) + rng.uniform(-30, 20, 3),
        "light": rng.uniform(0.75, 1.2),
        "sun": rng.uniform(-np.pi, np.pi),
        "fog": rng.uniform(60.0, 220.0),
    }


def _arm_markings(arm: Arm, s0: float, s1: float, rng, style: dict, center_style: tuple) -> list:
    """Dividers of one arm between s0 and s1 (the centre divider and the lane dividers)."""
    out = []
    cstyle, ccolor = center_style
    w_center = rng.uniform(0.12, 0.2)
    dash, period = style["dash"], style["period"]
    out.append(
        Divider(
            LineString(arm.offset_points(0.0, s0, s1)),
            cstyle,
            ccolor,
            w_center,
            dash,
            period,
            phase=rng.uniform(0.0, period),
            is_road_divider=True,
        )
    )
    for fwd, n in ((True, arm.n_fwd), (False, arm.n_bwd)):
        for k in range(1, n):
            d = -k * arm.lane_width if fwd else k * arm.lane_width
            out.append(
                Divider(
                    LineString(arm.offset_points(d, s0, s1)),
                    "dashed",
                    "white",
                    rng.uniform(0.12, 0.18),
                    dash,
                    period,
                    phase=rng.uniform(0.0, period),
                )
            )
    return out


def _crossing(arm: Arm, s0: float, depth: float, rng) -> Crossing:
    """A zebra crossing across the whole arm for s in [s0, s0+depth]."""
    d0, d1 = arm.d_right, arm.d_left
    poly = arm.strip(d0, d1, s0, s0 + depth)
    stripe_w = rng.uniform(0.4, 0.6)
    gap = rng.uniform(0.4, 0.8)
    stripes = []
    d = d0 + 0.3
    while d + stripe_w <= d1 - 0.3 + 1e-6:
        stripes.append(arm.strip(d, d + stripe_w, s0, s0 + depth))
        d += stripe_w + gap
    return Crossing(poly, stripes)


def _center_style(rng, n_fwd: int, n_bwd: int) -> tuple:
    r = rng.random()
    if r < 0.3:
        return ("double", "yellow")
    if r < 0.6:
        return ("solid", "yellow")
    if r < 0.8 or (n_fwd > 1 and n_bwd > 1):
        return ("solid", "white")
    return ("dashed", "white")


def generate_layout(
    rng: np.random.Generator, name: str, kind: str | None = None, min_arm_length: float = 120.0
) -> Layout:
    """A random layout. ``kind`` 'road' | 'tjunction' | 'crossing' (random when None);
    arms are at least ``min_arm_length`` metres long."""
    if kind is None:
        kind = str(rng.choice(["road", "tjunction", "crossing"], p=[0.3, 0.3, 0.4]))
    style = _style(rng)
    style["dash"] = rng.uniform(2.0, 4.0)
    style["period"] = style["dash"] + rng.uniform(3.0, 8.0)
    lane_width = rng.uniform(3.0, 3.8)
    center = rng.uniform(-500, 500, 2)
    base_heading = rng.uniform(-np.pi, np.pi)

    if kind == "road":
        n_arms = 1
        headings = [base_heading]
    elif kind == "tjunction":
        n_arms = 3
        j = rng.uniform(-0.2, 0.2, 3)
        headings = [base_heading + j[0], base_heading + np.pi / 2 + j[1], base_heading + np.pi + j[2] * 0.5]
    elif kind == "crossing":
        n_arms = 4
        j = rng.uniform(-0.22, 0.22, 4)
        headings = [base_heading + k * np.pi / 2 + j[k] for k in range(4)]
    else:
        raise ValueError(f"unknown layout kind {kind!r} (expected 'road', 'tjunction' or 'crossing')")

    lanes_fwd = [int(rng.choice([1, 2, 3], p=[0.45, 0.4, 0.15])) for _ in range(n_arms)]
    if kind != "road" and rng.random() < 0.7:  # symmetric roads are the common case
        lanes_bwd = list(lanes_fwd)
    else:
        lanes_bwd = [int(rng.choice([1, 2, 3], p=[0.45, 0.4, 0.15])) for _ in range(n_arms)]
    shoulder = rng.uniform(0.2, 1.2)
    half_width = max(max(lanes_fwd), max(lanes_bwd)) * lane_width + shoulder
    corner = rng.uniform(3.0, 7.0)

    arms, dividers, crossings, lanes = [], [], [], {}
    if kind == "road":
        length = 2 * min_arm_length
        start = center - length / 2 * np.array([exact.cos(base_heading), exact.sin(base_heading)])
        ref, normal = _reference(start, base_heading, length, rng, curvy=rng.random() < 0.6)
        arm = Arm(ref, normal, lanes_fwd[0], lanes_bwd[0], lane_width, shoulder)
        arms.append(arm)
        dividers += _arm_markings(arm, 0.0, arm.length, rng, style, _center_style(rng, arm.n_fwd, arm.n_bwd))
        if rng.random() < 0.4:
            s0 = arm.length / 2 + rng.uniform(-40, 40)
            crossings.append(_crossing(arm, s0, rng.uniform(3.0, 5.0), rng))
        for fwd, n in ((True, arm.n_fwd), (False, arm.n_bwd)):
            for i in range(n):
                pts = arm.offset_points(arm.lane_offset(fwd, i))
                lane_id = f"a0{'f' if fwd else 'b'}{i}"
                lanes[lane_id] = Lane(lane_id, LineString(pts if fwd else pts[::-1]), lane_width)
        drivable = unary_union([arm.strip(arm.d_right, arm.d_left)])
    else:
        h = np.sort(np.mod(headings, 2 * np.pi))
        min_gap = float(np.min(np.diff(np.append(h, h[0] + 2 * np.pi))))
        r_j = half_width / exact.tan(min_gap / 2) + corner + 1.0
        center_style = _center_style(rng, max(lanes_fwd), max(lanes_bwd))
        hull_pts = []
        for a, h in enumerate(headings):
            origin = center + r_j * np.array([exact.cos(h), exact.sin(h)])
            ref, normal = _reference(origin, h, min_arm_length, rng, curvy=rng.random() < 0.35)
            arm = Arm(ref, normal, lanes_fwd[a], lanes_bwd[a], lane_width, shoulder)
            arms.append(arm)
            hull_pts += [
                arm.offset_points(arm.d_right, 0.0, 0.0)[0],
                arm.offset_points(arm.d_left, 0.0, 0.0)[0],
            ]
            s_mark = 1.0
            if rng.random() < 0.8:
                depth = rng.uniform(3.0, 5.0)
                s_c = rng.uniform(0.5, 2.0)
                crossings.append(_crossing(arm, s_c, depth, rng))
                s_mark = s_c + depth + rng.uniform(1.0, 3.0)
            dividers += _arm_markings(arm, s_mark, arm.length, rng, style, center_style)
            for fwd, n in ((True, arm.n_fwd), (False, arm.n_bwd)):
                for i in range(n):
                    pts = arm.offset_points(arm.lane_offset(fwd, i))
                    lane_id = f"a{a}{'f' if fwd else 'b'}{i}"
                    lanes[lane_id] = Lane(lane_id, LineString(pts if fwd else pts[::-1]), lane_width)
        _connect(arms, lanes, lane_width)
        hull = Polygon(np.array(hull_pts)).convex_hull
        road = unary_union([hull] + [arm.strip(arm.d_right, arm.d_left) for arm in arms])
        road = road.buffer(corner, join_style="round").buffer(-corner, join_style="round")
        connectors = [lane.polygon for lane in lanes.values() if lane.is_connector]
        drivable = unary_union([road] + connectors)
    if isinstance(drivable, Polygon):
        drivable = MultiPolygon([drivable])
    layout = Layout(name, kind, arms, drivable, dividers, crossings, lanes, center, style)
    if rng.random() < 0.65:
        layout.buildings = _buildings(layout, rng)
    return layout


@dataclass
class Building:
    """A building block: ground footprint ``corners`` (4,2) (global), ``height`` [m], BGR ``color``."""

    corners: np.ndarray
    height: float
    color: tuple


def _buildings(layout: Layout, rng) -> list:
    """Blocks along both sides of every arm, set back from the sidewalk, never on a road."""
    st = layout.style
    keep_out = layout.drivable.buffer(st["kerb_width"] + st["sidewalk_width"] + 1.0)
    setback = rng.uniform(1.0, 8.0)
    base = rng.uniform(70, 200, 3)
    out, placed = [], []
    for arm in layout.arms:
        for side in (-1, 1):
            edge = (arm.d_left if side > 0 else arm.d_right) + side * (
                st["kerb_width"] + st["sidewalk_width"]
            )
            s = rng.uniform(0.0, 15.0)
            while s < arm.length - 5.0:
                length = rng.uniform(10.0, 30.0)
                depth = rng.uniform(8.0, 16.0)
                d0 = edge + side * (setback + rng.uniform(0.0, 2.0))
                d1 = d0 + side * depth
                s1 = min(s + length, arm.length)
                corners = np.array(
                    [arm.offset_points(d, ss, ss)[0] for d, ss in ((d0, s), (d0, s1), (d1, s1), (d1, s))]
                )
                foot = Polygon(corners)
                if (
                    foot.is_valid
                    and not foot.intersects(keep_out)
                    and not any(foot.intersects(p) for p in placed)
                ):
                    color = tuple(float(c) for c in np.clip(base + rng.uniform(-50, 50, 3), 30, 235))
                    out.append(Building(corners, float(rng.uniform(4.0, 18.0)), color))
                    placed.append(foot)
                s = s1 + rng.uniform(2.0, 25.0)
    return out


def _connect(arms: list, lanes: dict, lane_width: float) -> None:
    """Lane connectors through the junction (right-hand traffic): straight lane i -> lane i,
    left turns from the innermost lane, right turns from the outermost lane."""
    for a, arm_a in enumerate(arms):
        p_in = {i: arm_a.offset_points(arm_a.lane_offset(False, i), 0.0, 0.0)[0] for i in range(arm_a.n_bwd)}
        t_in = -np.array([arm_a.normal[0, 1], -arm_a.normal[0, 0]])  # into the junction
        for b, arm_b in enumerate(arms):
            if a == b:
                continue
            t_out = np.array([arm_b.normal[0, 1], -arm_b.normal[0, 0]])
            turn = np.degrees(exact.arctan2(t_in[0] * t_out[1] - t_in[1] * t_out[0], exact.dot2(t_in, t_out)))
            if abs(turn) < 40:
                pairs = [(i, i) for i in range(min(arm_a.n_bwd, arm_b.n_fwd))]
            elif turn > 0:
                pairs = [(0, 0)]
            else:
                pairs = [(arm_a.n_bwd - 1, arm_b.n_fwd - 1)]
            for i, j in pairs:
                p_out = arm_b.offset_points(arm_b.lane_offset(True, j), 0.0, 0.0)[0]
                pts = _bezier(p_in[i], t_in, p_out, t_out)
                cid = f"c{a}b{i}-{b}f{j}"
                src, dst = f"a{a}b{i}", f"a{b}f{j}"
                lanes[cid] = Lane(
                    cid, LineString(pts), lane_width, successors=[dst], predecessors=[src], is_connector=True
                )
                lanes[src].successors.append(cid)
                lanes[dst].predecessors.append(cid)
