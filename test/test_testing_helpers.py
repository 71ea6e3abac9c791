"""The shared pieces of the ROS test helper processes (:mod:`maptr_ros.testing`), on real rclpy:
the paced frame loop, the helper node's life, the rig's messages."""

import json
import time

import numpy as np
import pytest
import rclpy
from lifecycle_msgs.srv import GetState
from sensor_msgs.msg import CompressedImage

from maptr_ros.geometry import quat_xyzw_to_matrix, yaw_matrix
from maptr_ros.testing.helper_node import call_service, helper_node
from maptr_ros.testing.paced import run_paced
from maptr_ros.testing.rig_topics import camera_info, create_rig_publishers, transform_msg

pytestmark = pytest.mark.ros


def test_run_paced_sends_every_frame_on_time_and_logs_it(tmp_path):
    log = tmp_path / "frames.jsonl"
    received, calls = [], []
    with helper_node("test_paced") as node:
        pubs = create_rig_publishers(node, ["cam_a", "cam_b"], compressed=True)
        assert [pubs.images[c].topic_name for c in ("cam_a", "cam_b")] == [
            "/cam_a/image_raw/compressed",
            "/cam_b/image_raw/compressed",
        ]
        assert pubs.infos["cam_a"].topic_name == "/cam_a/camera_info"
        for cam in ("cam_a", "cam_b"):
            node.create_subscription(
                CompressedImage,
                f"/{cam}/image_raw/compressed",
                lambda m: received.append(m.header.frame_id),
                10,
            )

        def send_frame(i):
            calls.append(("frame", i))
            for cam, pub in pubs.images.items():
                msg = CompressedImage(format="jpeg", data=b"\xff\xd8\xff")
                msg.header.frame_id = f"{cam}:{i}"
                pub.publish(msg)
            return {"i": i, "stamp_ns": 100 + i}

        t0 = time.monotonic()
        run_paced(
            node, pubs.images.values(), 5, 25.0, send_frame, str(log), start=lambda: calls.append("start")
        )
        elapsed = time.monotonic() - t0
        end = time.monotonic() + 10
        while len(received) < 10 and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    assert calls == ["start", *(("frame", i) for i in range(5))]
    assert elapsed >= 5 / 25.0 - 0.01  # the last frame's slot is waited out too
    assert sorted(received) == sorted(f"{c}:{i}" for c in ("cam_a", "cam_b") for i in range(5))
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert [(r["i"], r["stamp_ns"]) for r in records] == [(i, 100 + i) for i in range(5)]
    t = [r["t"] for r in records]
    assert t == sorted(t) and t[-1] - t[0] >= 4 / 25.0 - 0.01


def test_helper_node_ends_quietly_on_ctrl_c_or_raises_when_asked():
    with helper_node("test_quiet") as node:
        assert node.get_fully_qualified_name() == "/test_quiet"
        raise KeyboardInterrupt
    assert not rclpy.ok()  # shut down on the way out
    with pytest.raises(KeyboardInterrupt):
        with helper_node("test_loud", namespace="/perception", quiet_stop=False) as node:
            assert node.get_fully_qualified_name() == "/perception/test_loud"
            raise KeyboardInterrupt
    assert not rclpy.ok()


def test_call_service_names_a_missing_service():
    with helper_node("test_caller", quiet_stop=False) as node:
        client = node.create_client(GetState, "/nobody_here/get_state")
        with pytest.raises(SystemExit, match="service /nobody_here/get_state not available after 0.3 s"):
            call_service(node, client, GetState.Request(), 0.3)


def test_transform_and_camera_info_messages():
    m = np.eye(4)
    m[:3, :3] = yaw_matrix(0.3)
    m[:3, 3] = [1.0, -2.0, 0.5]
    ts = transform_msg("map", "base_link", m, _zero_stamp())
    r = ts.transform.rotation
    np.testing.assert_allclose(quat_xyzw_to_matrix([r.x, r.y, r.z, r.w]), m[:3, :3], atol=1e-12)
    assert (ts.header.frame_id, ts.child_frame_id) == ("map", "base_link")
    assert [ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z] == [
        1,
        -2,
        0.5,
    ]
    r2 = transform_msg("map", "base_link", m, _zero_stamp(), quat_scale=0.58).transform.rotation
    assert np.linalg.norm([r2.x, r2.y, r2.z, r2.w]) == pytest.approx(0.58)
    k = np.array([[100.0, 0, 50], [0, 100, 40], [0, 0, 1]])
    info = camera_info(100, 80, k)
    assert info.p.reshape(3, 4)[:, :3].tolist() == k.tolist() and list(info.p.reshape(3, 4)[:, 3]) == [
        0,
        0,
        0,
    ]
    assert info.distortion_model == "plumb_bob" and list(info.d) == [0.0] * 5
    p = k.copy()
    p[0, 0] = 90.0
    info = camera_info(100, 80, k, p, (0.1, 0.0, 0.0, 0.0), "equidistant")
    assert info.k.reshape(3, 3)[0, 0] == 100.0 and info.p.reshape(3, 4)[0, 0] == 90.0
    assert info.distortion_model == "equidistant" and list(info.d) == [0.1, 0.0, 0.0, 0.0]


def _zero_stamp():
    from builtin_interfaces.msg import Time

    return Time(sec=0, nanosec=0)
