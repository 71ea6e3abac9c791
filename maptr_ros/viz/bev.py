"""Bird's-eye-view pictures of map elements in the lidar frame (x right, y forward: up in the picture).

Optionally with the planner-ready map beneath the elements (:class:`LaneLayer`): the drivable grid
(drivable cells tinted green, the rest of the known cells grey) and the lanes (centerlines in
purple with an arrow where directed, borders by kind: kerbs dark red, dividers dark grey, dashed
dividers light grey, unknown none)."""

from __future__ import annotations

import cv2
import numpy as np

from ..elements import MapElement
from ..vocabulary import CLASS_NAMES, PC_RANGE, class_color_bgr
from .tile import save_png

# border colours (BGR) by maptr_msgs/Lane KIND_* (0 = no border: not drawn)
BORDER_COLORS = {1: (80, 80, 80), 2: (150, 150, 150), 3: (40, 40, 40), 4: (0, 120, 200), 5: (30, 30, 150)}
CENTERLINE_COLOR = (170, 60, 170)
DRIVABLE_TINT = np.array([200, 240, 200], np.uint8)
OFF_ROAD_TINT = np.array([225, 225, 225], np.uint8)


class LaneLayer:
    """What :meth:`BevCanvas.lane_layer` draws: ``lanes`` (:class:`maptr_ros.lanes.lane.Lane`,
    lidar frame) and a ``grid`` (cells (H, W) int8 OccupancyGrid values, origin x, origin y,
    resolution, ``lidar_from_grid`` (4, 4) from the grid's frame into the lidar frame), either None."""

    def __init__(self, lanes=None, grid=None):
        self.lanes, self.grid = lanes or [], grid


# ego car outline in the lidar frame [m]: rear axle 0.94 m behind the LiDAR, 4.6 x 1.9 m
EGO_BOX = (-0.95, -1.95, 0.95, 2.65)


def _midpoint_direction(p: np.ndarray):
    """Point half-way along the polyline p (n,2) and the unit direction there (None if degenerate)."""
    seg = np.diff(p, axis=0)
    length = np.linalg.norm(seg, axis=1)
    if length.sum() <= 1e-9:
        return p[0], None
    s = np.concatenate([[0.0], np.cumsum(length)])
    k = int(np.clip(np.searchsorted(s, s[-1] / 2) - 1, 0, len(seg) - 1))
    t = (s[-1] / 2 - s[k]) / max(length[k], 1e-9)
    return p[k] + t * seg[k], seg[k] / max(length[k], 1e-9)


class BevCanvas:
    """A white canvas over ``pc_range`` with ``margin`` metres around, ``px_per_m`` pixels per metre."""

    def __init__(self, pc_range=PC_RANGE, px_per_m: float = 10.0, margin: float = 2.0):
        self.x0, self.y0, _, self.x1, self.y1, _ = pc_range
        self.s, self.margin = px_per_m, margin
        self.w = int(round((self.x1 - self.x0 + 2 * margin) * px_per_m))
        self.h = int(round((self.y1 - self.y0 + 2 * margin) * px_per_m))
        self.img = np.full((self.h, self.w, 3), 255, np.uint8)

    def px(self, pts: np.ndarray) -> np.ndarray:
        """Lidar (x, y) (n,2) -> pixel coordinates (n,2) float."""
        pts = np.asarray(pts, np.float64)[:, :2]
        return np.stack(
            [(pts[:, 0] - self.x0 + self.margin) * self.s, (self.y1 + self.margin - pts[:, 1]) * self.s],
            axis=1,
        )

    def polyline(self, pts, color, thickness: int = 2, closed: bool = False) -> None:
        p = np.round(self.px(pts) * 16).astype(np.int32)
        cv2.polylines(self.img, [p], closed, color, thickness, cv2.LINE_AA, shift=4)

    def range_box(self) -> None:
        self.polyline(
            np.array([[self.x0, self.y0], [self.x1, self.y0], [self.x1, self.y1], [self.x0, self.y1]]),
            (120, 120, 120),
            1,
            closed=True,
        )

    def ego(self) -> None:
        x0, y0, x1, y1 = EGO_BOX
        car = self.px(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
        cv2.fillPoly(self.img, [np.round(car * 16).astype(np.int32)], (90, 90, 90), cv2.LINE_AA, shift=4)
        tip = self.px(np.array([[0.0, y1 + 1.2], [x0 * 0.6, y1 + 0.2], [x1 * 0.6, y1 + 0.2]]))
        cv2.fillPoly(self.img, [np.round(tip * 16).astype(np.int32)], (90, 90, 90), cv2.LINE_AA, shift=4)

    def elements(
        self,
        elements: list[MapElement],
        thickness: int = 2,
        with_points: bool = False,
        with_scores: bool = False,
        arrows: bool = True,
    ) -> None:
        for e in elements:
            color = class_color_bgr(e.class_id, e.class_name)
            if len(e.points) < 2:
                continue
            self.polyline(e.points, color, thickness)
            p = self.px(e.points)
            if with_points:
                for q in p:
                    cv2.circle(
                        self.img, tuple(int(v) for v in np.round(q)), thickness + 1, color, -1, cv2.LINE_AA
                    )
            if arrows and e.directed:  # centerlines: an arrow head at the middle
                mid, d = _midpoint_direction(p)
                if d is not None:
                    a, b = mid - d * 0.8 * self.s, mid + d * 0.8 * self.s
                    cv2.arrowedLine(
                        self.img,
                        tuple(int(v) for v in np.round(a)),
                        tuple(int(v) for v in np.round(b)),
                        color,
                        thickness,
                        cv2.LINE_AA,
                        tipLength=0.6,
                    )
            if with_scores:
                q = np.round(p[0]).astype(int)
                cv2.putText(
                    self.img,
                    f"{e.score:.2f}",
                    (int(q[0]) + 3, int(q[1]) - 3),
                    cv2.FONT_HERSHEY_SIMPLEX,
                    0.32,
                    color,
                    1,
                    cv2.LINE_AA,
                )

    def pixel_centres(self) -> tuple:
        """(x, y) lidar coordinates of every pixel centre, each (h, w)."""
        cols, rows = np.arange(self.w) + 0.5, np.arange(self.h) + 0.5
        gx, gy = np.meshgrid(cols / self.s + self.x0 - self.margin, self.y1 + self.margin - rows / self.s)
        return gx, gy

    def drivable(self, cells: np.ndarray, ox: float, oy: float, res: float, lidar_from_grid) -> None:
        """Tint the pixels over known cells of an occupancy grid (drivable green, else grey)."""
        m = np.linalg.inv(np.asarray(lidar_from_grid, np.float64))  # grid_from_lidar
        x, y = self.pixel_centres()
        gx, gy = m[0, 0] * x + m[0, 1] * y + m[0, 3], m[1, 0] * x + m[1, 1] * y + m[1, 3]
        col, row = np.floor((gx - ox) / res).astype(int), np.floor((gy - oy) / res).astype(int)
        inside = (col >= 0) & (col < cells.shape[1]) & (row >= 0) & (row < cells.shape[0])
        values = np.full(x.shape, -1, np.int16)
        values[inside] = cells[row[inside], col[inside]]
        self.img[values == 0] = DRIVABLE_TINT
        self.img[values > 0] = OFF_ROAD_TINT

    def lanes(self, lanes) -> None:
        """Lane borders by kind, then centerlines (an arrow at the middle where directed)."""
        for lane in lanes:
            for border, kind in ((lane.left_border, lane.left_kind), (lane.right_border, lane.right_kind)):
                if len(border) >= 2 and int(kind) in BORDER_COLORS:
                    self.polyline(border, BORDER_COLORS[int(kind)], 1)
        for lane in lanes:
            if len(lane.centerline) < 2:
                continue
            self.polyline(lane.centerline, CENTERLINE_COLOR, 1)
            if lane.directed:
                mid, d = _midpoint_direction(self.px(lane.centerline))
                if d is not None:
                    a, b = mid - d * 0.6 * self.s, mid + d * 0.6 * self.s
                    cv2.arrowedLine(
                        self.img,
                        tuple(int(v) for v in np.round(a)),
                        tuple(int(v) for v in np.round(b)),
                        CENTERLINE_COLOR,
                        1,
                        cv2.LINE_AA,
                        tipLength=0.6,
                    )

    def lane_layer(self, layer: LaneLayer | None) -> None:
        """The drivable grid, then the lanes, of a :class:`LaneLayer` (None: nothing)."""
        if layer is None:
            return
        if layer.grid is not None:
            self.drivable(*layer.grid)
        self.lanes(layer.lanes)

    def label(self, text: str, row: int = 0) -> None:
        cv2.putText(
            self.img, text, (4, 14 + 14 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA
        )


def _legend(img: np.ndarray, class_names) -> None:
    for k, name in enumerate(class_names):
        y = img.shape[0] - 8 - 14 * (len(class_names) - 1 - k)
        cv2.line(img, (6, y - 4), (22, y - 4), class_color_bgr(k, name), 3, cv2.LINE_AA)
        cv2.putText(img, name, (26, y), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)


def draw_bev_panel(
    elements: list[MapElement],
    title: str = "",
    pc_range=PC_RANGE,
    px_per_m: float = 10.0,
    class_names=CLASS_NAMES,
    scores: bool = False,
    lane_layer: LaneLayer | None = None,
) -> np.ndarray:
    """One BEV panel (H, W, 3) uint8 BGR: range box, ego car, the elements (lidar frame) in class
    colours, over the ``lane_layer`` (drivable grid and lanes) when given."""
    c = BevCanvas(pc_range, px_per_m)
    c.lane_layer(lane_layer)
    c.range_box()
    c.ego()
    c.elements(elements, with_points=scores, with_scores=scores)
    if title:
        c.label(title)
    _legend(c.img, class_names)
    return c.img


def draw_bev(
    gt: list[MapElement] | None = None,
    pred: list[MapElement] | None = None,
    score_threshold: float = 0.0,
    title: str = "",
    pc_range=PC_RANGE,
    px_per_m: float = 10.0,
    class_names=CLASS_NAMES,
    gt_layer: LaneLayer | None = None,
    pred_layer: LaneLayer | None = None,
) -> np.ndarray:
    """GT and prediction panels side by side (or one of them) as one BGR picture.

    ``gt`` and ``pred`` are elements in the lidar frame (see :mod:`maptr_ros.elements` for the
    converters from GT vectors and decoded predictions); predictions below ``score_threshold`` are
    not drawn. ``gt_layer`` / ``pred_layer``: lanes and drivable grid beneath each panel."""
    panels = []
    if gt is not None:
        panels.append(
            draw_bev_panel(gt, "ground truth", pc_range, px_per_m, class_names, lane_layer=gt_layer)
        )
    if pred is not None:
        kept = [e for e in pred if e.score >= score_threshold]
        panels.append(
            draw_bev_panel(
                kept,
                f"prediction (score >= {score_threshold:.2f})",
                pc_range,
                px_per_m,
                class_names,
                scores=True,
                lane_layer=pred_layer,
            )
        )
    if not panels:
        raise ValueError("draw_bev needs gt, pred or both")
    gap = np.full((panels[0].shape[0], 6, 3), 200, np.uint8)
    img = panels[0] if len(panels) == 1 else np.concatenate([panels[0], gap, panels[1]], axis=1)
    if title:
        bar = np.full((22, img.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        img = np.concatenate([bar, img], axis=0)
    return img


def save_bev_png(
    path: str,
    gt: list[MapElement] | None = None,
    pred: list[MapElement] | None = None,
    class_names=CLASS_NAMES,
    title: str = "",
    score_threshold: float = 0.0,
    pc_range=PC_RANGE,
    px_per_m: float = 10.0,
) -> str:
    """Write :func:`draw_bev` to ``path`` (PNG); returns the path."""
    return save_png(path, draw_bev(gt, pred, score_threshold, title, pc_range, px_per_m, tuple(class_names)))
