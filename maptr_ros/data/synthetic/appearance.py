"""Randomised appearance of the synthetic world: one re-paint of a layout per scene.

A layout's geometry (divider centre lines, crossing polygons, drivable area, lanes, buildings'
footprints) is the ground truth and never changes here; only how it looks does. An
:class:`Appearance` holds every knob of one scene:

- asphalt grey level and tint (neutral, brownish, bluish), texture gain (sometimes nearly flat
  colours), darker / lighter repair patches on the road;
- marking palette (white 170-255, slightly dirty; yellow), paint contrast (faded paint), line
  styles of the centre line (solid / double / dashed, white / yellow) and of the lane dividers
  (dashed with a random dash and period, solid, double), line widths, wear (paint partly missing);
- the road edge (the GT road boundary is the drivable polygon's edge, and the image always shows a
  cue exactly there): ``kerb`` (a bright kerb band, the fixed world's only edge), ``none`` (the
  asphalt ends at a grass / dirt / gravel shoulder), ``line`` (a painted edge line 0.2-0.6 m inside
  the edge, then the shoulder) or ``wall`` (a low concrete barrier standing on the edge); a
  sidewalk beyond the edge or not;
- lighting: exposure, sun azimuth and height (box shading), shadow strength and offset; sky
  (clear, overcast, dusk) and haze distance;
- buildings and parked vehicles present or not; zebra stripe colour and wear.

Two families (``FAMILIES``): ``train`` and ``holdout``. The holdout is a look the train family never
samples, kept as its own validation split: markings in a *cream* palette (warm off-white paint,
red minus blue 30-55 in 0-255 units, for the centre lines too; train white paint is nearly
neutral, red - blue <= 16, and train yellow is saturated, red - blue > 120, still > 70 when faded)
on a road edged by a painted edge line with a paved-looking *grey gravel* shoulder (a neutral
grey, channel spread <= 8; every train shoulder is grass, dirt or warm beige gravel, channel spread
> 30). Both are defined only here: :func:`is_cream` and :func:`is_grey_gravel` with the constants
above them; the holdout family draws every other knob like the train family.

``apply_appearance(layout, rng, family)`` draws an appearance and paints it into ``layout.style``
(the keys the renderer reads with ``.get``, so a layout that never saw it renders as before) and
into the dividers' and crossings' paint attributes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from shapely.affinity import rotate
from shapely.geometry import box

from .layout import Layout
from .paint import paint_color, rings

FAMILIES = ("train", "holdout")
EDGES = ("kerb", "none", "line", "wall")
SKIES = ("clear", "overcast", "dusk")

# ---- the style holdout (the one place it is defined) --------------------------------------------
CREAM_RED_MINUS_BLUE = (25.0, 70.0)  # BGR paint with R - B in this range (and B < G < R) is cream
GREY_GRAVEL_MAX_SPREAD = 18.0  # a shoulder whose BGR channels spread at most this ...
GREY_GRAVEL_MEAN = (90.0, 170.0)  # ... with a mean in this range is the holdout's grey gravel
HOLDOUT_EDGE = "line"
HOLDOUT_SHOULDER = "grey_gravel"


def is_cream(bgr) -> bool:
    """Whether a BGR paint colour is in the holdout's cream palette."""
    b, g, r = (float(c) for c in bgr)
    lo, hi = CREAM_RED_MINUS_BLUE
    return lo <= r - b <= hi and b < g < r


def is_grey_gravel(bgr) -> bool:
    """Whether a BGR shoulder colour is the holdout's neutral grey gravel."""
    c = np.asarray(bgr, dtype=np.float64)
    spread, mean = float(c.max() - c.min()), float(c.mean())
    return spread <= GREY_GRAVEL_MAX_SPREAD and GREY_GRAVEL_MEAN[0] <= mean <= GREY_GRAVEL_MEAN[1]


def is_holdout_style(style: dict) -> bool:
    """Whether a painted ``layout.style`` shows any part of the holdout look (cream paint, or a
    curbless edge onto grey gravel)."""
    cream = any(is_cream(paint_color(style, k)) for k in ("white", "yellow"))
    gravel = style.get("edge", "kerb") in ("none", "line") and is_grey_gravel(style["shoulder"])
    return bool(cream or gravel)


# ---- one scene's appearance ---------------------------------------------------------------------
@dataclass
class Appearance:
    """Every appearance knob of one scene (BGR colours as (3,) float arrays, lengths in metres)."""

    family: str
    # asphalt
    asphalt: np.ndarray
    texture_gain: float
    patches: int  # repair patches per road arm (0: none)
    # markings
    palette: str  # 'train' | 'cream'
    white: np.ndarray
    yellow: np.ndarray
    paint_contrast: float  # 1 = full contrast, lower = faded towards the asphalt
    center_style: str  # 'solid' | 'double' | 'dashed'
    center_color: str  # 'white' | 'yellow'
    lane_style: str  # 'dashed' | 'solid' | 'double'
    lane_color: str
    dash: float  # dash length of dashed lines [m]
    period: float  # dash period [m]
    line_width: float  # width of one painted line (each divider within +-10 %) [m]
    wear: float  # at most this fraction of a line's paint is missing (0: none)
    crossing_color: str  # zebra stripe paint: 'white' | 'yellow'
    crossing_wear: float  # missing paint in the stripes (holes), 0: none
    # road edge
    edge: str  # one of EDGES
    kerb: np.ndarray
    shoulder_kind: str  # 'grass' | 'dirt' | 'gravel' | 'grey_gravel'
    shoulder: np.ndarray
    shoulder_width: float  # band of the shoulder material at the edge (edges 'none' and 'line') [m]
    ground: np.ndarray  # everything beyond (grass or dirt)
    edge_line_color: str
    edge_line_width: float
    edge_line_inset: float  # centre of the edge line inside the drivable edge
    wall: np.ndarray
    wall_width: float
    wall_height: float
    sidewalk: bool
    sidewalk_color: np.ndarray
    # light and sky
    light: float
    sun: float  # azimuth in the ego frame [rad]
    sun_z: float  # height of the (unnormalised) sun direction
    shadow: float  # shadow brightness as a fraction of the asphalt
    shadow_offset: float  # shadows shifted away from the sun [m]
    ambient: float  # box shading: ambient + (1 - ambient) |n . sun|
    sky: str  # the preset ('clear' | 'overcast' | 'dusk') the sky, light and shadows were drawn from
    sky_top: np.ndarray
    sky_bottom: np.ndarray
    fog: float
    # scene content
    buildings: bool
    vehicles: bool
    seed: int = 0  # per-divider draws (phase, width, wear pattern) and patch placement

    def replace(self, **changes) -> Appearance:
        """A copy with some knobs changed (tests force one knob at a time)."""
        return dataclasses.replace(self, **changes)


def _neutral(rng, lo: float, hi: float, jitter: float) -> np.ndarray:
    return rng.uniform(lo, hi) * np.ones(3) + rng.uniform(-jitter, jitter, 3)


def _asphalt(rng) -> np.ndarray:
    grey = rng.uniform(40.0, 130.0)
    tint = rng.choice(3, p=[0.5, 0.3, 0.2])
    t = rng.uniform(2.0, 10.0)
    delta = ([0.0, 0.0, 0.0], [-t, -0.2 * t, 0.6 * t], [t, 0.2 * t, -0.5 * t])[tint]
    return grey + np.asarray(delta) + rng.uniform(-3.0, 3.0, 3)


def _train_white(rng) -> np.ndarray:
    lum = rng.uniform(170.0, 255.0)
    dirt = rng.uniform(0.0, 10.0)  # slightly brownish dirty paint
    return np.clip(lum + np.array([-dirt, -0.4 * dirt, 0.0]) + rng.uniform(-3.0, 3.0, 3), 0, 255)


def _train_yellow(rng) -> np.ndarray:
    return np.array([rng.uniform(10.0, 70.0), rng.uniform(140.0, 205.0), rng.uniform(195.0, 250.0)])


def _cream(rng) -> np.ndarray:
    r = rng.uniform(215.0, 245.0)
    return np.array([r - rng.uniform(30.0, 55.0), r - rng.uniform(8.0, 22.0), r])


_GRASS = (np.array([40.0, 120.0, 60.0]), np.array([30.0, 95.0, 50.0]), np.array([60.0, 140.0, 90.0]))
_DIRT = (np.array([50.0, 95.0, 140.0]), np.array([70.0, 120.0, 160.0]), np.array([40.0, 75.0, 110.0]))


def _material(rng, kind: str) -> np.ndarray:
    """BGR colour of a shoulder / ground material."""
    if kind == "grass":
        return _GRASS[rng.integers(3)] + rng.uniform(-15.0, 15.0, 3)
    if kind == "dirt":
        return _DIRT[rng.integers(3)] + rng.uniform(-15.0, 15.0, 3)
    if kind == "gravel":  # warm beige / brownish gravel
        return np.array([115.0, 135.0, 160.0]) + rng.uniform(-20.0, 20.0) + rng.uniform(-6.0, 6.0, 3)
    if kind == "grey_gravel":  # holdout: neutral, paved-looking grey
        return _neutral(rng, 105.0, 150.0, 4.0)
    raise ValueError(f"unknown shoulder material {kind!r}")


EDGE_CONTRAST = 40.0  # least BGR distance of a shoulder or wall colour from the asphalt


def _apart(color: np.ndarray, asphalt: np.ndarray) -> np.ndarray:
    """``color`` made brighter (darker when it cannot be) by the least amount that puts it at
    EDGE_CONTRAST (BGR distance) from ``asphalt``, so that a curbless edge is always visible; its
    hue and chroma (the channel differences) are kept."""
    d = np.asarray(color, np.float64) - asphalt
    if float(np.linalg.norm(d)) >= EDGE_CONTRAST:
        return np.asarray(color, np.float64)
    # |d + t (1,1,1)| = EDGE_CONTRAST: 3 t^2 + 2 t sum(d) + |d|^2 - EDGE_CONTRAST^2 = 0
    sd = float(d.sum())
    root = np.sqrt(sd**2 - 3.0 * (float(d @ d) - EDGE_CONTRAST**2))
    t = (-sd + root) / 3.0
    if float(np.mean(color)) + t > 240.0:
        t = (-sd - root) / 3.0
    return np.asarray(color, np.float64) + t


def _sky(rng, kind: str) -> tuple:
    if kind == "clear":
        return np.array([200.0, 140.0, 80.0]) + rng.uniform(-40, 40, 3), np.array(
            [230.0, 210.0, 190.0]
        ) + rng.uniform(-30, 20, 3)
    if kind == "overcast":
        top = _neutral(rng, 150.0, 200.0, 6.0)
        return top, np.clip(top + rng.uniform(10.0, 35.0), 0, 255)
    return np.array([120.0, 70.0, 70.0]) + rng.uniform(-25, 25, 3), np.array(
        [110.0, 160.0, 235.0]
    ) + rng.uniform(-25, 20, 3)  # dusk: dark blue-purple top, orange horizon


def _center_line(rng) -> tuple:
    r = rng.random()
    for p, style, color in (
        (0.25, "double", "yellow"),
        (0.45, "solid", "yellow"),
        (0.55, "dashed", "yellow"),
        (0.75, "solid", "white"),
        (0.92, "dashed", "white"),
    ):
        if r < p:
            return style, color
    return "double", "white"


def sample_appearance(rng: np.random.Generator, family: str) -> Appearance:
    """One scene's appearance of ``family`` ('train' | 'holdout')."""
    if family not in FAMILIES:
        raise ValueError(f"unknown appearance family {family!r} (expected one of {FAMILIES})")
    holdout = family == "holdout"
    asphalt = _asphalt(rng)
    if holdout:
        palette, white = "cream", _cream(rng)
        yellow = white * rng.uniform(0.92, 0.98)  # centre lines are cream as well
        edge, shoulder_kind = HOLDOUT_EDGE, HOLDOUT_SHOULDER
    else:
        palette, white, yellow = "train", _train_white(rng), _train_yellow(rng)
        edge = str(rng.choice(EDGES, p=[0.35, 0.2, 0.3, 0.15]))
        shoulder_kind = str(rng.choice(["grass", "dirt", "gravel"], p=[0.5, 0.25, 0.25]))
    center_style, center_color = _center_line(rng)
    lane_style = str(rng.choice(["dashed", "solid", "double"], p=[0.75, 0.17, 0.08]))
    dash = rng.uniform(1.0, 4.5)
    sky = str(rng.choice(SKIES, p=[0.5, 0.3, 0.2]))
    sky_top, sky_bottom = _sky(rng, sky)
    light = rng.uniform(0.65, 1.3) * {"clear": 1.0, "overcast": 0.9, "dusk": 0.75}[sky]
    shadow = rng.uniform(0.25, 0.6) if sky == "clear" else rng.uniform(0.55, 0.9)
    sidewalk_p = {"kerb": 0.7, "wall": 0.3}.get(edge, 0.2)
    return Appearance(
        family=family,
        asphalt=asphalt,
        texture_gain=float(rng.uniform(0.0, 0.03) if rng.random() < 0.15 else rng.uniform(0.04, 0.28)),
        patches=int(rng.integers(1, 6)) if rng.random() < 0.4 else 0,
        palette=palette,
        white=white,
        yellow=yellow,
        paint_contrast=1.0 if rng.random() < 0.6 else float(rng.uniform(0.7, 0.95)),
        center_style=center_style,
        center_color=center_color,
        lane_style=lane_style,
        lane_color="yellow" if rng.random() < 0.05 else "white",
        dash=float(dash),
        period=float(dash + rng.uniform(1.5, 12.0)),
        line_width=float(rng.uniform(0.10, 0.25)),
        wear=0.0 if rng.random() < 0.6 else float(rng.uniform(0.1, 0.5)),
        crossing_color="yellow" if (not holdout and rng.random() < 0.1) else "white",
        crossing_wear=0.0 if rng.random() < 0.7 else float(rng.uniform(0.1, 0.4)),
        edge=edge,
        kerb=_neutral(rng, 160.0, 220.0, 8.0),
        shoulder_kind=shoulder_kind,
        shoulder=_apart(_material(rng, shoulder_kind), asphalt),
        shoulder_width=float(rng.uniform(0.3, 3.0)),
        ground=_material(rng, str(rng.choice(["grass", "dirt"], p=[0.7, 0.3]))),
        edge_line_color="yellow" if (not holdout and rng.random() < 0.25) else "white",
        edge_line_width=float(rng.uniform(0.10, 0.25)),
        edge_line_inset=float(rng.uniform(0.2, 0.6)),
        wall=_apart(_neutral(rng, 110.0, 200.0, 6.0), asphalt),
        wall_width=float(rng.uniform(0.3, 0.6)),
        wall_height=float(rng.uniform(0.5, 1.1)),
        sidewalk=bool(rng.random() < sidewalk_p),
        sidewalk_color=_neutral(rng, 115.0, 180.0, 10.0),
        light=float(light),
        sun=float(rng.uniform(-np.pi, np.pi)),
        sun_z=float(rng.uniform(0.25, 1.2)),
        shadow=float(shadow),
        shadow_offset=float(rng.uniform(0.0, 2.0)) if sky == "clear" else 0.0,
        ambient=float(rng.uniform(0.4, 0.75)),
        sky=sky,
        sky_top=np.clip(sky_top, 0, 255),
        sky_bottom=np.clip(sky_bottom, 0, 255),
        fog=float(rng.uniform(40.0, 300.0)),
        buildings=bool(rng.random() < 0.7),
        vehicles=bool(rng.random() < 0.8),
        seed=int(rng.integers(2**31)),
    )


def _patches(layout: Layout, app: Appearance, rng) -> list:
    """Asphalt repair patches: list of (BGR colour, rings) inside the drivable area."""
    out = []
    for arm in layout.arms:
        for _ in range(app.patches):
            s = rng.uniform(0.0, arm.length)
            d = rng.uniform(arm.d_right, arm.d_left)
            p = arm.offset_points(d, s, s)[0]
            t = (
                arm.offset_points(0.0, s, s)[0]
                - arm.offset_points(0.0, max(s - 1.0, 0.0), max(s - 1.0, 0.0))[0]
            )
            angle = np.degrees(np.arctan2(t[1], t[0])) if np.linalg.norm(t) > 0 else 0.0
            half_l, half_w = rng.uniform(1.0, 5.0), rng.uniform(0.5, 2.0)
            rect = rotate(
                box(p[0] - half_l, p[1] - half_w, p[0] + half_l, p[1] + half_w), angle, origin=(p[0], p[1])
            )
            patch = rect.intersection(layout.drivable)
            if patch.is_empty:
                continue
            color = app.asphalt + rng.choice([-1.0, 1.0]) * rng.uniform(8.0, 22.0) + rng.uniform(-3, 3, 3)
            out.append((np.clip(color, 0, 255), rings(patch)))
    return out


def apply(layout: Layout, app: Appearance) -> None:
    """Paints ``app`` into ``layout`` in place: ``layout.style`` and the dividers' / crossings' paint
    attributes; the geometry (lines, polygons, drivable area, lanes, buildings) is left alone."""
    rng = np.random.default_rng(app.seed)
    st = layout.style
    st.update(
        asphalt=np.asarray(app.asphalt, dtype=np.float64),
        texture_gain=app.texture_gain,
        white=np.asarray(app.white, dtype=np.float64),
        yellow=np.asarray(app.yellow, dtype=np.float64),
        paint_contrast=app.paint_contrast,
        kerb=np.asarray(app.kerb, dtype=np.float64),
        ground=np.asarray(app.ground, dtype=np.float64),
        sidewalk=np.asarray(app.sidewalk_color, dtype=np.float64),
        light=app.light,
        sun=app.sun,
        sun_z=app.sun_z,
        shadow=app.shadow,
        shadow_offset=app.shadow_offset,
        ambient=app.ambient,
        sky_top=np.asarray(app.sky_top, dtype=np.float64),
        sky_bottom=np.asarray(app.sky_bottom, dtype=np.float64),
        fog=app.fog,
        dash=app.dash,
        period=app.period,
        edge=app.edge,
        shoulder=np.asarray(app.shoulder, dtype=np.float64),
        shoulder_width=app.shoulder_width,
        edge_line_color=app.edge_line_color,
        edge_line_width=app.edge_line_width,
        edge_line_inset=min(app.edge_line_inset, max(0.2, min(a.shoulder for a in layout.arms) + 0.1)),
        wall=np.asarray(app.wall, dtype=np.float64),
        wall_width=app.wall_width,
        wall_height=app.wall_height,
        buildings=app.buildings,
        vehicles=app.vehicles,
        family=app.family,
        palette=app.palette,
        appearance=app,
    )
    st.setdefault("original_sidewalk_width", st["sidewalk_width"])
    new_width = float(rng.uniform(2.0, 4.5))  # drawn always, so that one knob never shifts the others
    st["sidewalk_width"] = (st["original_sidewalk_width"] or new_width) if app.sidewalk else 0.0
    for div in layout.dividers:
        if div.is_road_divider:
            div.style, div.color = app.center_style, app.center_color
        else:
            div.style, div.color = app.lane_style, app.lane_color
        div.width = float(app.line_width * rng.uniform(0.9, 1.1))
        div.dash, div.period = app.dash, app.period
        div.phase = float(rng.uniform(0.0, app.period))
        div.wear = float(app.wear * rng.uniform(0.5, 1.0))
        div.wear_seed = int(rng.integers(2**31))
    for c in layout.crossings:
        c.color = app.crossing_color
        c.wear = app.crossing_wear
        c.wear_seed = int(rng.integers(2**31))
    st["asphalt_patches"] = _patches(layout, app, rng) if app.patches > 0 else []


def apply_appearance(layout: Layout, rng: np.random.Generator, family: str) -> None:
    """Re-paints ``layout`` in place for one scene: updates ``layout.style`` (new keys, see the
    module docstring) and the dividers' paint attributes (style / colour / width / dash / wear),
    never any geometry (dividers' lines, crossing polygons, drivable area, lanes stay the same
    objects/values)."""
    apply(layout, sample_appearance(rng, family))


__all__ = [
    "EDGES",
    "FAMILIES",
    "SKIES",
    "Appearance",
    "apply",
    "apply_appearance",
    "is_cream",
    "is_grey_gravel",
    "is_holdout_style",
    "sample_appearance",
]
