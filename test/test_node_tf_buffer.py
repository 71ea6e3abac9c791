"""TransformBuffer: static + timed transforms, interpolation, tree lookups, time travel, staleness."""

import numpy as np
import pytest

from maptr_ros.geometry import matrix_to_quat_xyzw, quat_xyzw_to_matrix, transform_from_quat_xyzw
from maptr_ros.ros.tf_buffer import MissingTransformError, StaleTransformError, TransformBuffer

S = 1_000_000_000


def yaw(deg, t=(0.0, 0.0, 0.0)):
    a = np.deg2rad(deg)
    return transform_from_quat_xyzw(t, (0.0, 0.0, np.sin(a / 2), np.cos(a / 2)))


def test_quaternion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        r = quat_xyzw_to_matrix(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(quat_xyzw_to_matrix(matrix_to_quat_xyzw(r)), r, atol=1e-9)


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


def ego_at(x):
    return yaw(0, (x, 0.0, 0.0))


def drive(buf, t0_s, t1_s, rate=10):
    """map -> base_link at ``rate`` Hz from t0 to t1 (x = t metres, 1 m/s)."""
    for i in range(int(round((t1_s - t0_s) * rate)) + 1):
        t = t0_s + i / rate
        buf.set_transform("map", "base_link", ego_at(t), int(round(t * S)))


def test_one_far_future_transform_does_not_evict_the_history():
    """Regression: one /tf stamped an hour ahead pruned every transform older than
    'newest - cache', so every later lookup was stale."""
    buf = TransformBuffer(cache_s=10.0, tolerance_s=0.1)
    drive(buf, 100.0, 101.0)
    buf.set_transform("map", "base_link", ego_at(9999.0), 3700 * S)
    np.testing.assert_allclose(buf.lookup("map", "base_link", 100_500_000_000)[:3, 3], [100.5, 0, 0])
    drive(buf, 101.1, 102.0)  # the stream goes on: the held transform was an outlier
    np.testing.assert_allclose(buf.lookup("map", "base_link", 101_950_000_000)[:3, 3], [101.95, 0, 0])
    with pytest.raises(StaleTransformError):
        buf.lookup("map", "base_link", 3700 * S)
    assert buf.stats.outliers == 1 and buf.stats.time_jumps == 0
    assert "map -> base_link: dropped one transform" in buf.stats.last_jump


def test_clock_step_back_replaces_the_history():
    buf = TransformBuffer(cache_s=10.0, tolerance_s=0.1)
    drive(buf, 100.0, 105.0)
    drive(buf, 50.0, 51.0)  # a bag played again from its start
    np.testing.assert_allclose(buf.lookup("map", "base_link", 50_500_000_000)[:3, 3], [50.5, 0, 0])
    np.testing.assert_allclose(buf.lookup("map", "base_link", 51 * S)[:3, 3], [51.0, 0, 0])
    with pytest.raises(StaleTransformError):  # the old timeline is gone
        buf.lookup("map", "base_link", 104 * S)
    assert buf.stats.time_jumps == 1 and "time jumped -55.000 s; history dropped" in buf.stats.last_jump


def test_forward_step_beyond_the_cache_is_followed():
    buf = TransformBuffer(cache_s=2.0, tolerance_s=0.1)
    drive(buf, 0.0, 1.0)
    drive(buf, 500.0, 501.0)
    np.testing.assert_allclose(buf.lookup("map", "base_link", 500_500_000_000)[:3, 3], [500.5, 0, 0])
    assert buf.stats.time_jumps == 1 and buf.stats.outliers == 0


def test_late_transforms_within_the_jump_bound_are_inserted():
    buf = TransformBuffer(cache_s=10.0, tolerance_s=0.01)
    drive(buf, 0.0, 2.0)
    buf.set_transform("map", "base_link", ego_at(1.55), 1_550_000_000)  # 0.45 s late: fine
    np.testing.assert_allclose(buf.lookup("map", "base_link", 1_550_000_000)[:3, 3], [1.55, 0, 0])
    assert buf.stats.time_jumps == 0 and buf.stats.outliers == 0


@pytest.mark.parametrize("norm", [0.58, 0.98, 1.02, 2.0, float("nan")])
def test_non_unit_quaternion_is_rejected_not_normalised(norm):
    """Regression: |q| = 0.58 was normalised silently (outputs 7 m off)."""
    buf = TransformBuffer()
    q = np.array([0.0, 0.0, np.sin(0.2), np.cos(0.2)]) * norm
    with pytest.raises(ValueError, match="non-unit quaternion"):
        buf.set_transform_tq("map", "base_link", (1.0, 0.0, 0.0), q, S)
    assert not buf.has_frame("base_link")
    unit = np.array([0.0, 0.0, np.sin(0.2), np.cos(0.2)])
    buf.set_transform_tq("map", "base_link", (1.0, 0.0, 0.0), unit * 1.001, S)  # rounding is fine
    np.testing.assert_allclose(buf.lookup("map", "base_link", S)[:3, :3], yaw(np.rad2deg(0.4))[:3, :3])


def test_tf_message_problems_name_the_reason():
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage

    ts = TransformStamped()
    ts.header.frame_id, ts.child_frame_id = "map", "base_link"
    ts.transform.rotation.z, ts.transform.rotation.w = 0.3, 0.5  # |q| = 0.58
    problems = []
    assert TransformBuffer().add_tf_message(TFMessage(transforms=[ts]), problems=problems) == 0
    assert problems == [
        "transform 'map' -> 'base_link' has a non-unit quaternion (|q| = 0.5831, accepted 1 +- 0.01)"
    ]
