"""Elements in, planner-ready map out: lanes and the drivable-area grid of one frame.

>>> cfg = LaneConfig(resolution=0.2)
>>> ids = LaneIds()                       # one per stream: ids stay with tracked borders
>>> out = build_lane_map(result.elements, pipe.cfg.pc_range, cfg, ids=ids)
>>> [(l.id, l.width, l.left_neighbor, l.right_neighbor) for l in out.lanes]
>>> out.drivable.data                      # (H, W) int8, nav_msgs/OccupancyGrid values

With centerline elements among the inputs (4-class models) the lanes are the centerlines'
(:mod:`.centerlines`), else the lanes between borders (:mod:`.borders`), continued across ped
crossings (:mod:`.crossings`), without lanes found twice (:mod:`.repeats`). Everything is computed in
the model frame (the elements' frame; ``forward`` is the vehicle's forward direction there) and
moved into the output frame by ``output_from_model``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .borders import borders_from_elements, lanes_between_borders
from .centerlines import centerlines_from_elements, lanes_from_centerlines
from .config import LaneConfig
from .crossings import crossing_polygons, extend_across_crossings
from .drivable import OccupancyGrid, drivable_grid
from .ids import LaneIds, renumber
from .lane import Lane, moved_lane
from .repeats import drop_repeats

NUSCENES_LIDAR_FORWARD = (0.0, 1.0)
"""The vehicle's forward direction in the nuScenes LiDAR frame (x right, y forward); other model
frames: :func:`vehicle_forward`."""


def vehicle_forward(lidar2ego) -> tuple:
    """The vehicle's forward direction (ego +x) in the model frame, planar unit (x, y), from the
    model frame's pose ``lidar2ego`` (4x4) in the ego frame."""
    r = np.asarray(lidar2ego, dtype=np.float64)[:3, :3]
    f = r.T @ np.array([1.0, 0.0, 0.0])
    n = float(np.linalg.norm(f[:2]))
    if n < 1e-6:
        raise ValueError("lidar2ego: the ego's forward axis is vertical in the model frame")
    return float(f[0] / n), float(f[1] / n)


@dataclass
class LaneMap:
    """``lanes`` (empty when disabled) and the ``drivable`` grid (None when disabled)."""

    lanes: list
    drivable: OccupancyGrid | None


def derive_lanes(
    elements,
    cfg: LaneConfig | None = None,
    styles=None,
    forward=NUSCENES_LIDAR_FORWARD,
    ids: LaneIds | None = None,
) -> list[Lane]:
    """Lanes of ``elements`` (:class:`~maptr_ros.elements.MapElement`, model frame), in their frame.

    ``styles``: per element the divider's paint (``"dashed"`` | ``"solid"`` | ``"double"`` | None),
    None = unknown for all; ``ids``: a :class:`LaneIds` keeping ids across frames (None: ids 1..n).
    """
    cfg = (cfg or LaneConfig()).check()
    borders = borders_from_elements(elements, styles, cfg.min_score)
    centerlines = centerlines_from_elements(elements, cfg.min_score)
    if centerlines:
        found = lanes_from_centerlines(centerlines, borders, cfg)
        lanes = found.lanes
        keys = [("centerline", m) if m else None for m in found.members]
    else:
        found = lanes_between_borders(borders, cfg, forward)
        lanes = extend_across_crossings(found.lanes, crossing_polygons(elements, cfg.min_score), cfg)
        keys = [("border", *k) if min(k) > 0 else None for k in found.border_ids]
        lanes, keys = drop_repeats(lanes, keys, cfg)
    if ids is not None:
        renumber(lanes, ids.assign(keys))
    return lanes


def build_lane_map(
    elements,
    pc_range,
    cfg: LaneConfig | None = None,
    styles=None,
    forward=NUSCENES_LIDAR_FORWARD,
    output_from_model=None,
    ids: LaneIds | None = None,
) -> LaneMap:
    """Lanes and drivable grid of ``elements`` (model frame) in the output frame
    (``output_from_model`` 4x4, None = the model frame); each part only when enabled."""
    cfg = (cfg or LaneConfig()).check()
    lanes = derive_lanes(elements, cfg, styles, forward, ids) if cfg.enable_lanes else []
    if output_from_model is not None:
        lanes = [moved_lane(lane, output_from_model) for lane in lanes]
    grid = drivable_grid(elements, pc_range, cfg, output_from_model) if cfg.enable_drivable else None
    return LaneMap(lanes, grid)
