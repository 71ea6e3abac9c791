"""Cameras as drivers publish them, through the node's FrameSetProcessor and a real (random) model:
raw images rendered through a known distortion (plumb_bob, rational_polynomial, equidistant) and
undistorted with ``camera_model: raw`` give the map of the undistorted images; a Bayer stream gives
the map of its bgr8 equivalent; the remap tables are cached per camera_info; the observed area."""

import dataclasses

import numpy as np
import pytest
import torch
from sensor_msgs.msg import Image

from maptr_ros.model import build_model, get_config
from maptr_ros.pipeline import MapPipeline
from maptr_ros.ros.calibration import CalibrationSource, CameraInfo
from maptr_ros.ros.convert import msg_observed_area, msg_to_elements
from maptr_ros.ros.diagnostics import NodeStats
from maptr_ros.ros.frame_processor import FrameSetProcessor
from maptr_ros.ros.image_codec import encode_raw_fields
from maptr_ros.ros.node_params import NodeParams
from maptr_ros.ros.tf_buffer import TransformBuffer
from maptr_ros.ros.undistort import Undistorter
from maptr_ros.testing.distortion import DISTORTIONS, distort, mosaic, raw_k
from maptr_ros.testing.frames import frame_image, make_rig

STAMP = 1_700_000_000_500_000_000


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    cfg = get_config("tiny")
    pipe = MapPipeline.from_model(build_model(cfg), cfg, score_threshold=0.0, name="rand")
    rig, cams = make_rig(0.5)  # 800x450
    tf = TransformBuffer()
    for k, c in enumerate(cams):
        tf.set_transform("base_link", c, rig.cam2ego[k], static=True)
    clean = [frame_image(k, 0, rig.width, rig.height) for k in range(len(cams))]
    return pipe, rig, cams, tf, clean


def run(setup, images, infos, params=None, encoding="bgr8"):
    """The processor's output for raw Image messages of ``images`` with ``infos`` per camera."""
    pipe, rig, cams, tf, _ = setup
    calib = CalibrationSource(cams, tf, camera_model=(params or NodeParams()).camera_model)
    for c, info in zip(cams, infos):
        calib.set_camera_info(c, info)
    faults = []
    proc = FrameSetProcessor(
        params or NodeParams(compressed=False, tracking=False),
        calib,
        pipe,
        NodeStats(cams),
        on_fault=lambda kind, msg: faults.append((kind, msg)),
    )
    try:
        msgs = {}
        for c, img in zip(cams, images):
            if encoding == "bgr8":
                m = Image(**encode_raw_fields(img, "bgr8"))
            else:
                m = Image(height=img.shape[0], width=img.shape[1], encoding=encoding, step=img.shape[1])
                m.data = img.tobytes()
            m.header.frame_id = c
            msgs[c] = m
        out = proc(STAMP, dict.fromkeys(cams, STAMP), msgs)
    finally:
        proc.close()
    assert faults == [], faults
    return out[0]


def pinhole_infos(rig, cams):
    return [CameraInfo(rig.intrinsics[k], rig.width, rig.height, c) for k, c in enumerate(cams)]


def assert_same_map(got, expected, atol_m):
    a, b = msg_to_elements(got), msg_to_elements(expected)
    assert [e.class_id for e in a] == [e.class_id for e in b]
    np.testing.assert_allclose([e.score for e in a], [e.score for e in b], atol=0.02)
    worst = max(float(np.abs(x.points - y.points).max()) for x, y in zip(a, b))
    assert worst < atol_m, worst


@pytest.mark.parametrize("model", sorted(DISTORTIONS))
def test_raw_distorted_cameras_give_the_map_of_the_undistorted_images(setup, model):
    pipe, rig, cams, tf, clean = setup
    expected = run(setup, clean, pinhole_infos(rig, cams))
    infos, raw = [], []
    for k, c in enumerate(cams):
        p = rig.intrinsics[k]
        kr = raw_k(p)
        raw.append(distort(clean[k], kr, DISTORTIONS[model], model, p))
        infos.append(CameraInfo(kr, rig.width, rig.height, c, DISTORTIONS[model], model, p))
    params = NodeParams(compressed=False, camera_model="raw", tracking=False)
    got = run(setup, raw, infos, params)
    assert_same_map(got, expected, atol_m=0.1)  # measured: 0.011 m
    # the same raw images taken as rectified (distortion ignored) are a different map
    as_rectified = run(setup, raw, infos, dataclasses.replace(params, camera_model="rectified"))
    a, b = msg_to_elements(as_rectified), msg_to_elements(expected)
    diff = [float(np.abs(x.points - y.points).max()) for x, y in zip(a, b) if x.class_id == y.class_id]
    assert not diff or max(diff) > 1.0 or [e.class_id for e in a] != [e.class_id for e in b]


def test_undistortion_recovers_the_pinhole_image(setup):
    _, rig, _, _, clean = setup
    p = rig.intrinsics[0]
    kr = raw_k(p)
    d = DISTORTIONS["plumb_bob"]
    raw = distort(clean[0], kr, d, "plumb_bob", p)
    info = CameraInfo(kr, rig.width, rig.height, "cam_front", d, "plumb_bob", p)
    und = Undistorter()
    back = und("cam_front", info, raw)
    h, w = back.shape[:2]
    inner = (slice(h // 8, -h // 8), slice(w // 8, -w // 8))
    assert np.abs(back[inner].astype(int) - clean[0][inner]).mean() < 6
    assert np.abs(raw[inner].astype(int) - clean[0][inner]).mean() > 8  # the distortion is visible
    # tables cached per camera_info, rebuilt when it changes; nothing to do without distortion
    und("cam_front", info, raw)
    assert und.builds == 1
    und("cam_front", dataclasses.replace(info, d=(-0.1, 0.0, 0.0, 0.0, 0.0)), raw)
    assert und.builds == 2
    plain = CameraInfo(p, rig.width, rig.height, "cam_front", (0.0,) * 5, "plumb_bob", p)
    assert und("cam_front", plain, raw) is raw
    with pytest.raises(ValueError, match="cam_front: distortion model 'kannala' is not supported"):
        und("cam_front", dataclasses.replace(info, distortion_model="kannala"), raw)


def test_a_bayer_stream_gives_the_map_of_its_bgr8_equivalent(setup):
    _, rig, cams, _, clean = setup
    infos = pinhole_infos(rig, cams)
    expected = run(setup, clean, infos)
    got = run(setup, [mosaic(img, "bayer_rggb8") for img in clean], infos, encoding="bayer_rggb8")
    assert_same_map(got, expected, atol_m=0.1)  # measured: 0.010 m


def test_observed_area_is_the_perception_range_in_the_output_frame(setup):
    pipe, rig, cams, _, clean = setup
    msg = run(setup, clean, pinhole_infos(rig, cams))
    area = msg_observed_area(msg)
    x0, y0, _, x1, y1, _ = pipe.cfg.pc_range
    l2e = rig.lidar2ego  # lidar_top: x right, y forward -> base_link: x forward, y left
    corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
    expected = corners @ l2e[:3, :3].T + [l2e[0, 3], l2e[1, 3], 0.0]  # on the ground
    np.testing.assert_allclose(area, expected, atol=1e-4)
    # counter-clockwise seen from above (positive shoelace area) and 30 m x 60 m
    xs, ys = area[:, 0], area[:, 1]
    shoelace = 0.5 * float(np.sum(xs * np.roll(ys, -1) - np.roll(xs, -1) * ys))
    assert shoelace == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-4)
