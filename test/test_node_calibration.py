"""CalibrationSource: CameraInfo + transforms -> calib, rig fallback, motion compensation, faults."""

import numpy as np
import pytest

from maptr_ros.data.rig import load_rig_yaml, nuscenes_rig
from maptr_ros.ros.calibration import (
    CalibrationSource,
    CameraInfo,
    MissingCameraInfoError,
    WrongImageSizeError,
)
from maptr_ros.ros.tf_buffer import MissingTransformError, StaleTransformError, TransformBuffer

S = 1_000_000_000
RIG = nuscenes_rig().scaled(0.2)
CAMS = [n.lower() for n in RIG.cam_names]
HW = dict.fromkeys(CAMS, (RIG.height, RIG.width))
FRAMES = {c: c for c in CAMS}


def rig_tf(with_cams=True):
    tf = TransformBuffer(tolerance_s=0.05)
    tf.set_transform("base_link", "lidar_top", RIG.lidar2ego, static=True)
    if with_cams:
        for k, c in enumerate(CAMS):
            tf.set_transform("base_link", c, RIG.cam2ego[k], static=True)
    return tf


def with_infos(src):
    for k, c in enumerate(CAMS):
        src.set_camera_info(c, CameraInfo(RIG.intrinsics[k], RIG.width, RIG.height, c))
    return src


def test_static_calibration_matches_the_rig():
    src = with_infos(CalibrationSource(CAMS, rig_tf()))
    assert src.missing(FRAMES) == []
    calib, lidar2out = src.calib(S, dict.fromkeys(CAMS, S), HW, FRAMES)
    np.testing.assert_allclose(calib["intrinsics"], RIG.intrinsics)
    np.testing.assert_allclose(calib["cam2ego"], RIG.cam2ego, atol=1e-9)
    np.testing.assert_allclose(calib["lidar2ego"], RIG.lidar2ego, atol=1e-9)
    # 2-D outputs (z_lidar = 0) land on the ground: a point 10 m ahead of the lidar
    p = lidar2out @ np.array([0.0, 10.0, 0.0, 1.0])
    np.testing.assert_allclose(p[:3], [RIG.lidar2ego[0, 3] + 10, 0, 0], atol=1e-9)


def test_waiting_list_and_wrong_size():
    src = CalibrationSource(CAMS, rig_tf(with_cams=False))
    missing = src.missing(FRAMES)
    assert "camera_info of cam_back" in missing and "transform base_link -> cam_back" in missing
    with_infos(src)
    with pytest.raises(WrongImageSizeError, match="cam_front: image is 160x90 but camera_info says 320x180"):
        src.intrinsics("cam_front", (90, 160))


def test_rig_fills_in_missing_camera_info_and_extrinsics(tmp_path):
    rig = load_rig_yaml("config/rig_nuscenes.yaml")  # 1600x900, upper-case names
    tf = TransformBuffer()  # no transforms at all
    src = CalibrationSource(CAMS, tf, rig=rig)
    assert src.missing(FRAMES) == []
    calib, _ = src.calib(S, dict.fromkeys(CAMS, S), HW, FRAMES)
    np.testing.assert_allclose(calib["intrinsics"], RIG.intrinsics, atol=1e-6)  # rescaled K
    np.testing.assert_allclose(calib["cam2ego"], RIG.cam2ego, atol=1e-6)
    with pytest.raises(WrongImageSizeError, match="aspect"):
        src.intrinsics("cam_front", (300, 320))
    with pytest.raises(MissingCameraInfoError):
        CalibrationSource(["cam_x"], tf).intrinsics("cam_x", (10, 10))
    bare = CalibrationSource(["cam_x"], tf)
    bare.set_camera_info("cam_x", CameraInfo(RIG.intrinsics[0], 16, 9, "cam_x"))
    with pytest.raises(MissingTransformError, match="base_link <- cam_x"):
        bare.calib(S, {"cam_x": S}, {"cam_x": (9, 16)}, {})


def test_motion_compensation_through_map_and_stale_transforms():
    tf = rig_tf()
    for i in range(11):  # 10 m/s forward
        e = np.eye(4)
        e[0, 3] = i
        tf.set_transform("map", "base_link", e, i * S // 10)
    src = with_infos(CalibrationSource(CAMS, tf))
    stamps = dict.fromkeys(CAMS, S // 2)
    stamps["cam_back"] = S // 2 - S // 20  # exposed 50 ms earlier
    calib, _ = src.calib(S // 2, stamps, HW, FRAMES)
    k = CAMS.index("cam_back")
    np.testing.assert_allclose(
        calib["cam2ego"][k][:3, 3] - RIG.cam2ego[k][:3, 3], [-0.5, 0, 0], atol=1e-9
    )  # 0.5 m behind its mount
    np.testing.assert_allclose(calib["cam2ego"][0], RIG.cam2ego[0], atol=1e-9)
    stamps = dict.fromkeys(CAMS, 2 * S)
    stamps["cam_back"] = 2 * S - S // 20
    with pytest.raises(StaleTransformError, match="map -> base_link"):
        src.calib(2 * S, stamps, HW, FRAMES)  # /tf ended at 1 s
    # output in map: the anchor's ego pose is applied
    src_map = with_infos(CalibrationSource(CAMS, tf, output_frame="map"))
    _, lidar2map = src_map.calib(S // 2, dict.fromkeys(CAMS, S // 2), HW, FRAMES)
    p = lidar2map @ np.array([0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(p[:3], [5 + RIG.lidar2ego[0, 3], 0, 0], atol=1e-9)


def test_intrinsics_of_reduced_images():
    src = with_infos(CalibrationSource(CAMS, rig_tf()))
    k = src.intrinsics("cam_front", (45, 80), reduction=4)
    np.testing.assert_allclose(k[:2], RIG.intrinsics[0][:2] / 4)
    with pytest.raises(WrongImageSizeError, match="at 1/2"):
        src.intrinsics("cam_front", (45, 80), reduction=2)
    assert src.full_size("cam_front") == (320, 180)
