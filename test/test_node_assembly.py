"""The node and the offline replay build the same processing chain (maptr_ros.ros.assembly): the
same parameters from the same overrides, and equal pipeline, rig, calibration and sync settings.
The node is a real in-process MapNode taken through its configure transition."""

from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter

from maptr_ros.bag.demo_bag import write_demo_bag
from maptr_ros.bag.offline import build_offline
from maptr_ros.bag.replay_options import ReplayOptions
from maptr_ros.ros.assembly import SYNC_HISTORY_EXTRA, describe
from maptr_ros.ros.node_params import NodeParams

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]


def overrides(model_file):
    return [
        "torch_threads:=1",
        "score_threshold.default:=0.0",
        "score_threshold.divider:=0.2",
        "score_threshold.boundary:=0.4",
        "max_pending_sets:=4",
        "sync_slop_s:=0.05",
        "tf_tolerance_s:=0.2",
        "output_frame:=map",
        "motion_compensation:=false",
        "camera_info_wait_s:=1.5",
        "camera_model:=raw",
        "lidar_pose:=[0.9, 0.0, 1.8, 0.0, 0.0, -0.7071068, 0.7071068]",
        f"rig_file:={ROOT / 'config' / 'rig_nuscenes.yaml'}",
        f"model_file:={model_file}",
    ]


def test_node_and_offline_replay_build_equal_configurations(model_file, tmp_path):
    bag = tmp_path / "demo"
    write_demo_bag(bag, frames=2, image_scale=0.1, kind="crossing", progress=False)
    items = overrides(model_file)
    opt = ReplayOptions(node_params=items[:-1], model_file=str(model_file), progress=False)
    params, _, _, pipeline, inputs = build_offline(bag, opt)
    offline = describe(inputs.calib, inputs.sync, pipeline)

    expected = NodeParams().with_overrides(items)
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    from maptr_ros.ros.map_node import MapNode

    ros_overrides = [Parameter(k, value=v) for k, v in expected.ros_values().items()]
    node = MapNode(context=ctx, parameter_overrides=ros_overrides)
    try:
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.params == params == expected
        live = describe(node.calib, node.sync, node.pipeline)
    finally:
        node.release()
        node.destroy_node()
        rclpy.shutdown(context=ctx)

    assert live == offline
    # what the settings are (so that "equal" is not "equally empty")
    assert offline["frames"] == ("base_link", "lidar_top", "odom", "map")
    assert offline["camera_model"] == "raw"
    np.testing.assert_allclose(np.array(offline["lidar2ego"])[:3, 3], [0.9, 0.0, 1.8])
    assert offline["sync"]["max_pending"] == 4 and offline["sync"]["slop_ns"] == 50_000_000
    assert set(offline["sync"]["history"].values()) == {4 + SYNC_HISTORY_EXTRA}
    assert offline["camera_info_wait_ns"] == 1_500_000_000 and offline["tf_tolerance_ns"] == 200_000_000
    assert offline["motion_compensation"] is False and offline["ground_plane"] is True
    assert len(offline["rig_intrinsics"]) == 6
    assert offline["pipeline"]["thresholds"] == pytest.approx(
        [0.2, 0.3, 0.4]
    )  # ped_crossing keeps its own 0.3
    assert offline["pipeline"]["model"] == "tiny_random"
