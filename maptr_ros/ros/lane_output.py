"""The planner-ready map of one frame set: ``map/lanes`` and ``map/drivable`` messages.

:class:`LaneOutput` holds one stream's :class:`~maptr_ros.lanes.ids.LaneIds` (lane ids stay with
the tracked borders) and turns the model-frame elements of a set (tracked when tracking is on)
into a ``maptr_msgs/LaneArray`` and a ``nav_msgs/OccupancyGrid`` in the output frame
(:func:`~maptr_ros.lanes.lane_map.build_lane_map`). The node and the offline replay both call it
through :class:`~.frame_processor.FrameSetProcessor`. With both parts off nothing is computed.
"""

from __future__ import annotations

from maptr_ros.lanes.ids import LaneIds
from maptr_ros.lanes.lane_map import build_lane_map, vehicle_forward

from .convert import ns_to_time
from .lane_messages import grid_to_msg, lanes_to_msg


class LaneOutput:
    """Lanes and drivable grid of a stream of frame sets.

    Args:
        pc_range: the model's perception range (x_min, y_min, z_min, x_max, y_max, z_max).
        lidar2ego: (4, 4) pose of the model frame in the ego frame (gives the forward direction).
        model_name: written into each ``LaneArray``.
    """

    def __init__(self, pc_range, lidar2ego, model_name: str = ""):
        self.pc_range = tuple(float(v) for v in pc_range)
        self.forward = vehicle_forward(lidar2ego)
        self.model_name = model_name
        self.ids = LaneIds()

    def __call__(self, cfg, elements, output_from_model, stamp_ns: int, frame_id: str) -> tuple:
        """(LaneArray or None, OccupancyGrid or None) of one set's ``elements`` (model frame),
        ``cfg`` a :class:`~maptr_ros.lanes.config.LaneConfig` (a disabled part: None);
        ``output_from_model`` (4, 4) moves them into ``frame_id``. Exceptions propagate."""
        if not (cfg.enable_lanes or cfg.enable_drivable):
            return None, None
        out = build_lane_map(
            elements,
            self.pc_range,
            cfg,
            forward=self.forward,
            output_from_model=output_from_model,
            ids=self.ids,
        )
        stamp = ns_to_time(stamp_ns)
        lanes = lanes_to_msg(out.lanes, stamp, frame_id, self.model_name) if cfg.enable_lanes else None
        grid = grid_to_msg(out.drivable, stamp, frame_id) if out.drivable is not None else None
        return lanes, grid

    def reset(self) -> None:
        """Forget the lane ids (a time jump restarted the tracks)."""
        self.ids = LaneIds()
