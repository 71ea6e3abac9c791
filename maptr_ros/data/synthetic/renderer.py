"""Renders a synthetic layout into the six rig cameras.

The ground is flat (ego z = 0) and the rig is fixed to the ego, so every pixel's ray hits the
ground at a fixed ego-frame point: those points, their depths and the sky / haze weights are
computed once per rig (``CameraMaps``). Per frame only an ego-centred top-down ground texture is
painted (grass/dirt, sidewalk, kerb band, asphalt, markings, vehicle shadows; world-fixed noise) and
looked up with one ``cv2.remap`` per camera. Box vehicles and buildings are drawn on top with a
z-buffer (``boxes``). Small images are rendered ``supersample`` times larger and area-averaged down.

A layout's ``style`` holds its look. The keys of the randomised appearance (``appearance.py``: road
edge type and shoulder / edge line / wall, asphalt patches, paint contrast, shadow strength and
offset, sun height, box shading, buildings on / off) are all read with ``.get`` and the look of
before as the default, so a layout that never saw ``apply_appearance`` renders exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from shapely.ops import unary_union

from ..rig import Rig
from .boxes import SHIFT, building_box, draw_boxes, edge_wall_boxes, footprint, vehicle_boxes
from .layout import Layout
from .paint import crossing_paint, divider_paint, edge_line_paint, paint_color, rings

NEAR_RANGE = 34.0  # half size of the fine ground texture [m]
FAR_RANGE = 150.0  # half size of the coarse ground texture; beyond it the ground is haze [m]
MAX_DEPTH = 150.0
WALL_RANGE = 50.0  # edge walls are drawn as boxes up to this far; beyond, only their tops [m]


@dataclass
class CameraMaps:
    """Per-camera lookups at one image size: ``map_x``/``map_y`` (H,W) float32 atlas coordinates of the
    ground point of every pixel, ``dist`` (H,W) horizontal distance [m] (inf for sky), ``elevation``
    (H,W) in [0,1] (sky gradient), ``ground_depth`` (H,W) float32 depth along the optical axis
    (0 for sky), ``rays`` (H,W,3) normalised camera rays (z = 1)."""

    map_x: np.ndarray
    map_y: np.ndarray
    dist: np.ndarray
    elevation: np.ndarray
    ground_depth: np.ndarray
    rays: np.ndarray

    def zbuf(self) -> np.ndarray:
        """A fresh depth buffer (H,W) float32: the ground depth, inf for the sky."""
        if not hasattr(self, "_zbuf0"):
            self._zbuf0 = np.where(self.ground_depth > 0, self.ground_depth, np.float32(np.inf)).astype(
                np.float32
            )
        return self._zbuf0.copy()


@dataclass(frozen=True)
class TextureGrid:
    """An ego-centred square texture: half size ``half`` [m], ``res`` [m/px], column offset in the atlas."""

    half: float
    res: float
    col0: int

    @property
    def size(self) -> int:
        return int(round(2 * self.half / self.res))

    def ego_to_px(self, x, y):
        """Ego (x forward, y left) -> atlas (col, row) pixel coordinates (pixel centres integral)."""
        return self.col0 + (self.half - y) / self.res - 0.5, (self.half - x) / self.res - 0.5


def _camera_maps(
    K: np.ndarray, cam2ego: np.ndarray, width: int, height: int, near: TextureGrid, far: TextureGrid
) -> CameraMaps:
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    d = rays @ cam2ego[:3, :3].T
    o = cam2ego[:3, 3]
    down = d[..., 2] < -1e-9
    lam = np.where(down, -o[2] / np.where(down, d[..., 2], -1.0), np.inf)
    lam_hit = np.where(down, lam, 0.0)  # rays that never hit the ground: masked out below (no inf * 0)
    gx = o[0] + lam_hit * d[..., 0]
    gy = o[1] + lam_hit * d[..., 1]
    dist = np.hypot(gx, gy)
    ground = down & (np.maximum(np.abs(gx), np.abs(gy)) < far.half - 2 * far.res) & (lam < MAX_DEPTH)
    in_near = ground & (np.abs(gx) < near.half - 2 * near.res) & (np.abs(gy) < near.half - 2 * near.res)
    cn, rn = near.ego_to_px(np.where(in_near, gx, 0.0), np.where(in_near, gy, 0.0))
    cf, rf = far.ego_to_px(np.where(ground, gx, 0.0), np.where(ground, gy, 0.0))
    map_x = np.where(in_near, cn, np.where(ground, cf, 0.0)).astype(np.float32)
    map_y = np.where(in_near, rn, np.where(ground, rf, 0.0)).astype(np.float32)
    norm = np.linalg.norm(d, axis=-1)
    elevation = np.clip(np.arcsin(np.clip(d[..., 2] / norm, -1, 1)) / np.deg2rad(35.0), 0.0, 1.0)
    return CameraMaps(
        map_x,
        map_y,
        np.where(ground, dist, np.inf).astype(np.float32),
        elevation.astype(np.float32),
        np.where(ground, lam, 0.0).astype(np.float32),
        rays.astype(np.float32),
    )


def _affine_inverse(M: np.ndarray) -> np.ndarray:
    """Inverse of a 2x3 affine map."""
    A_inv = np.linalg.inv(M[:, :2])
    return np.c_[A_inv, -A_inv @ M[:, 2]]


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def _periodic_noise(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A tileable multi-octave noise image (size,size) float32, zero mean, unit-ish std."""
    f = np.fft.fftfreq(size)
    fx, fy = np.meshgrid(f, f)
    r = np.hypot(fx, fy)
    spectrum = np.zeros((size, size))
    for sigma, w in ((0.01, 1.0), (0.04, 0.6), (0.15, 0.45), (0.5, 0.35)):
        spectrum += w * np.exp(-0.5 * (r / sigma) ** 2)
    white = rng.standard_normal((size, size))
    noise = np.real(np.fft.ifft2(np.fft.fft2(white) * spectrum))
    return ((noise - noise.mean()) / noise.std()).astype(np.float32)


def _edge_band(st: dict) -> tuple:
    """(BGR colour, width [m]) of the band just outside the drivable edge: the kerb, the top of a
    wall or the shoulder (``style["edge"]``, absent: the kerb)."""
    edge = st.get("edge", "kerb")
    if edge == "kerb":
        return st["kerb"], st["kerb_width"]
    if edge == "wall":
        return st["wall"], st["wall_width"]
    if edge in ("none", "line"):
        return st["shoulder"], st["shoulder_width"]
    raise ValueError(f"unknown road edge {edge!r}")


def paint_layers(layout: Layout) -> list:
    """Colour layers of ``layout`` in paint order: list of (BGR colour, rings in the global frame)."""
    st = layout.style
    band_color, band_width = _edge_band(st)
    layers = []
    if st["sidewalk_width"] > 0:
        layers.append((st["sidewalk"], rings(layout.drivable.buffer(band_width + st["sidewalk_width"]))))
    layers.append((band_color, rings(layout.drivable.buffer(band_width))))
    layers.append((st["asphalt"], rings(layout.drivable)))
    layers += [(color, rings) for color, rings in st.get("asphalt_patches", ()) if rings]
    white, yellow = [], []
    if st.get("edge") == "line":
        edge_line = edge_line_paint(layout.drivable, st["edge_line_inset"], st["edge_line_width"])
        (yellow if st["edge_line_color"] == "yellow" else white).extend(edge_line)
    for div in layout.dividers:
        (yellow if div.color == "yellow" else white).extend(divider_paint(div))
    for c in layout.crossings:
        (yellow if c.color == "yellow" else white).extend(crossing_paint(c))
    for color, polys in ((paint_color(st, "white"), white), (paint_color(st, "yellow"), yellow)):
        if polys:
            layers.append((color, rings(unary_union(polys))))
    return layers


def _haze(st: dict, maps: CameraMaps) -> tuple:
    """(1 - f) (H,W,3) and f * sky/haze colour (H,W,3) of one camera's lookups, f = the haze
    weight (1 for sky)."""
    f = (1.0 - np.exp(-maps.dist / float(st["fog"])))[..., None]
    bg = st["sky_bottom"].astype(np.float32) + maps.elevation[..., None] * (
        st["sky_top"] - st["sky_bottom"]
    ).astype(np.float32)
    return np.repeat(1.0 - f, 3, axis=2).astype(np.float32), (bg * f).astype(np.float32)


class Renderer:
    """Renders frames of a layout for a rig at ``image_scale`` (1.0 = 1600x900).

    ``render(layout, ego2global, vehicles, rng)`` -> (images list (N) uint8 BGR (H,W,3),
    depth (N,H,W) float32 metres along the optical axis, 0 = sky)."""

    def __init__(
        self, rig: Rig, image_scale: float = 1.0, supersample: int | None = None, noise: float = 2.0
    ):
        self.rig = rig.scaled(image_scale) if image_scale != 1.0 else rig
        self.ss = supersample if supersample is not None else (2 if image_scale < 0.5 else 1)
        self.noise = noise
        eff = image_scale * self.ss
        near_res = min(0.07, 0.03 / min(eff, 1.0) ** 0.75)  # coarser textures for small images
        self.near = TextureGrid(NEAR_RANGE, near_res, 0)
        self.far = TextureGrid(FAR_RANGE, 0.25 if eff >= 0.6 else 0.4, self.near.size)
        self.atlas_shape = (max(self.near.size, self.far.size), self.near.size + self.far.size, 3)
        W, H = self.rig.width, self.rig.height
        self.out_size = (W, H)
        Kss = self.rig.intrinsics.copy()
        Kss[:, :2, :] *= self.ss
        Kss[:, :2, 2] += (self.ss - 1) / 2.0  # pixel centres of the finer grid
        self.K_ss = Kss
        self.maps = [
            _camera_maps(K, T, W * self.ss, H * self.ss, self.near, self.far)
            for K, T in zip(Kss, self.rig.cam2ego)
        ]
        self.out_maps = (
            self.maps
            if self.ss == 1
            else [
                _camera_maps(K, T, W, H, self.near, self.far)
                for K, T in zip(self.rig.intrinsics, self.rig.cam2ego)
            ]
        )
        self._paint_cache = (None, None)
        self._atmo_cache = (None, None)
        tile = _periodic_noise(np.random.default_rng(12345))
        self._noise_period = tile.shape[0]
        self._noise_tiles = np.tile(tile, (5, 5))  # sampled at half the texture resolution
        noise_rng = np.random.default_rng(54321)
        self._pixel_noise = noise_rng.standard_normal(W * H * 3 + 4096).astype(np.float32)

    # ----------------------------------------------------------------------------------------------
    @staticmethod
    def _look(layout: Layout) -> tuple:
        """Cache key of a layout's look: the layout and the appearance painted into it (if any)."""
        return layout, layout.style.get("appearance")

    @staticmethod
    def _same(key: tuple, cached) -> bool:
        return cached is not None and cached[0] is key[0] and cached[1] is key[1]

    def _paint(self, layout: Layout) -> list:
        key = self._look(layout)
        if not self._same(key, self._paint_cache[0]):
            self._paint_cache = (key, paint_layers(layout))
        return self._paint_cache[1]

    def _walls(self, layout: Layout) -> tuple:
        """Per-look cached edge-wall boxes and their centres (see ``edge_wall_boxes``)."""
        key = self._look(layout)
        cached = getattr(self, "_wall_cache", (None, None))
        if not self._same(key, cached[0]):
            st = layout.style
            walls = edge_wall_boxes(
                rings(layout.drivable), layout.drivable, st["wall_width"], st["wall_height"], st["wall"]
            )
            self._wall_cache = cached = (key, walls)
        return cached[1]

    def _atmosphere(self, layout: Layout, k: int):  # see _haze
        """Per-layout cached (1 - f) (H,W,3) and f * sky/haze colour (H,W,3) of camera ``k``, where f is
        the haze weight (1 for sky)."""
        key = self._look(layout)
        if not self._same(key, self._atmo_cache[0]):
            st = layout.style
            self._atmo_cache = (key, [_haze(st, maps) for maps in self.maps])
        return self._atmo_cache[1][k]

    def _global_to_px(self, grid: TextureGrid, ego2global: np.ndarray) -> np.ndarray:
        """2x3 affine: global (x, y) -> atlas pixel (col, row) of ``grid``."""
        c, s = ego2global[0, 0], ego2global[1, 0]
        t = ego2global[:2, 3]
        R_inv = np.array([[c, s], [-s, c]])  # global -> ego rotation
        A = np.array([[0.0, -1.0], [-1.0, 0.0]]) / grid.res @ R_inv
        b = np.array([grid.col0 + grid.half / grid.res - 0.5, grid.half / grid.res - 0.5]) - A @ t
        return np.c_[A, b]

    def _draw_texture(
        self, atlas: np.ndarray, grid: TextureGrid, layout: Layout, ego2global: np.ndarray, shadows: list
    ) -> None:
        M = self._global_to_px(grid, ego2global)
        n = grid.size
        view = atlas[:n, grid.col0 : grid.col0 + n]
        st = layout.style
        view[:] = np.clip(st["ground"], 0, 255).astype(np.uint8)
        scale = float(1 << SHIFT)
        offset = np.array([grid.col0, 0.0])
        layers = list(self._paint(layout)) + [(st["asphalt"] * st.get("shadow", 0.35), shadows)]
        for color, layer_rings in layers:
            if not layer_rings:
                continue
            pts = [
                np.round(((r @ M[:, :2].T + M[:, 2]) - offset) * scale).astype(np.int32) for r in layer_rings
            ]
            cv2.fillPoly(view, pts, tuple(float(c) for c in color), lineType=cv2.LINE_AA, shift=SHIFT)
        # world-fixed multiplicative texture noise (uint8, 128 = 1.0), warped at half resolution with
        # one noise pixel per two texture pixels
        P = self._noise_period
        px2global = _affine_inverse(M)
        T = px2global / (2.0 * grid.res)
        T[:, 2] += T[:, 0] * grid.col0  # the view starts at column col0 of the atlas
        T[:, :2] *= 2.0  # output pixels of the half-resolution warp
        T[:, 2] += 0.5 * (T[:, 0] + T[:, 1]) / 2.0
        m = n // 2 + 1
        centre = T[:, :2] @ np.array([m / 2, m / 2]) + T[:, 2]
        T[:, 2] += 2 * P - np.floor(centre / P) * P  # move the centre into the tile block [2P, 3P)
        noise = cv2.warpAffine(
            self._noise_tiles,
            T,
            (m, m),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        noise = cv2.resize(noise, (2 * m, 2 * m), interpolation=cv2.INTER_LINEAR)[:n, :n]
        gain = cv2.convertScaleAbs(noise, alpha=128.0 * st["texture_gain"], beta=128.0)
        view[:] = cv2.multiply(view, cv2.merge([gain, gain, gain]), scale=1.0 / 128.0)

    def render(
        self,
        layout: Layout,
        ego2global: np.ndarray,
        vehicles: list,
        rng: np.random.Generator,
        with_depth: bool = True,
        tilt: np.ndarray | None = None,
    ):
        """Images (list (N) of (H,W,3) uint8 BGR) and depth (N,H,W) float32 (None without depth) of
        the frame at ``ego2global`` (4,4) (ground-aligned). ``tilt`` (4,4): the car body's pose over
        that ground-aligned frame this frame (pitch / roll): the rig moves with it, so the ground
        lookups are computed for this frame instead of taken from the per-rig cache."""
        st = layout.style
        atlas = np.zeros(self.atlas_shape, np.uint8)
        shadows = [footprint(v, 1.05, 1.1) for v in vehicles]
        if st.get("shadow_offset", 0.0) > 0:  # cast away from the sun (an ego-frame direction)
            away = -ego2global[:2, :2] @ [np.cos(st["sun"]), np.sin(st["sun"])] * st["shadow_offset"]
            shadows = [s + away for s in shadows]
        self._draw_texture(atlas, self.near, layout, ego2global, shadows)
        self._draw_texture(atlas, self.far, layout, ego2global, shadows)
        global2ego = rigid_inverse(ego2global)
        solids = [b for v in vehicles for b in vehicle_boxes(v)]
        if st.get("buildings", True):
            solids += [
                building_box(b)
                for b in layout.buildings
                if np.linalg.norm(b.corners.mean(axis=0) - ego2global[:2, 3]) < FAR_RANGE
            ]
        if st.get("edge") == "wall":
            walls, centres = self._walls(layout)
            near = np.flatnonzero(np.linalg.norm(centres - ego2global[:2, 3], axis=1) < WALL_RANGE)
            solids += [walls[i] for i in near]
        boxes = [(np.c_[c, np.ones(8)] @ global2ego.T, col) for c, col in solids]
        sun = np.array([np.cos(st["sun"]), np.sin(st["sun"]), st.get("sun_z", 0.6)])
        sun /= np.linalg.norm(sun)
        ambient = st.get("ambient")
        images, depths = [], []
        cam2ego, all_maps, all_out = self.rig.cam2ego, self.maps, self.out_maps
        if tilt is not None:  # the rig over the ground this frame: its own lookups
            cam2ego = np.asarray(tilt, np.float64) @ self.rig.cam2ego
            w, h = self.out_size
            all_maps = [
                _camera_maps(K, T, w * self.ss, h * self.ss, self.near, self.far)
                for K, T in zip(self.K_ss, cam2ego)
            ]
            all_out = (
                all_maps
                if self.ss == 1
                else [
                    _camera_maps(K, T, w, h, self.near, self.far)
                    for K, T in zip(self.rig.intrinsics, cam2ego)
                ]
            )
        for k, (maps, out_maps) in enumerate(zip(all_maps, all_out)):
            e2c = rigid_inverse(cam2ego[k])
            boxes_cam = [((c4 @ e2c.T)[:, :3], col) for c4, col in boxes]
            img = cv2.remap(atlas, maps.map_x, maps.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            keep, haze = self._atmosphere(layout, k) if tilt is None else _haze(layout.style, maps)
            img = cv2.multiply(img, keep, dtype=cv2.CV_32F)
            img += haze
            zbuf = maps.zbuf()
            draw_boxes(boxes_cam, self.K_ss[k], zbuf, maps.rays, img, e2c[:3, :3] @ sun, ambient)
            gain = st["light"] * rng.uniform(0.9, 1.1) * (1 + rng.uniform(-0.04, 0.04, 3))
            img = cv2.multiply(img, tuple(float(g) for g in gain) + (1.0,))
            if self.ss > 1:
                img = cv2.resize(img, self.out_size, interpolation=cv2.INTER_AREA)
            if self.noise > 0:
                start = int(rng.integers(4096))
                img = cv2.scaleAdd(
                    self._pixel_noise[start : start + img.size].reshape(img.shape), self.noise, img
                )
            images.append(cv2.convertScaleAbs(img))
            if with_depth:
                if self.ss > 1:
                    zbuf = out_maps.zbuf()
                    draw_boxes(boxes_cam, self.rig.intrinsics[k], zbuf, out_maps.rays)
                zbuf[~(zbuf < MAX_DEPTH)] = 0.0
                depths.append(zbuf)
        return images, (np.stack(depths) if with_depth else None)
