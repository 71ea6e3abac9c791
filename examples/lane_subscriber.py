#!/usr/bin/env python3
"""A planner's view of map_node's planner-ready map: a small subscriber to copy and adapt.

    python examples/lane_subscriber.py [--frame odom] [--count N] [--ros-args -r __ns:=/perception]

Subscribes to ``map/lanes`` (``maptr_msgs/LaneArray``, reliable, volatile) and ``map/drivable``
(``nav_msgs/OccupancyGrid``, reliable, *transient local*: the last grid arrives at once, as nav2's
static layer expects), moves both into ``--frame`` with the transform at each message's own
stamp (tf2_ros where installed; otherwise the planar math on ``/tf`` and ``/tf_static`` below),
and prints per message: the ego lane (the lane whose centerline passes closest to the vehicle)
with its width, neighbours and lane-change states, and the drivable share of the 20 m ahead.
``--count N`` stops after N lane messages and N grids (0 = run until Ctrl-C).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np
import rclpy
from maptr_msgs.msg import Lane, LaneArray
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

CHANGE = {Lane.CHANGE_UNKNOWN: "unknown", Lane.CHANGE_ALLOWED: "allowed", Lane.CHANGE_FORBIDDEN: "forbidden"}
AHEAD_M = 20.0


def _matrix(t) -> np.ndarray:
    """4x4 of a geometry_msgs/Transform."""
    x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = t.translation.x, t.translation.y, t.translation.z
    return m


class SimpleTf:
    """Transforms from ``/tf`` and ``/tf_static`` without tf2: per child frame its parent and
    (stamp ns, 4x4) history; a lookup takes the nearest stamp of each edge (no interpolation)."""

    def __init__(self):
        self.edges: dict = {}  # child -> (parent, [(stamp_ns, T_parent_child)])

    def add(self, msg: TFMessage) -> None:
        for t in msg.transforms:
            ns = t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
            parent, hist = self.edges.setdefault(t.child_frame_id, (t.header.frame_id, []))
            hist.append((ns, _matrix(t.transform)))
            del hist[:-200]

    def _to_root(self, frame: str, ns: int) -> tuple:
        m, seen = np.eye(4), set()
        while frame in self.edges and frame not in seen:
            seen.add(frame)
            parent, hist = self.edges[frame]
            m = min(hist, key=lambda h: abs(h[0] - ns))[1] @ m
            frame = parent
        return frame, m

    def lookup(self, target: str, source: str, ns: int) -> np.ndarray | None:
        """T_target_source at ``ns`` (None: not connected)."""
        root_t, t = self._to_root(target, ns)
        root_s, s = self._to_root(source, ns)
        return np.linalg.inv(t) @ s if root_t == root_s else None


class LaneSubscriber(Node):
    def __init__(self, frame: str, count: int):
        super().__init__("lane_subscriber")
        self.frame, self.count, self.lanes_seen, self.grids_seen = frame, count, 0, 0
        try:
            import tf2_ros

            self.tf2 = tf2_ros.Buffer()
            self._listener = tf2_ros.TransformListener(self.tf2, self)
            self.tf = None
        except ImportError:
            self.tf2, self.tf = None, SimpleTf()
            static = QoSProfile(
                depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
            )
            self.create_subscription(TFMessage, "/tf", self.tf.add, 100)
            self.create_subscription(TFMessage, "/tf_static", self.tf.add, static)
        self.create_subscription(LaneArray, "map/lanes", self.on_lanes, 10)
        grid_qos = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        self.create_subscription(OccupancyGrid, "map/drivable", self.on_grid, grid_qos)

    def transform(self, header) -> np.ndarray | None:
        """T_frame_header.frame_id at the message's stamp (identity without --frame)."""
        if not self.frame or self.frame == header.frame_id:
            return np.eye(4)
        ns = header.stamp.sec * 10**9 + header.stamp.nanosec
        if self.tf2 is not None:
            try:
                t = self.tf2.lookup_transform(self.frame, header.frame_id, header.stamp)
            except Exception as exc:
                self.get_logger().warning(f"no transform {header.frame_id} -> {self.frame}: {exc}")
                return None
            return _matrix(t.transform)
        m = self.tf.lookup(self.frame, header.frame_id, ns)
        if m is None:
            self.get_logger().warning(f"no transform {header.frame_id} -> {self.frame} on /tf yet")
        return m

    def on_lanes(self, msg: LaneArray) -> None:
        m = self.transform(msg.header)
        if m is None:
            return
        self.lanes_seen += 1
        ego = None  # the lane passing closest to the vehicle (origin of the message frame)
        for lane in msg.lanes:
            pts = np.array([(p.x, p.y) for p in lane.centerline])
            d = float(np.min(np.hypot(pts[:, 0], pts[:, 1]))) if len(pts) else math.inf
            if ego is None or d < ego[0]:
                ego = (d, lane)
        text = f"{len(msg.lanes)} lanes in '{self.frame or msg.header.frame_id}'"
        if ego is not None:
            d, lane = ego
            first = np.array([lane.centerline[0].x, lane.centerline[0].y, lane.centerline[0].z, 1.0])
            x, y = (m @ first)[:2]
            text += (
                f"; ego lane {lane.id}: width {lane.width:.2f} m, {d:.1f} m from the vehicle, starts at "
                f"({x:.1f}, {y:.1f}), neighbours left {lane.left_neighbor_id} "
                f"({CHANGE.get(lane.left_change, '?')}) right {lane.right_neighbor_id} "
                f"({CHANGE.get(lane.right_change, '?')})"
            )
        print(f"lanes: {text}", flush=True)

    def on_grid(self, msg: OccupancyGrid) -> None:
        m = self.transform(msg.header)
        if m is None:
            return
        self.grids_seen += 1
        info = msg.info
        cells = np.asarray(msg.data, dtype=np.int8).reshape(info.height, info.width)
        res, ox, oy = info.resolution, info.origin.position.x, info.origin.position.y
        # cell centres in the grid's frame; "ahead" = the vehicle's x axis (REP 103 base_link)
        xs = ox + (np.arange(info.width) + 0.5) * res
        ys = oy + (np.arange(info.height) + 0.5) * res
        gx, gy = np.meshgrid(xs, ys)
        ahead = (gx > 0) & (gx < AHEAD_M) & (np.abs(gy) < 2.0) & (cells >= 0)
        share = float((cells[ahead] == 0).mean()) if ahead.any() else float("nan")
        corner = m @ np.array([ox, oy, 0.0, 1.0])
        print(
            f"drivable: {info.width}x{info.height} cells of {res:.2f} m, origin ({corner[0]:.1f}, "
            f"{corner[1]:.1f}) in '{self.frame or msg.header.frame_id}', "
            f"{100 * share:.0f} % drivable in the {AHEAD_M:.0f} m ahead",
            flush=True,
        )

    @property
    def done(self) -> bool:
        return self.count > 0 and self.lanes_seen >= self.count and self.grids_seen >= self.count


def main(argv=None) -> int:
    args = rclpy.utilities.remove_ros_args(sys.argv if argv is None else argv)[1:]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--frame", default="", help="frame to move the map into (default: the messages' own)")
    p.add_argument("--count", type=int, default=0, help="stop after this many lane messages and grids")
    a = p.parse_args(args)
    rclpy.init(args=argv)
    node = LaneSubscriber(a.frame, a.count)
    try:
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.2)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
