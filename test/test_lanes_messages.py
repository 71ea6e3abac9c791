"""Lanes <-> maptr_msgs/LaneArray and drivable grids <-> nav_msgs/OccupancyGrid, through the
serialised messages (rclpy's CDR serialisation, as on the wire)."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from maptr_msgs.msg import Lane as LaneMsg
from maptr_msgs.msg import LaneArray
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from rclpy.serialization import deserialize_message, serialize_message

from maptr_ros.elements import MapElement
from maptr_ros.geometry import transform_from_rotation, yaw_matrix
from maptr_ros.lanes import lane as L
from maptr_ros.lanes.config import LaneConfig
from maptr_ros.lanes.lane_map import build_lane_map
from maptr_ros.ros.lane_messages import grid_from_msg, grid_to_msg, lanes_from_msg, lanes_to_msg
from maptr_ros.vocabulary import CLASS_IDS


def _road():
    y = np.linspace(-30.0, 30.0, 20)
    xs, names = (-8.0, -3.5, 0.0, 3.5, 8.0), ("boundary", "divider", "divider", "divider", "boundary")
    return [
        MapElement.make(
            CLASS_IDS[n], np.stack([np.full_like(y, x), y], axis=1), 0.5 + 0.1 * k, instance_id=k + 1
        )
        for k, (n, x) in enumerate(zip(names, xs))
    ]


def _wire(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def test_lane_constants_match_the_message():
    m = LaneMsg()
    assert (m.KIND_UNKNOWN, m.KIND_DIVIDER, m.KIND_DIVIDER_DASHED) == (
        L.KIND_UNKNOWN,
        L.KIND_DIVIDER,
        L.KIND_DIVIDER_DASHED,
    )
    assert (m.KIND_DIVIDER_SOLID, m.KIND_DIVIDER_DOUBLE, m.KIND_BOUNDARY) == (
        L.KIND_DIVIDER_SOLID,
        L.KIND_DIVIDER_DOUBLE,
        L.KIND_BOUNDARY,
    )
    assert (m.CHANGE_UNKNOWN, m.CHANGE_ALLOWED, m.CHANGE_FORBIDDEN) == (
        L.CHANGE_UNKNOWN,
        L.CHANGE_ALLOWED,
        L.CHANGE_FORBIDDEN,
    )


def test_lanes_round_trip():
    out_from_model = transform_from_rotation(yaw_matrix(0.3), (2.0, -1.0, 0.5))
    styles = [None, "dashed", "double", "dashed", None]
    lanes = build_lane_map(
        _road(), (-15, -30, 15, 30), LaneConfig(), styles, output_from_model=out_from_model
    ).lanes
    lanes[0].successors, lanes[1].predecessors = [lanes[1].id], [lanes[0].id]  # graph links travel too
    lanes[2].left_border = np.zeros((0, 3))  # a side without border
    msg = _wire(lanes_to_msg(lanes, Time(sec=12, nanosec=34), "base_link", "tiny"))
    assert isinstance(msg, LaneArray)
    assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec, msg.model_name) == (
        "base_link",
        12,
        34,
        "tiny",
    )
    back = lanes_from_msg(msg)
    assert len(back) == len(lanes) == 4
    for a, b in zip(lanes, back):
        for name in ("centerline", "left_border", "right_border"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-9)
        assert b.width == pytest.approx(a.width, abs=1e-5) and b.confidence == pytest.approx(
            a.confidence, abs=1e-6
        )
        for name in (
            "id",
            "directed",
            "left_kind",
            "right_kind",
            "left_neighbor",
            "right_neighbor",
            "left_change",
            "right_change",
            "successors",
            "predecessors",
        ):
            assert getattr(b, name) == getattr(a, name), name
    assert {l.left_change for l in back} | {l.right_change for l in back} == {
        L.CHANGE_ALLOWED,
        L.CHANGE_FORBIDDEN,
    }


def test_grid_round_trip_and_metadata():
    out_from_model = transform_from_rotation(yaw_matrix(np.pi / 2), (4.0, 2.0, 0.0))
    grid = build_lane_map(
        _road(), (-15, -30, 15, 30), LaneConfig(resolution=0.5), output_from_model=out_from_model
    ).drivable
    msg = _wire(grid_to_msg(grid, Time(sec=5), "odom"))
    assert isinstance(msg, OccupancyGridMsg)
    info = msg.info
    assert (info.width, info.height, info.resolution) == (grid.frame.width, grid.frame.height, 0.5)
    assert (info.origin.position.x, info.origin.position.y, info.origin.orientation.w) == (
        grid.frame.origin_x,
        grid.frame.origin_y,
        1.0,
    )
    assert msg.header.frame_id == "odom" and info.map_load_time.sec == 5
    np.testing.assert_array_equal(grid_from_msg(msg), grid.data)
    assert set(np.unique(grid.data).tolist()) == {0, 100}  # the turned range covers its whole box

    # row-major from the origin: the cell holding output point (4, 2) + 20 m along the road
    # (model +y turns into output -x) is drivable, 12 m across it is not
    def cell(px, py):
        return grid_from_msg(msg)[
            int((py - info.origin.position.y) / 0.5), int((px - info.origin.position.x) / 0.5)
        ]

    assert cell(4.0 - 20.0, 2.0) == 0 and cell(4.0, 2.0 + 12.0) == 100


def test_grid_message_of_the_wrong_size_is_refused():
    msg = OccupancyGridMsg()
    msg.info.width, msg.info.height = 3, 2
    msg.data = [0, 0, 0]
    with pytest.raises(ValueError, match="holds 3 cells, its info says 3 x 2"):
        grid_from_msg(msg)


def test_viewer_configs_show_the_drivable_grid_and_lanes():
    import json
    from pathlib import Path

    import yaml

    root = Path(__file__).resolve().parents[1]
    rviz = yaml.safe_load((root / "config" / "map_node.rviz").read_text())
    grid = [d for d in rviz["Visualization Manager"]["Displays"] if d["Class"] == "rviz_default_plugins/Map"]
    assert len(grid) == 1 and grid[0]["Topic"]["Value"] == "/map/drivable"
    assert grid[0]["Topic"]["Durability Policy"] == "Transient Local"  # as the node publishes it
    fox = json.loads((root / "config" / "foxglove_layout.json").read_text())
    assert "/map/drivable" in fox["configById"]["3D!map"]["topics"]
    assert fox["configById"]["RawMessages!lanes"]["topicPath"] == "/map/lanes"
    assert "RawMessages!lanes" in json.dumps(fox["layout"])
