"""TransformBuffer: static + timed transforms, interpolation, tree lookups, time travel, staleness."""

import numpy as np
import pytest

from maptr_ros.ros.tf_buffer import (
    MissingTransformError,
    StaleTransformError,
    TransformBuffer,
    make_transform,
    matrix_to_quat,
    quat_to_matrix,
)

S = 1_000_000_000


def yaw(deg, t=(0.0, 0.0, 0.0)):
    a = np.deg2rad(deg)
    return make_transform(t, (0.0, 0.0, np.sin(a / 2), np.cos(a / 2)))


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        r = quat_to_matrix(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(r)), r, atol=1e-9)


def test_static_chain_and_inverse():
    buf = TransformBuffer()
    base_lidar = yaw(-90, (0.94, 0.0, 1.84))
    base_cam = yaw(30, (1.5, 0.2, 1.6))
    buf.set_transform("base_link", "lidar_top", base_lidar, static=True)
    buf.set_transform("base_link", "cam_front", base_cam, static=True)
    np.testing.assert_allclose(buf.lookup("base_link", "lidar_top"), base_lidar, atol=1e-12)
    # sibling lookup goes through the common parent
    np.testing.assert_allclose(
        buf.lookup("lidar_top", "cam_front"), np.linalg.inv(base_lidar) @ base_cam, atol=1e-12
    )
    np.testing.assert_allclose(buf.lookup("cam_front", "base_link"), np.linalg.inv(base_cam), atol=1e-12)
    # a point 1 m ahead of the lidar's y axis is 1 m ahead of the ego (yaw -90: lidar y = ego x)
    p = buf.lookup("base_link", "lidar_top") @ np.array([0.0, 1.0, 0.0, 1.0])
    np.testing.assert_allclose(p[:3], [1.94, 0.0, 1.84], atol=1e-12)


def test_interpolation_and_staleness():
    buf = TransformBuffer(tolerance_s=0.05)
    buf.set_transform("map", "base_link", yaw(0, (0, 0, 0)), 10 * S)
    buf.set_transform("map", "base_link", yaw(90, (2, 0, 0)), 11 * S)
    mid = buf.lookup("map", "base_link", 10 * S + S // 2)
    np.testing.assert_allclose(mid[:3, 3], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(mid[:3, :3], yaw(45)[:3, :3], atol=1e-9)
    # within tolerance outside the history: nearest held
    np.testing.assert_allclose(buf.lookup("map", "base_link", 11 * S + S // 50)[:3, 3], [2, 0, 0])
    with pytest.raises(StaleTransformError, match="after the newest"):
        buf.lookup("map", "base_link", 12 * S)
    with pytest.raises(StaleTransformError, match="before the oldest"):
        buf.lookup("map", "base_link", 9 * S)
    with pytest.raises(MissingTransformError, match="unknown frame"):
        buf.lookup("map", "cam_back", 10 * S)


def test_time_travel_compensates_ego_motion():
    buf = TransformBuffer()
    buf.set_transform("base_link", "cam_front", yaw(0, (1, 0, 0)), static=True)
    buf.set_transform("map", "base_link", yaw(0, (0, 0, 0)), 0)
    buf.set_transform("map", "base_link", yaw(0, (10, 0, 0)), S)  # 10 m/s forward
    # camera exposed at 0.5 s, ego at 0.6 s: the camera sits 1 m behind its static mounting
    t = buf.lookup_full("base_link", S * 6 // 10, "cam_front", S // 2)
    np.testing.assert_allclose(t[:3, 3], [0.0, 0, 0], atol=1e-9)


def test_cache_is_bounded_and_reparenting_resets():
    buf = TransformBuffer(cache_s=1.0)
    for i in range(100):
        buf.set_transform("map", "base_link", np.eye(4), i * S // 10)
    with pytest.raises(StaleTransformError):
        buf.lookup("map", "base_link", 0)
    buf.set_transform("odom", "base_link", np.eye(4), static=True)
    assert buf.can_transform("odom", "base_link") and not buf.can_transform("map", "base_link")


def test_tf_message_and_invalid_entries():
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    good = TransformStamped()
    good.header.frame_id, good.child_frame_id = "base_link", "cam_front"
    good.header.stamp.sec = 3
    good.transform.translation.x = 1.5
    good.transform.rotation.w = 1.0
    bad = TransformStamped()  # zero quaternion, empty frames
    assert buf_add(TFMessage(transforms=[good, bad])) == 1


def buf_add(msg):
    buf = TransformBuffer()
    n = buf.add_tf_message(msg, static=True)
    assert buf.lookup("base_link", "cam_front")[0, 3] == 1.5
    return n


def test_invalid_transform_is_rejected():
    buf = TransformBuffer()
    with pytest.raises(ValueError, match="quaternion"):
        buf.set_transform_tq("a", "b", (0, 0, 0), (0, 0, 0, 0))
    with pytest.raises(ValueError, match="invalid transform"):
        buf.set_transform("a", "a", np.eye(4))
