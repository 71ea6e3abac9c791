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
    src = with_infos(CalibrationSource(CAMS, tf, fixed_frame="map"))
    assert src.compensation() == (True, "on (through map)")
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
    # REP 105 default odom: not on this tf, so no compensation (and it says why)
    src_odom = with_infos(CalibrationSource(CAMS, tf))
    assert src_odom.compensation() == (False, "off: no transform odom -> base_link on /tf")
    calib, _ = src_odom.calib(2 * S, stamps, HW, FRAMES)
    np.testing.assert_allclose(calib["cam2ego"], RIG.cam2ego, atol=1e-9)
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


def _info_msg(k, width, height, frame="cam_front"):
    from sensor_msgs.msg import CameraInfo as CameraInfoMsg

    msg = CameraInfoMsg(width=width, height=height)
    msg.k = [float(v) for v in np.asarray(k).ravel()]
    msg.header.frame_id = frame
    return msg


@pytest.mark.parametrize(
    "change, message",
    [
        ((0, 2, 10 * RIG.width), "principal point cx"),  # far outside the image
        ((1, 2, -RIG.height), "principal point cy"),
        ((0, 0, -5.0), "focal length <= 0"),
        ((1, 1, 0.0), "focal length <= 0"),
        ((2, 0, 0.1), "last row must be 0 0 1"),
        ((2, 2, 2.0), "last row must be 0 0 1"),
        ((0, 0, np.nan), "NaN or inf"),
        ((0, 0, 1e9), "horizontal field of view of 1.83e-05 deg over 320 px"),  # finite, absurd
        ((1, 1, 1e9), "is not a pixel aspect ratio"),
    ],
)
def test_implausible_intrinsics_are_rejected_from_camera_info_and_rig(change, message, tmp_path):
    from maptr_ros.data.rig import Rig, save_rig_yaml
    from maptr_ros.ros.calibration import camera_info_from_msg

    k = RIG.intrinsics[0].copy()
    k[change[0], change[1]] = change[2]
    with pytest.raises(ValueError, match=message):
        camera_info_from_msg(_info_msg(k, RIG.width, RIG.height))
    ks = RIG.intrinsics.copy()
    ks[2] = k
    path = tmp_path / "rig.yaml"
    save_rig_yaml(Rig(RIG.cam_names, ks, RIG.cam2ego, RIG.lidar2ego, RIG.width, RIG.height), path)
    with pytest.raises(ValueError, match=f"rig camera CAM_FRONT_LEFT.*{message}"):
        CalibrationSource(CAMS, TransformBuffer(), rig=load_rig_yaml(path))
    # a plausible K passes (size 0 = unknown: no principal point check)
    assert camera_info_from_msg(_info_msg(RIG.intrinsics[0], RIG.width, RIG.height)).width == RIG.width
    k_far = RIG.intrinsics[0].copy()
    k_far[0, 2] = 10 * RIG.width
    assert camera_info_from_msg(_info_msg(k_far, 0, 0)).k[0, 2] == 10 * RIG.width


def test_model_lidar_pose_makes_an_output_frame_ready_without_lidar_on_tf():
    """Issues 11/12: rig file, no lidar frame on tf, output_frame map: ready once map -> base_link
    is known; the model's frame sits at the model's pose (nuScenes lidar_top by default)."""
    rig = load_rig_yaml("config/rig_nuscenes.yaml")
    tf = TransformBuffer()
    for i in range(3):
        e = np.eye(4)
        e[0, 3] = i
        tf.set_transform("map", "base_link", e, i * S)
    src = CalibrationSource(CAMS, tf, output_frame="map", rig=rig)
    assert src.missing(FRAMES) == []
    calib, lidar2map = src.calib(S, dict.fromkeys(CAMS, S), HW, FRAMES)
    p = lidar2map @ np.array([0.0, 10.0, 0.0, 1.0])  # 10 m ahead of the lidar, on the ground
    np.testing.assert_allclose(p[:3], [1 + rig.lidar2ego[0, 3] + 10, 0, 0], atol=1e-6)
    assert not any("lidar" in item for item in src.stand_ins(FRAMES))
    bare = CalibrationSource(CAMS, TransformBuffer(), output_frame="map", rig=rig)
    assert bare.missing(FRAMES) == ["transform map -> base_link"]


def test_cars_without_a_lidar_frame_and_a_disagreeing_one():
    tf = rig_tf()
    tf.set_transform("base_link", "lidar_top", RIG.lidar2ego, static=True)
    src = with_infos(CalibrationSource(CAMS, tf))
    assert src.lidar_disagreement() is None  # tf agrees with the model's pose
    moved = RIG.lidar2ego.copy()
    moved[2, 3] += 0.3
    src = with_infos(CalibrationSource(CAMS, tf, lidar2ego=moved))
    note = src.lidar_disagreement()
    assert "base_link -> lidar_top" in note and "0.300 m and 0.00 deg" in note and "using the model's" in note
    calib, _ = src.calib(S, dict.fromkeys(CAMS, S), HW, FRAMES)
    np.testing.assert_allclose(calib.lidar2ego, moved)  # the model's pose, not tf's
    no_lidar = TransformBuffer()
    for k, c in enumerate(CAMS):
        no_lidar.set_transform("base_link", c, RIG.cam2ego[k], static=True)
    src = with_infos(CalibrationSource(CAMS, no_lidar))
    assert src.missing(FRAMES) == [] and src.lidar_disagreement() is None
    np.testing.assert_allclose(src.calib(S, dict.fromkeys(CAMS, S), HW, FRAMES)[0].lidar2ego, RIG.lidar2ego)


def _full_info_msg(k, p=None, d=(), r=None, model="plumb_bob"):
    msg = _info_msg(k, RIG.width, RIG.height)
    msg.p = [float(v) for v in (np.zeros((3, 4)) if p is None else np.asarray(p)).ravel()]
    msg.d = [float(v) for v in d]
    msg.r = [float(v) for v in (np.zeros((3, 3)) if r is None else np.asarray(r)).ravel()]
    msg.distortion_model = model
    return msg


def test_camera_info_k_for_raw_p_for_rectified_and_r():
    from maptr_ros.ros.calibration import camera_info_from_msg

    k = RIG.intrinsics[0]
    p = np.hstack([k * [[0.9], [0.9], [1]], np.zeros((3, 1))])  # rectified: another focal length
    info = camera_info_from_msg(_full_info_msg(k, p, d=(0.1, 0, 0, 0, 0)))
    np.testing.assert_allclose(info.rectified_k, p[:, :3])
    np.testing.assert_allclose(info.k, k)
    assert info.distorted and info.r is None
    zero_p = camera_info_from_msg(_full_info_msg(k))  # nuScenes-converted bags: P all zero
    np.testing.assert_allclose(zero_p.rectified_k, k)
    assert not zero_p.distorted
    src = CalibrationSource(CAMS, rig_tf())
    src.set_camera_info("cam_front", info)
    np.testing.assert_allclose(src.intrinsics("cam_front", (RIG.height, RIG.width)), p[:, :3])
    assert src.ignored_distortion() == ["cam_front"]
    assert CalibrationSource(CAMS, rig_tf(), camera_model="raw").ignored_distortion() == []
    # a rectification rotation turns the camera's mount: rectified -> camera = R^T
    from maptr_ros.geometry import yaw_matrix

    r = yaw_matrix(np.deg2rad(5.0))
    with_r = camera_info_from_msg(_full_info_msg(k, r=r))
    src = with_infos(CalibrationSource(CAMS, rig_tf()))
    src.set_camera_info("cam_front", with_r)
    calib, _ = src.calib(S, dict.fromkeys(CAMS, S), HW, FRAMES)
    np.testing.assert_allclose(calib.cam2ego[0][:3, :3], RIG.cam2ego[0][:3, :3] @ r.T, atol=1e-9)
    with pytest.raises(ValueError, match="R is not a rotation"):
        camera_info_from_msg(_full_info_msg(k, r=np.diag([1.0, 2.0, 1.0])))
    with pytest.raises(ValueError, match="P.*focal length"):
        camera_info_from_msg(_full_info_msg(k, p=np.hstack([-k, np.zeros((3, 1))])))


def test_camera_info_is_waited_for_before_the_rig_stands_in():
    rig = load_rig_yaml("config/rig_nuscenes.yaml")
    now = [0]
    src = CalibrationSource(CAMS, rig_tf(), rig=rig, camera_info_wait_s=2.0, clock_ns=lambda: now[0])
    everything = [f"camera_info of {c}" for c in CAMS]
    assert src.missing(FRAMES) == everything  # the wait has not started (no frame set yet)
    now[0] = 10 * S
    src.start_camera_info_wait()
    src.set_camera_info("cam_front", CameraInfo(RIG.intrinsics[0], RIG.width, RIG.height, "cam_front"))
    now[0] = 11 * S
    assert src.missing(FRAMES) == everything[1:]
    src.start_camera_info_wait()  # later calls do not restart it
    now[0] = 12 * S
    assert src.missing(FRAMES) == []
    assert src.stand_ins(FRAMES) == everything[1:]  # rig extrinsics unused: all on tf
    # explicit times (the offline replay's set stamps) and no wait at all
    src2 = CalibrationSource(CAMS, rig_tf(), rig=rig, camera_info_wait_s=0.5)
    src2.start_camera_info_wait(100 * S)
    assert src2.missing(FRAMES, now_ns=100 * S + S // 4) == everything
    assert src2.missing(FRAMES, now_ns=100 * S + S // 2) == []
    assert CalibrationSource(CAMS, rig_tf(), rig=rig).missing(FRAMES) == []


def test_field_of_view_bounds_pinhole_and_fisheye():
    """fx bounded by the image width: a pinhole K between 10 and 200 deg of horizontal field of
    view, an equidistant (fisheye) K by its own rule (W / fx radians, up to a full turn)."""
    from maptr_ros.calibration import check_intrinsics, horizontal_fov_deg
    from maptr_ros.ros.calibration import camera_info_from_msg

    assert horizontal_fov_deg(400.0, 800) == pytest.approx(90.0)
    assert horizontal_fov_deg(400.0, 800, "fisheye") == pytest.approx(np.degrees(2.0))
    k = np.array([[4000.0, 0, 400], [0, 4000.0, 225], [0, 0, 1]])  # 11.4 deg: a long lens
    assert check_intrinsics(k, 800, 450)[0, 0] == 4000.0
    k[0, 0] = k[1, 1] = 5000.0  # 9.1 deg
    with pytest.raises(ValueError, match=r"field of view of 9.15 deg over 800 px \(pinhole: 10 to 200"):
        check_intrinsics(k, 800, 450, "cam")
    assert check_intrinsics(k)[0, 0] == 5000.0  # no size known: no field of view to judge
    wide = np.array([[200.0, 0, 400], [0, 200.0, 225], [0, 0, 1]])  # fisheye: 229 deg
    msg = _info_msg(wide, 800, 450)
    msg.distortion_model, msg.d = "equidistant", [0.0, 0.0, 0.0, 0.0]
    assert camera_info_from_msg(msg).k[0, 0] == 200.0
    wide[0, 0] = wide[1, 1] = 100.0  # 458 deg: more than a turn
    msg.k = [float(v) for v in wide.ravel()]
    with pytest.raises(ValueError, match=r"camera_info 'cam_front': .*fisheye: 10 to 360 deg"):
        camera_info_from_msg(msg)
