"""The drivable-area grid: the road between the road boundaries, as an occupancy grid.

The grid lies in the output frame, axis-aligned, ``resolution`` metres a cell, over the bounding
box of the model's perception range (``pc_range`` x / y, a rectangle in the model frame) moved
into the output frame. Cell values follow ``nav_msgs/OccupancyGrid``: :data:`FREE` (0, drivable),
:data:`OCCUPIED` (100, not drivable), :data:`UNKNOWN` (-1: outside the perception range, or no road
boundary seen at all); ``data[row, col]``, row 0 at the origin's y, column 0 at its x
(row-major from the origin, as the message stores it).

A cell is drivable when the straight segment from the vehicle (the model frame's origin, which
stands on the road) to the cell's centre crosses the road boundaries an even number of times
(crossing a kerb leaves the road, crossing another enters it again). A boundary that mostly repeats
a higher-scoring one is left out first (it would turn the cells behind both back to drivable).
Segment end points count on one side only (half-open rule), so a ray through a vertex shared by
two segments counts once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry import LineString

from .borders import borders_from_elements, drop_duplicates
from .config import LaneConfig
from .polylines import as_points3, segments

FREE, OCCUPIED, UNKNOWN = 0, 100, -1
_SEG_CHUNK = 32


@dataclass
class GridFrame:
    """Cells of a grid: ``width`` x ``height`` cells of ``resolution`` metres, cell (0, 0)'s corner
    at (``origin_x``, ``origin_y``) in the output frame; ``model_from_output`` (3, 3) the planar
    rigid transform of output-frame points into the model frame; ``bounds`` the model frame's
    x_min, y_min, x_max, y_max (the perception range)."""

    resolution: float
    origin_x: float
    origin_y: float
    width: int
    height: int
    model_from_output: np.ndarray
    bounds: tuple

    def centres_model(self) -> tuple:
        """(x, y), each (height, width): the cell centres in the model frame."""
        cols = self.origin_x + (np.arange(self.width) + 0.5) * self.resolution
        rows = self.origin_y + (np.arange(self.height) + 0.5) * self.resolution
        gx, gy = np.meshgrid(cols, rows)
        m = self.model_from_output
        return m[0, 0] * gx + m[0, 1] * gy + m[0, 2], m[1, 0] * gx + m[1, 1] * gy + m[1, 2]

    def inside(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = self.bounds
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


@dataclass
class OccupancyGrid:
    """``data`` (height, width) int8 with :data:`FREE` / :data:`OCCUPIED` / :data:`UNKNOWN` over
    ``frame``."""

    data: np.ndarray
    frame: GridFrame


def _planar(matrix) -> np.ndarray:
    """The planar part (3, 3) (yaw and x, y translation) of a 4x4 transform."""
    m = np.asarray(matrix, dtype=np.float64)
    yaw = np.arctan2(m[1, 0], m[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, m[0, 3]], [s, c, m[1, 3]], [0.0, 0.0, 1.0]])


def grid_frame(pc_range, resolution: float, output_from_model=None) -> GridFrame:
    """The grid over ``pc_range`` (x_min, y_min, [z_min,] x_max, y_max, [z_max]) of the model frame,
    in the output frame given by ``output_from_model`` (4x4; None = the model frame itself; only
    its yaw and x, y translation are used: the grid is a map of the ground)."""
    r = np.asarray(pc_range, dtype=np.float64).ravel()
    x0, y0, x1, y1 = (r[0], r[1], r[3], r[4]) if len(r) == 6 else tuple(r)
    if not resolution > 0:
        raise ValueError(f"grid resolution must be > 0, got {resolution}")
    out_from_model = np.eye(3) if output_from_model is None else _planar(output_from_model)
    corners = np.array([[x0, y0, 1.0], [x1, y0, 1.0], [x1, y1, 1.0], [x0, y1, 1.0]]) @ out_from_model.T
    lo = np.floor(corners[:, :2].min(axis=0) / resolution + 1e-6) * resolution
    hi = np.ceil(corners[:, :2].max(axis=0) / resolution - 1e-6) * resolution
    w, h = (np.round((hi - lo) / resolution)).astype(int)
    return GridFrame(
        float(resolution),
        float(lo[0]),
        float(lo[1]),
        int(w),
        int(h),
        np.linalg.inv(out_from_model),
        (float(x0), float(y0), float(x1), float(y1)),
    )


def boundary_crossings(x: np.ndarray, y: np.ndarray, lines, viewpoint=(0.0, 0.0)) -> np.ndarray:
    """Number of times the segment from ``viewpoint`` to each point (x, y) crosses the polylines
    ``lines`` (each (N, 2|3)); x, y any equal shapes -> int array of that shape."""
    seg_a, seg_b, _ = segments([as_points3(p) for p in lines])
    vx, vy = float(viewpoint[0]), float(viewpoint[1])
    px, py = x.ravel() - vx, y.ravel() - vy
    count = np.zeros(px.shape, dtype=np.int32)
    ax, ay = seg_a[:, 0] - vx, seg_a[:, 1] - vy
    bx, by = seg_b[:, 0] - vx, seg_b[:, 1] - vy
    for c0 in range(0, len(ax), _SEG_CHUNK):
        sl = slice(c0, c0 + _SEG_CHUNK)
        a_x, a_y, b_x, b_y = ax[sl, None], ay[sl, None], bx[sl, None], by[sl, None]
        # the segment's end points on opposite sides of the line through the viewpoint and p
        side_a = px[None] * a_y - py[None] * a_x > 0
        side_b = px[None] * b_y - py[None] * b_x > 0
        # the viewpoint and p on opposite sides of the segment's line
        ex, ey = b_x - a_x, b_y - a_y
        s_v = ex * (-a_y) - ey * (-a_x)
        s_p = ex * (py[None] - a_y) - ey * (px[None] - a_x)
        count += ((side_a != side_b) & ((s_v > 0) != (s_p > 0)) & (s_p != 0)).sum(axis=0, dtype=np.int32)
    return count.reshape(x.shape)


def drivable_grid(
    elements, pc_range, cfg: LaneConfig | None = None, output_from_model=None, viewpoint=(0.0, 0.0)
) -> OccupancyGrid:
    """The drivable area between the road boundaries of ``elements`` (model frame) as a grid in the
    output frame (see the module docstring); all :data:`UNKNOWN` when no boundary is in view."""
    cfg = (cfg or LaneConfig()).check()
    frame = grid_frame(pc_range, cfg.resolution, output_from_model)
    boundaries = drop_duplicates(
        [b for b in borders_from_elements(elements, None, cfg.min_score) if b.is_boundary], cfg
    )
    tol = cfg.resolution / 4.0
    lines = [np.asarray(LineString(b.points[:, :2]).simplify(tol).coords) for b in boundaries]
    data = np.full((frame.height, frame.width), UNKNOWN, dtype=np.int8)
    if not lines:
        return OccupancyGrid(data, frame)
    x, y = frame.centres_model()
    inside = frame.inside(x, y)
    odd = boundary_crossings(x[inside], y[inside], lines, viewpoint) % 2 == 1
    data[inside] = np.where(odd, OCCUPIED, FREE)
    return OccupancyGrid(data, frame)


def polygon_grid(geometry, frame: GridFrame) -> OccupancyGrid:
    """A shapely (multi)polygon in the model frame rasterised on ``frame`` (cell centres inside:
    :data:`FREE`, else :data:`OCCUPIED`, outside the perception range :data:`UNKNOWN`)."""
    import shapely

    x, y = frame.centres_model()
    inside = frame.inside(x, y)
    data = np.full(x.shape, UNKNOWN, dtype=np.int8)
    free = shapely.contains_xy(geometry, x[inside], y[inside]) if not geometry.is_empty else False
    data[inside] = np.where(free, FREE, OCCUPIED)
    return OccupancyGrid(data, frame)


__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "GridFrame",
    "OccupancyGrid",
    "boundary_crossings",
    "drivable_grid",
    "grid_frame",
    "polygon_grid",
]
