"""Lanes and drivable grids <-> ROS messages: ``maptr_msgs/LaneArray`` and ``nav_msgs/OccupancyGrid``.

Lanes are :class:`maptr_ros.lanes.lane.Lane` (points (N, 3) metres); grids are
:class:`maptr_ros.lanes.drivable.OccupancyGrid` (int8 cells, row-major from the origin, the
message's convention, so the array is copied as it is). Points are built from Python floats
(``ndarray.tolist()``), as for the element messages.
"""

from __future__ import annotations

import array

import numpy as np
from geometry_msgs.msg import Point, Pose
from maptr_msgs.msg import Lane as LaneMsg
from maptr_msgs.msg import LaneArray
from nav_msgs.msg import MapMetaData
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from std_msgs.msg import Header

from maptr_ros.lanes.drivable import OccupancyGrid
from maptr_ros.lanes.lane import Lane


def _points(arr) -> list:
    a = np.asarray(arr, dtype=np.float64).reshape(-1, 3)
    return [Point(x=x, y=y, z=z) for x, y, z in a.tolist()]


def _array(points) -> np.ndarray:
    return np.array([(p.x, p.y, p.z) for p in points], dtype=np.float64).reshape(-1, 3)


def lane_to_msg(lane: Lane) -> LaneMsg:
    """One lane -> ``maptr_msgs/Lane``."""
    return LaneMsg(
        id=int(lane.id),
        directed=bool(lane.directed),
        centerline=_points(lane.centerline),
        left_border=_points(lane.left_border),
        right_border=_points(lane.right_border),
        width=float(lane.width),
        left_kind=int(lane.left_kind),
        right_kind=int(lane.right_kind),
        confidence=float(lane.confidence),
        left_neighbor_id=int(lane.left_neighbor),
        right_neighbor_id=int(lane.right_neighbor),
        left_change=int(lane.left_change),
        right_change=int(lane.right_change),
        successor_ids=[int(s) for s in lane.successors],
        predecessor_ids=[int(p) for p in lane.predecessors],
    )


def lanes_to_msg(lanes, stamp, frame_id: str, model_name: str = "") -> LaneArray:
    """Lanes (in ``frame_id``) -> ``maptr_msgs/LaneArray`` (header stamp = the input stamp)."""
    return LaneArray(
        header=Header(stamp=stamp, frame_id=frame_id),
        model_name=model_name,
        lanes=[lane_to_msg(lane) for lane in lanes],
    )


def lane_from_msg(msg: LaneMsg) -> Lane:
    """``maptr_msgs/Lane`` -> a lane."""
    return Lane(
        id=int(msg.id),
        centerline=_array(msg.centerline),
        left_border=_array(msg.left_border),
        right_border=_array(msg.right_border),
        width=float(msg.width),
        left_kind=int(msg.left_kind),
        right_kind=int(msg.right_kind),
        confidence=float(msg.confidence),
        directed=bool(msg.directed),
        left_neighbor=int(msg.left_neighbor_id),
        right_neighbor=int(msg.right_neighbor_id),
        left_change=int(msg.left_change),
        right_change=int(msg.right_change),
        successors=[int(s) for s in msg.successor_ids],
        predecessors=[int(p) for p in msg.predecessor_ids],
    )


def lanes_from_msg(msg: LaneArray) -> list[Lane]:
    """``maptr_msgs/LaneArray`` -> its lanes."""
    return [lane_from_msg(m) for m in msg.lanes]


def grid_to_msg(grid: OccupancyGrid, stamp, frame_id: str) -> OccupancyGridMsg:
    """A drivable grid (in ``frame_id``) -> ``nav_msgs/OccupancyGrid`` (origin: cell (0, 0)'s corner,
    no rotation; ``map_load_time`` = the input stamp)."""
    f = grid.frame
    out = OccupancyGridMsg()
    out.header = Header(stamp=stamp, frame_id=frame_id)
    pose = Pose()
    pose.position.x, pose.position.y = float(f.origin_x), float(f.origin_y)
    pose.orientation.w = 1.0
    out.info = MapMetaData(
        map_load_time=stamp,
        resolution=float(f.resolution),
        width=int(f.width),
        height=int(f.height),
        origin=pose,
    )
    out.data = array.array("b", np.ascontiguousarray(grid.data, dtype=np.int8).tobytes())
    return out


def grid_from_msg(msg: OccupancyGridMsg) -> np.ndarray:
    """``nav_msgs/OccupancyGrid`` -> its cells (height, width) int8 (row 0 at the origin)."""
    h, w = int(msg.info.height), int(msg.info.width)
    data = np.frombuffer(bytes(array.array("b", msg.data)), dtype=np.int8)
    if data.size != h * w:
        raise ValueError(f"occupancy grid holds {data.size} cells, its info says {w} x {h}")
    return data.reshape(h, w).copy()


__all__ = [
    "grid_from_msg",
    "grid_to_msg",
    "lane_from_msg",
    "lane_to_msg",
    "lanes_from_msg",
    "lanes_to_msg",
]
