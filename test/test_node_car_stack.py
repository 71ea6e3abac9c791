"""The node on a real car's ROS 2 stack, end to end through real DDS (node started through
the ament index like ``ros2 run``; camera driver, map listener and parameter client processes):

* ``-r __ns:=/perception`` moves every input and output; a nuScenes-converted stream (P = [K|0],
  D = 0) with no lidar_top on tf and no rig file gives /perception/map/elements in ``odom``, with
  the observed area; describe_parameters gives each parameter its own name and type; a live
  ``score_threshold.<class>`` takes effect on the next output, a parameter read at configure is
  refused with the reason;
* raw Bayer images through a lens distortion with ``camera_model: raw`` give the map of the
  undistorted images; a lidar frame on tf away from the model's is said once (log + diagnostics);
  with only ``map`` on tf, the default ``odom`` compensation is off and diagnostics say so.
"""

import signal
import time

import cv2
import numpy as np
import pytest
import torch

from maptr_ros.geometry import transform_points
from maptr_ros.pipeline import MapPipeline
from maptr_ros.testing.frames import frame_image, make_rig, stamp_ns
from maptr_ros.testing.launch import TINY_CLASSES, lifecycle, map_node_params, params

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE = 12.0
SPEED = 5.0  # driver_camera's ego speed along x of its fixed frame (m/s)
CLASSES = list(TINY_CLASSES)  # the test model's, in its order
NS = "/perception"


def frame_of(stamp):
    return int(round((stamp - stamp_ns(0, RATE)) * RATE / 1e9))


def elements(procs):
    return [r for r in procs.records("listener") if r["topic"] == "elements"]


def expected_points(model_file, images, rig):
    """The pipeline's elements (lidar frame) on ``images`` with the rig's calibration."""
    pipe = MapPipeline(model_file, score_threshold=0.0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the node runs
    try:
        return pipe.run(images, rig.calib()).elements
    finally:
        torch.set_num_threads(threads)


def lidar_to_base_ground(rig):
    t = rig.lidar2ego.copy()
    t[2, 3] = 0.0  # 2-D outputs on the ground plane
    return t


@pytest.mark.timeout(240)
def test_namespaced_node_on_a_nuscenes_converted_stream_without_lidar_tf(procs, model_file, ros_env):
    procs.start_node(*map_node_params(model_file, "output_frame:=odom"), "-r", f"__ns:={NS}")
    procs.start_listener("--points", "--ns", NS)
    procs.start_publisher("--ns", NS, "--compressed", helper="driver_camera")
    procs.wait_for(lambda: len(elements(procs)) >= 3, 90, f"outputs on {NS}/map/elements")
    log = procs.log("node")
    assert f"publishing {NS}/map/elements and {NS}/map/markers in 'odom'" in log, log
    assert f"{NS}/cam_front/image_raw/compressed" in log
    assert lifecycle(ros_env, "get", node=f"{NS[1:]}/map_node") == [{"step": "get", "state": "active"}]

    # parameters: each descriptor its own name and type
    described = {d["describe"]: d for d in params(ros_env, f"{NS}/map_node", "describe", *DESCRIBED)}
    assert {n: d["type"] for n, d in described.items()} == DESCRIBED
    assert "read at configure" in described["cameras"]["additional_constraints"]
    assert described["score_threshold.divider"]["additional_constraints"] == ""

    # outputs: odom frame, the pipeline's elements on the same JPEGs moved by the ego pose
    rig, cams = make_rig()
    rec = elements(procs)[0]
    assert rec["frame_id"] == "odom" and rec["class_names"] == CLASSES
    i = frame_of(rec["stamp_ns"])
    images = [
        cv2.imdecode(
            cv2.imencode(".jpg", frame_image(k, i, rig.width, rig.height), [cv2.IMWRITE_JPEG_QUALITY, 90])[1],
            cv2.IMREAD_COLOR,
        )
        for k in range(len(cams))
    ]
    ego = np.eye(4)
    ego[0, 3] = SPEED * i / RATE
    lidar2odom = ego @ lidar_to_base_ground(rig)
    expected = expected_points(model_file, images, rig)
    assert [e.class_id for e in expected] == rec["class_ids"]
    for e, pts in zip(expected, rec["points"]):
        np.testing.assert_allclose(transform_points(lidar2odom, e.points), pts, atol=2e-2)
    corners = np.array([[-15.0, -30.0, 0.0], [15.0, -30.0, 0.0], [15.0, 30.0, 0.0], [-15.0, 30.0, 0.0]])
    np.testing.assert_allclose(rec["observed_area"], transform_points(lidar2odom, corners), atol=1e-3)

    # a live threshold applies to the next output; a parameter read at configure is refused
    assert any(0 in r["class_ids"] for r in elements(procs))
    (res,) = params(ros_env, f"{NS}/map_node", "set", "score_threshold.divider:=1.0")
    assert res == {"set": "score_threshold.divider", "successful": True, "reason": ""}
    t_set = time.time()
    procs.wait_for(
        lambda: len([r for r in elements(procs) if r["t"] > t_set]) >= 3, 60, "outputs after the change"
    )
    after = [r for r in elements(procs) if r["t"] > t_set]
    assert all(0 not in r["class_ids"] for r in after[1:]), [r["class_ids"] for r in after]
    assert all(r["class_ids"] for r in after)  # the other classes still come
    refused = params(
        ros_env,
        f"{NS}/map_node",
        "set",
        "cameras:=[a, b]",
        "score_threshold.boundary:=1.5",
        "max_elements:=5",
    )
    assert [r["successful"] for r in refused] == [False, False, True]
    assert "parameter 'cameras' is read at configure and the node is active" in refused[0]["reason"]
    assert "out of range" in refused[1]["reason"]  # rclpy checks the descriptor's range first
    procs.wait_for(
        lambda: any(len(r["class_ids"]) <= 5 and r["t"] > time.time() - 2 for r in elements(procs)),
        30,
        "max_elements applied",
    )
    assert procs.stop("node", signal.SIGINT) == 0, procs.log("node")
    assert "lidar_top" not in procs.log("node")  # no lidar frame needed, none complained about


DESCRIBED = {"cameras": 9, "lidar_pose": 8, "score_threshold.divider": 3, "max_elements": 2, "autostart": 1}
"""parameter -> rcl_interfaces ParameterType (string array, double array, double, integer, bool)."""


@pytest.mark.timeout(240)
def test_raw_distorted_bayer_cameras_give_the_undistorted_map(procs, model_file):
    procs.start_node(*map_node_params(model_file, "compressed:=false", "camera_model:=raw"))
    procs.start_listener("--points")
    # a lidar frame 0.3 m above the model's pose; only map -> base_link on /tf
    procs.start_publisher(
        *("--encoding", "bayer_rggb8", "--distortion", "plumb_bob", "--lidar-z", "0.3", "--fixed", "map"),
        helper="driver_camera",
    )
    procs.wait_for(lambda: len(elements(procs)) >= 3, 120, "outputs from distorted bayer images")
    procs.wait_for(
        lambda: any(
            r["topic"] == "diagnostics" and "note/lidar_pose" in r["status"]["map_node: inputs"]
            for r in procs.records("listener")
        ),
        20,
        "the lidar disagreement on /diagnostics",
    )
    assert procs.stop("node", signal.SIGINT) == 0, procs.log("node")

    rig, cams = make_rig()
    for rec in elements(procs)[:2]:
        i = frame_of(rec["stamp_ns"])
        clean = [frame_image(k, i, rig.width, rig.height) for k in range(len(cams))]
        expected = expected_points(model_file, clean, rig)
        lidar2base = lidar_to_base_ground(rig)
        # each element of the node has one of the pipeline's on the clean images, same class, close
        # (scores near-tie under the random weights: the top-k order may swap two of them)
        gaps = [
            min(
                float(np.abs(transform_points(lidar2base, e.points) - np.array(pts)).max())
                for e in expected
                if e.class_id == c
            )
            for c, pts in zip(rec["class_ids"], rec["points"])
        ]
        assert len(gaps) == len(expected)
        assert np.mean(np.array(gaps) < 0.15) >= 0.9 and np.median(gaps) < 0.05, sorted(gaps)[-5:]
    log = procs.log("node")
    said = [line for line in log.splitlines() if "tf has base_link -> lidar_top" in line]
    assert len(said) == 1 and "0.300 m" in said[0] and "using the model's" in said[0], log
    diag = [r["status"] for r in procs.records("listener") if r["topic"] == "diagnostics"][-1]
    inputs = diag["map_node: inputs"]
    assert inputs["motion_compensation"] == "off: no transform odom -> base_link on /tf"
    assert "note/motion_compensation" in inputs and inputs["level"] == 1
    assert "distortion" not in " ".join(inputs)  # raw: D is used, not ignored


@pytest.mark.timeout(240)
def test_nav2_style_lifecycle_by_ids_in_a_namespace_with_a_reconfigure(procs, model_file, ros_env):
    """What nav2's lifecycle_manager does (autostart:=false, transitions by id through the node's
    change_state service; the node has no bond, so bond_timeout: 0), plus a parameter read at
    configure: refused while inactive, accepted once unconfigured, used by the next configure.
    The cameras send a distortion the (default) rectified camera model ignores: said once per
    camera in the log and on /diagnostics."""
    procs.start_node(*map_node_params(model_file, "autostart:=false"), "-r", f"__ns:={NS}")
    node = f"{NS[1:]}/map_node"
    configure, cleanup, activate = "id:1", "id:2", "id:3"  # lifecycle_msgs/Transition ids
    assert lifecycle(ros_env, configure, node=node) == [
        {"step": configure, "success": True, "state": "inactive"}
    ]
    (refused,) = params(ros_env, f"{NS}/map_node", "set", "output_frame:=odom")
    assert not refused["successful"] and "the node is inactive" in refused["reason"]
    assert [s["state"] for s in lifecycle(ros_env, cleanup, node=node)] == ["unconfigured"]
    (accepted,) = params(ros_env, f"{NS}/map_node", "set", "output_frame:=odom")
    assert accepted["successful"], accepted
    steps = lifecycle(ros_env, configure, activate, node=node)
    assert [(s["success"], s["state"]) for s in steps] == [(True, "inactive"), (True, "active")]
    procs.start_listener("--ns", NS)
    procs.start_publisher("--ns", NS, "--compressed", "--distortion", "plumb_bob", helper="driver_camera")
    procs.wait_for(lambda: len(elements(procs)) >= 2, 90, "outputs once active")
    assert {r["frame_id"] for r in elements(procs)} == {"odom"}  # the value set while unconfigured
    procs.wait_for(
        lambda: any(
            r["topic"] == "diagnostics" and "note/distortion/cam_front" in r["status"]["map_node: inputs"]
            for r in procs.records("listener")
        ),
        20,
        "the ignored distortion on /diagnostics",
    )
    assert procs.stop("node", signal.SIGTERM) == 0, procs.log("node")
    said = [line for line in procs.log("node").splitlines() if "camera_model is rectified" in line]
    assert len(said) == 6 and sum("cam_front:" in line for line in said) == 1, said
