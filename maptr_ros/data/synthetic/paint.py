"""The paint of the synthetic world's road surface, as geometry: what the layout's dividers,
crossings and edge lines paint (polygons in the global frame, metres), the rings the renderer fills
(``rings``) and the colour marking paint is drawn with (``paint_color``).

The renderer paints these (its layers), the appearance randomisation draws its asphalt patches as
``rings`` and fades paint through ``paint_color``; the layout's dividers and crossings are the
input (their centres and polygons are the ground truth). Imports only the layout's types.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import substring, unary_union

from .layout import Crossing, Divider


def rings(geom) -> list:
    """All rings (exteriors and holes) of a polygonal geometry as (K,2) float arrays."""
    polys = [geom] if isinstance(geom, Polygon) else list(getattr(geom, "geoms", []))
    out = []
    for p in polys:
        if isinstance(p, Polygon) and not p.is_empty:
            out.append(np.asarray(p.exterior.coords)[:, :2])
            out += [np.asarray(r.coords)[:, :2] for r in p.interiors]
    return out


def _dash_polygons(line: np.ndarray, width: float, dash: float, period: float, phase: float) -> list:
    """Painted dashes (list of Polygon) of a polyline (K,2)."""
    ls = LineString(line)
    out = []
    s = phase
    while s < ls.length:
        seg = _substring(ls, s, min(s + dash, ls.length))
        if seg is not None:
            out.append(seg.buffer(width / 2, cap_style="flat"))
        s += period
    return out


def _substring(ls: LineString, a: float, b: float):
    if b - a < 1e-3:
        return None
    seg = substring(ls, a, b)
    return seg if isinstance(seg, LineString) and seg.length > 1e-3 else None


def _worn_intervals(intervals: list, wear: float, rng) -> list:
    """Painted arc-length intervals [(a, b)] with pieces of 0.3-2.5 m dropped with probability
    ``wear``; consecutive kept pieces stay one interval."""
    out = []
    for a, b in intervals:
        s, run = a, None
        while s < b:
            e = min(s + rng.uniform(0.3, 2.5), b)
            if rng.random() >= wear:
                run = (run[0], e) if run is not None else (s, e)
            elif run is not None:
                out.append(run)
                run = None
            s = e
        if run is not None:
            out.append(run)
    return out


def _worn_paint(div: Divider) -> list:
    """Polygons (list) of the paint of a worn divider (``div.wear`` > 0)."""
    rng = np.random.default_rng(div.wear_seed)
    if div.style == "double":
        gap = 0.5 * div.width + 0.06
        lines = [div.line.offset_curve(side * gap) for side in (-1, 1)]
    else:
        lines = [div.line]
    out = []
    for ls in lines:
        if not isinstance(ls, LineString) or ls.length < 1e-3:
            continue
        pts = np.asarray(ls.coords)[:, :2]
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        if div.style == "dashed":
            intervals = [(s, min(s + div.dash, cum[-1])) for s in np.arange(div.phase, cum[-1], div.period)]
        else:
            intervals = [(0.0, cum[-1])]
        for a, b in _worn_intervals(intervals, div.wear, rng):
            if b - a > 1e-3:
                out.append(LineString(_cut(pts, cum, a, b)).buffer(div.width / 2, cap_style="flat"))
    return out


def _cut(pts: np.ndarray, cum: np.ndarray, a: float, b: float) -> np.ndarray:
    """The piece (K,2) of the polyline ``pts`` (N,2) with arc lengths ``cum`` (N,) for s in [a, b]."""
    ends = np.stack([np.interp([a, b], cum, pts[:, 0]), np.interp([a, b], cum, pts[:, 1])], axis=1)
    inner = pts[np.searchsorted(cum, a, side="right") : np.searchsorted(cum, b, side="left")]
    return np.concatenate([ends[:1], inner, ends[1:]])


def crossing_paint(c: Crossing) -> list:
    """Polygons (list) of the paint of a zebra crossing: its stripes, with holes when worn."""
    if c.wear <= 0:
        return c.stripes
    rng = np.random.default_rng(c.wear_seed)
    out = []
    for stripe in c.stripes:
        x0, y0, x1, y1 = stripe.bounds
        n = rng.poisson(c.wear * stripe.area * 4.0)
        holes = [
            Point(rng.uniform(x0, x1), rng.uniform(y0, y1)).buffer(rng.uniform(0.08, 0.35), 8)
            for _ in range(n)
        ]
        out.append(stripe.difference(unary_union(holes)) if holes else stripe)
    return out


def divider_paint(div: Divider) -> list:
    """Polygons (list) of the paint of one divider."""
    if div.wear > 0:
        return _worn_paint(div)
    pts = np.asarray(div.line.coords)
    if div.style == "dashed":
        return _dash_polygons(pts, div.width, div.dash, div.period, div.phase)
    if div.style == "double":
        gap = 0.5 * div.width + 0.06
        return [div.line.offset_curve(side * gap).buffer(div.width / 2, cap_style="flat") for side in (-1, 1)]
    return [div.line.buffer(div.width / 2, cap_style="flat")]


def edge_line_paint(drivable, inset: float, width: float) -> list:
    """Polygons (list) of a painted edge line ``width`` wide, its centre ``inset`` inside the edge of
    ``drivable``."""
    outer = drivable.buffer(-(inset - width / 2), join_style="round")
    inner = drivable.buffer(-(inset + width / 2), join_style="round")
    line = outer.difference(inner)
    return [] if line.is_empty else [line]


def paint_color(style: dict, key: str) -> np.ndarray:
    """The BGR colour marking paint ``key`` ('white' | 'yellow') is drawn with: the palette colour,
    faded towards the asphalt by ``paint_contrast`` (absent: unchanged)."""
    c = style.get("paint_contrast")
    if c is None:
        return style[key]
    return style["asphalt"] + float(c) * (np.asarray(style[key]) - style["asphalt"])
