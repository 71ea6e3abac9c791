"""The map node end to end through real DDS: ``maptr_ros``/``map_node`` resolved through the ament
index like ``ros2 run``, a camera publisher process and a map listener process (maptr_ros/testing/),
shared-memory transport on a domain of its own. A tiny model with random weights (score thresholds
0) makes every frame produce ``max_num`` elements."""

import signal
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from maptr_ros.geometry import transform_points
from maptr_ros.model import get_config
from maptr_ros.pipeline import MapPipeline
from maptr_ros.testing.frames import frame_image, make_rig, stamp_ns
from maptr_ros.testing.launch import TINY_CLASSES, lifecycle, map_node_params

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE = 12.0
CLASSES = list(TINY_CLASSES)  # the test model's, in its order


def frame_of(stamp):
    return int(round((stamp - stamp_ns(0, RATE)) * RATE / 1e9))


def last_diagnostics(procs):
    diags = [r["status"] for r in procs.records("listener") if r["topic"] == "diagnostics"]
    assert diags, "no /diagnostics received"
    return diags[-1]


def published_after(procs, frame):
    return [
        r for r in procs.records("listener") if r["topic"] == "elements" and frame_of(r["stamp_ns"]) >= frame
    ]


@pytest.mark.timeout(240)
def test_outputs_stamps_markers_match_pipeline_and_corrupt_jpeg(procs, model_file):
    procs.start_node(*map_node_params(model_file))
    procs.start_listener("--points")
    procs.start_publisher("--frames", "60", "--corrupt", "cam_front_left:30:41")
    procs.wait_for(lambda: len(procs.records("publisher")) >= 60, 90, "60 published frames")
    procs.wait_for(
        lambda: any(
            r["topic"] == "diagnostics"
            and int(r["status"]["map_node: faults"]["decode"]) > 0
            and published_after(procs, 45)
            for r in procs.records("listener")
        ),
        60,  # the last sets wait for inference, slow where torch has no SIMD kernels or the cores are busy
        "a counted decode fault, then outputs again",
    )
    assert procs.stop("node", signal.SIGINT) == 0, procs.log("node")

    sent = {r["stamp_ns"] for r in procs.records("publisher")}
    recs = procs.records("listener")
    elements = [r for r in recs if r["topic"] == "elements"]
    markers = [r for r in recs if r["topic"] == "markers"]
    assert len(elements) >= 3 and len(markers) >= 3
    for r in elements:
        assert r["stamp_ns"] in sent  # stamped with the input stamp
        assert r["frame_id"] == "base_link" and r["class_names"] == CLASSES
        assert r["model_name"] == "tiny_random"
        assert len(r["class_ids"]) == get_config("tiny").max_num
        assert all(0 <= c < 3 for c in r["class_ids"])
        assert r["names"] == [CLASSES[c] for c in r["class_ids"]]
        assert r["closed"] == [c == 1 for c in r["class_ids"]]
        assert set(r["n_points"]) == {20}
        assert not 30 <= frame_of(r["stamp_ns"]) <= 41  # corrupt sets were skipped
    element_stamps = {r["stamp_ns"] for r in elements}
    for m in markers:
        assert m["actions"][0] == 3 and set(m["actions"][1:]) == {0}  # DELETEALL, then ADD
        assert set(m["types"][1:]) == {4} and len(m["actions"]) == 41  # LINE_STRIP per element
        assert len(set(m["stamps_ns"])) == 1 and m["stamps_ns"][0] in element_stamps
        assert m["frame_ids"] == ["base_link"]
        assert {n for ns, n in zip(m["ns"][1:], m["n_points"][1:]) if ns == "ped_crossing"} <= {21}
    diag = last_diagnostics(procs)
    faults = diag["map_node: faults"]
    assert int(faults["decode"]) >= 1 and "cam_front_left" in faults["last/decode"]
    assert diag["map_node: faults"]["level"] == 1  # WARN
    assert 1 <= int(diag["map_node: inference"]["published"]) <= len(elements)  # reliable

    # The node's output equals the pipeline's on the same images (JPEG round trip included).
    rig, cams = make_rig()
    rec = elements[0]
    i = frame_of(rec["stamp_ns"])
    images = [
        cv2.imdecode(
            cv2.imencode(".jpg", frame_image(k, i, rig.width, rig.height), [cv2.IMWRITE_JPEG_QUALITY, 90])[1],
            cv2.IMREAD_COLOR,
        )
        for k in range(len(cams))
    ]
    pipe = MapPipeline(model_file, score_threshold=0.0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the node runs
    try:
        expected = pipe.run(images, rig.calib()).elements
    finally:
        torch.set_num_threads(threads)
    lidar2base_ground = rig.lidar2ego.copy()
    lidar2base_ground[2, 3] = 0.0  # 2-D outputs on the ground plane
    assert [e.class_id for e in expected] == rec["class_ids"]
    np.testing.assert_allclose([e.score for e in expected], rec["scores"], atol=1e-4)
    for e, pts in zip(expected, rec["points"]):
        np.testing.assert_allclose(transform_points(lidar2base_ground, e.points), pts, atol=2e-2)


@pytest.mark.timeout(150)
def test_faults_are_counted_and_the_node_keeps_running(procs, model_file):
    """Raw rgb8 input, cameras 8 ms apart (ego motion compensated through ``map``); a transform
    that appears late, a wrong encoding, a wrong size, a /tf gap (stale transforms) and a camera
    that stops. SIGTERM ends the node with code 0."""
    procs.start_node(
        *map_node_params(
            model_file, "compressed:=false", "tf_tolerance_s:=0.15", "tf_cache_s:=10", "fixed_frame:=map"
        )
    )  # an int for a float is fine; the publisher's /tf has map -> base_link (no odom)
    procs.start_listener()
    procs.start_publisher(
        "--raw",
        "rgb8",
        "--frames",
        "120",
        "--tf-from",
        "cam_back:24",
        "--bad-encoding",
        "cam_front_right:36:47",
        "--wrong-size",
        "cam_back_left:56:67",
        "--map-tf-gap",
        "80:93",
        "--stop",
        "cam_back_right:106",
        "--cam-offset-ms",
        "8",
    )

    def waiting_seen():
        return any(
            r["topic"] == "diagnostics"
            and "base_link -> cam_back" in r["status"]["map_node: inputs"]["waiting_for"]
            for r in procs.records("listener")
        )

    procs.wait_for(waiting_seen, 60, "diagnostics saying the node waits for cam_back's transform")
    procs.wait_for(lambda: len(procs.records("publisher")) >= 120, 60, "120 published frames")
    procs.wait_for(
        lambda: int(last_diagnostics(procs)["map_node: inputs"].get("missing/cam_back_right", 0)) > 0,
        60,
        "the stopped camera counted as missing",
    )
    assert procs.procs["node"].poll() is None, procs.log("node")
    assert procs.stop("node", signal.SIGTERM) == 0, procs.log("node")

    assert "waiting for" in procs.log("node") and "transform base_link -> cam_back" in procs.log("node")
    frames = sorted(frame_of(r["stamp_ns"]) for r in procs.records("listener") if r["topic"] == "elements")
    assert frames and frames[0] >= 24  # nothing before the transform came
    for lo, hi in [(24, 35), (48, 55), (68, 79), (94, 105)]:  # outputs between the faults
        assert any(lo <= f <= hi for f in frames), (lo, hi, frames)
    for lo, hi in [(36, 47), (56, 67)]:
        assert not any(lo <= f <= hi for f in frames), (lo, hi, frames)
    assert not any(f >= 106 for f in frames)  # incomplete sets are not run
    diag = last_diagnostics(procs)
    faults = diag["map_node: faults"]
    assert int(faults["decode"]) >= 1 and "16UC1" in faults["last/decode"]
    assert "cam_front_right" in faults["last/decode"]
    assert int(faults["wrong_size"]) >= 1 and "cam_back_left" in faults["last/wrong_size"]
    assert "160x90" in faults["last/wrong_size"]
    assert int(faults["stale_transform"]) >= 1 and "map -> base_link" in faults["last/stale_transform"]
    inputs = diag["map_node: inputs"]
    assert int(inputs["sets_incomplete"]) >= 1 and int(inputs["missing/cam_back_right"]) >= 1
    assert int(diag["map_node: inference"]["waiting"]) >= 1


@pytest.mark.timeout(90)
def test_no_inference_without_subscribers(procs, model_file):
    procs.start_node(*map_node_params(model_file))
    procs.start_listener("--diagnostics-only")
    procs.start_publisher("--frames", "1000")
    procs.wait_for(
        lambda: any(
            r["topic"] == "diagnostics" and int(r["status"]["map_node: inference"]["no_subscribers"]) >= 5
            for r in procs.records("listener")
        ),
        60,
        "skipped sets counted",
    )
    inference = last_diagnostics(procs)["map_node: inference"]
    assert inference["published"] == "0"
    assert inference["level"] == 0 and inference["message"].startswith("idle")  # by design, not a fault
    assert procs.stop("node", signal.SIGINT) == 0


@pytest.mark.parametrize(
    "args, message",
    [
        (["anchor_camera:=cam_nope"], "'anchor_camera' 'cam_nope' is not in 'cameras'"),
        (["model_file:=/nonexistent/model.pt"], "model file not found: /nonexistent/model.pt"),
        (
            ["cameras:=[cam_front, cam_back]", "anchor_camera:=cam_front"],
            "names 2 cameras but model 'tiny_random' expects 6",
        ),
        (["sync_slop_s:=fast"], "parameter 'sync_slop_s' must be a float, got 'fast'"),
        # values that used to break the node (refused by the descriptor's range at
        # declaration, or by NodeParams.validate) fail configure with the reason
        (
            ["tf_cache_s:=-1.0"],
            "configure failed: ValueError: parameter 'tf_cache_s' must be >= 0.0, got -1.0",
        ),
        (["max_elements:=-1"], "parameter 'max_elements' must be >= 0, got -1"),
        (["diagnostics_period_s:=0.0"], "parameter 'diagnostics_period_s' must be > 0.0, got 0.0"),
        # a topic name that ROS would refuse at activate is refused at configure with the reason
        (
            ["compressed:=false", "raw_image_topic:=image raw"],
            "configure failed: ValueError: parameter 'raw_image_topic' must be a relative topic name",
        ),
    ],
)
def test_bad_configuration_exits_1_with_a_clear_message(procs, model_file, args, message):
    procs.start_node(*map_node_params(model_file, *args))
    rc = procs.procs["node"].wait(timeout=60)
    assert rc == 1 and message in procs.log("node"), procs.log("node")


@pytest.mark.timeout(120)
def test_rig_stands_in_after_the_camera_info_wait_and_for_a_lidar_frame_not_on_tf(procs, model_file):
    """With a rig file, CameraInfo is waited for (camera_info_wait_s), then the rig stands
    in, said once in the log; the model's frame (no such frame on tf) is at the model's pose and an
    output frame other than base_link (map) is ready with map -> base_link alone."""
    rig_file = Path(__file__).resolve().parents[1] / "config" / "rig_nuscenes.yaml"
    procs.start_node(
        *map_node_params(
            model_file,
            f"rig_file:={rig_file}",
            "camera_info_topic:=no_camera_info",  # nobody publishes these
            "camera_info_wait_s:=1.5",
            "lidar_frame:=lidar_not_on_tf",
            "output_frame:=map",
        )
    )
    procs.start_listener()
    procs.start_publisher("--frames", "1000")
    procs.wait_for(lambda: len(published_after(procs, 0)) >= 3, 60, "outputs in map")
    assert procs.stop("node", signal.SIGINT) == 0, procs.log("node")
    log = procs.log("node")
    elements = [r for r in procs.records("listener") if r["topic"] == "elements"]
    assert {r["frame_id"] for r in elements} == {"map"}
    first_out = min(frame_of(r["stamp_ns"]) for r in elements)
    first_sent = min(frame_of(r["stamp_ns"]) for r in procs.records("publisher"))
    assert first_out - first_sent >= 1.5 * RATE - 2, (first_sent, first_out)  # waited for camera_info
    assert "waiting for camera_info of cam_front" in log
    stand_in = [line for line in log.splitlines() if "the rig file stands in for" in line]
    assert len(stand_in) == 1, log
    cams = ", ".join(f"camera_info of {c}" for c in make_rig()[1])
    assert stand_in[0].endswith(f"stands in for {cams}")  # the model's frame needs no tf


@pytest.mark.timeout(180)
def test_managed_lifecycle_without_autostart(procs, model_file, ros_env):
    """autostart:=false: nothing until configure (diagnostics) and activate (images, outputs);
    deactivate stops the outputs, cleanup + configure + activate runs again, shutdown finalizes
    and ends the process with 0."""
    procs.start_node(*map_node_params(model_file, "autostart:=false"))
    procs.start_listener()
    procs.start_publisher("--frames", "100000")  # waits for image subscribers
    assert lifecycle(ros_env, "get") == [{"step": "get", "state": "unconfigured"}]
    assert not procs.records("listener") and not procs.records("publisher")

    steps = lifecycle(ros_env, "configure")
    assert steps == [{"step": "configure", "success": True, "state": "inactive"}]
    procs.wait_for(
        lambda: any(r["topic"] == "diagnostics" for r in procs.records("listener")),
        30,
        "diagnostics once configured",
    )
    assert not procs.records("publisher")  # no image subscription while inactive

    assert lifecycle(ros_env, "activate")[0] == {"step": "activate", "success": True, "state": "active"}
    procs.wait_for(lambda: len(published_after(procs, 0)) >= 3, 60, "outputs once active")

    assert lifecycle(ros_env, "deactivate")[0]["state"] == "inactive"
    n_pub, n_out = len(procs.records("publisher")), len(published_after(procs, 0))
    n_diag = sum(r["topic"] == "diagnostics" for r in procs.records("listener"))
    # wait until images kept coming (3 more sets) and diagnostics still run (2 more): none was used
    procs.wait_for(lambda: len(procs.records("publisher")) >= n_pub + 3, 60, "images while inactive")
    procs.wait_for(
        lambda: sum(r["topic"] == "diagnostics" for r in procs.records("listener")) >= n_diag + 2,
        60,
        "diagnostics while inactive",
    )
    assert len(published_after(procs, 0)) <= n_out + 1  # at most the set in flight

    steps = lifecycle(ros_env, "cleanup", "configure", "activate")
    assert [(s["step"], s["success"], s["state"]) for s in steps] == [
        ("cleanup", True, "unconfigured"),
        ("configure", True, "inactive"),
        ("activate", True, "active"),
    ]
    n_out = len(published_after(procs, 0))
    procs.wait_for(
        lambda: len(published_after(procs, 0)) >= n_out + 3, 60, "outputs after a second configure + activate"
    )

    assert lifecycle(ros_env, "shutdown")[0] == {"step": "shutdown", "success": True, "state": "finalized"}
    assert procs.procs["node"].wait(timeout=30) == 0, procs.log("node")


@pytest.mark.timeout(90)
def test_failed_configure_leaves_the_node_unconfigured_and_alive(procs, model_file, ros_env):
    procs.start_node(*map_node_params(model_file, "autostart:=false", "model_file:=/nonexistent/model.pt"))
    steps = lifecycle(ros_env, "configure", "get")
    assert steps == [
        {"step": "configure", "success": False, "state": "unconfigured"},
        {"step": "get", "state": "unconfigured"},
    ]
    assert "configure failed" in procs.log("node")
    assert "model file not found: /nonexistent/model.pt" in procs.log("node")
    assert procs.procs["node"].poll() is None
    assert procs.stop("node", signal.SIGTERM) == 0, procs.log("node")
