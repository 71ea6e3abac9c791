"""Calibration for one frame set: intrinsics from CameraInfo, extrinsics from the transform buffer.

Intrinsics (``sensor_msgs/CameraInfo``: K belongs to the raw, distorted image, the left 3x3 of P
to the rectified one): the model is given P's 3x3 (K where P is all zero, as nuScenes-converted
bags write it) in both camera models; with ``camera_model`` ``raw`` the images are undistorted
into P first (:mod:`maptr_ros.ros.undistort`), with ``rectified`` they are taken as they come and a
non-zero D is reported (:meth:`CalibrationSource.ignored_distortion`). A rectification rotation R
(stereo) turns the camera's mount: the image is in the rectified frame, camera -> rectified = R.

Where the inputs lack something, a rig YAML (``maptr_ros.data.rig.load_rig_yaml``, cameras matched
to the node's camera names case-insensitively) fills in: its intrinsics (rescaled to the incoming
image size) stand in for a missing CameraInfo and its ``cam2ego`` for camera transforms missing
from ``/tf_static`` and ``/tf``. Ego motion between camera exposures is compensated through the
fixed frame (REP 105 ``odom`` by default, ``map`` as an option) when it is on ``/tf``:
camera(t_cam) -> fixed -> base_link(t_anchor); :meth:`CalibrationSource.compensation` says whether
it is on and why not.

The model's own frame (nuScenes ``lidar_top``: x right, y forward) is a property of the model, not
of the car: its pose in ``base_link`` (``lidar2ego``) comes with the model file (or the
``lidar_pose`` parameter), so a car without that frame on tf needs only ``base_link`` and the
camera frames. A lidar frame of that name on tf is only compared with it
(:meth:`CalibrationSource.lidar_disagreement`).

Start-up: the rig's intrinsics stand in for a camera's CameraInfo only once ``camera_info_wait_s``
has passed since the first frame set (:meth:`CalibrationSource.start_camera_info_wait`) without
one. :meth:`CalibrationSource.stand_ins` says what the rig fills in.
No ROS imports (messages are read by attribute).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from maptr_ros.calibration import Calibration, check_intrinsics
from maptr_ros.geometry import invert_rigid, output_from_lidar, transform_from_rotation
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, ODOM_FRAME

from .tf_buffer import MissingTransformError, TransformBuffer


class WrongImageSizeError(ValueError):
    """An image whose size does not match its CameraInfo (or the rig)."""


class MissingCameraInfoError(LookupError):
    """No CameraInfo (and no rig intrinsics) for a camera."""


LIDAR_AGREE_M = 0.01
LIDAR_AGREE_DEG = 0.2
"""A lidar frame on tf within 1 cm and 0.2 degrees of the model's pose agrees with it."""


@dataclass
class CameraInfo:
    """What the node keeps of a ``sensor_msgs/CameraInfo``.

    Attributes:
        k: (3, 3) K of the raw (distorted) image.
        width, height, frame_id: as sent.
        d: distortion coefficients; distortion_model: their model name.
        p: (3, 3) left part of P (the rectified image's camera matrix), None where P is all zero.
        r: (3, 3) rectification rotation (camera -> rectified), None for identity / all zero.
    """

    k: np.ndarray
    width: int
    height: int
    frame_id: str
    d: tuple = ()
    distortion_model: str = ""
    p: np.ndarray | None = None
    r: np.ndarray | None = None

    @property
    def distorted(self) -> bool:
        return any(v != 0.0 for v in self.d)

    @property
    def rectified_k(self) -> np.ndarray:
        """(3, 3) camera matrix of the rectified image: P's, else K."""
        return self.k if self.p is None else self.p


def camera_info_from_msg(msg) -> CameraInfo:
    """``sensor_msgs/CameraInfo`` -> :class:`CameraInfo`; raises ValueError for an unusable K or
    P (:func:`maptr_ros.calibration.check_intrinsics` against the message's width and height), a
    non-finite D or an R that is not a rotation."""
    w, h = int(msg.width), int(msg.height)
    what = f"camera_info '{msg.header.frame_id}'"
    projection = "fisheye" if msg.distortion_model == "equidistant" else "pinhole"
    k = check_intrinsics(np.asarray(msg.k, dtype=np.float64).reshape(3, 3), w, h, what, projection)
    p = np.asarray(msg.p, dtype=np.float64).reshape(3, 4)[:, :3] if len(msg.p) == 12 else np.zeros((3, 3))
    p = None if not np.any(p) else check_intrinsics(np.array(p), w, h, f"{what} P")
    d = tuple(float(v) for v in msg.d)
    if not all(np.isfinite(d)):
        raise ValueError(f"{what}: D contains NaN or inf {list(d)}")
    r = np.asarray(msg.r, dtype=np.float64).reshape(3, 3) if len(msg.r) == 9 else np.zeros((3, 3))
    if not np.any(r) or np.allclose(r, np.eye(3)):
        r = None
    elif not (np.all(np.isfinite(r)) and np.allclose(r @ r.T, np.eye(3), atol=1e-4) and np.linalg.det(r) > 0):
        raise ValueError(f"{what}: R is not a rotation {np.round(r, 6).ravel().tolist()}")
    return CameraInfo(k, w, h, msg.header.frame_id.lstrip("/"), d, str(msg.distortion_model), p, r)


class CalibrationSource:
    """Collects CameraInfo per camera and answers calibration queries through a TransformBuffer.

    Args:
        cameras: camera names in model order.
        tf: the node's transform buffer.
        base_frame, lidar_frame, fixed_frame, output_frame: frame names.
        motion_compensation: compensate ego motion through ``fixed_frame`` when it is known.
        rig: optional ``maptr_ros.data.rig.Rig`` used where inputs lack data (its intrinsics are
            checked here: ValueError for an implausible K; its lidar2ego is not used).
        lidar2ego: (4, 4) pose of the model's frame in ``base_frame`` (the model file's).
        camera_model: ``rectified`` or ``raw`` (see the module docstring).
        ground_plane: move outputs from the lidar plane (z_lidar = 0, where 2-D models put them)
            down to the ego ground plane (z_base = 0) before the output transform.
        camera_info_wait_s: how long CameraInfo is waited for before the rig's intrinsics stand
            in (0: at once; without CameraInfo topics the node passes 0).
        clock_ns: the clock of that wait (default ``time.monotonic_ns``; offline: bag time).
    """

    def __init__(
        self,
        cameras,
        tf: TransformBuffer,
        base_frame=BASE_FRAME,
        lidar_frame=LIDAR_FRAME,
        fixed_frame=ODOM_FRAME,
        output_frame=BASE_FRAME,
        motion_compensation=True,
        rig=None,
        ground_plane=True,
        camera_info_wait_s: float = 0.0,
        clock_ns=time.monotonic_ns,
        lidar2ego=None,
        camera_model: str = "rectified",
    ):
        self.cameras = list(cameras)
        self.tf = tf
        self.base, self.lidar, self.fixed, self.output = base_frame, lidar_frame, fixed_frame, output_frame
        self.motion_compensation = motion_compensation
        self.ground_plane = ground_plane
        self.camera_info_wait_ns = int(camera_info_wait_s * 1e9)
        self.clock_ns = clock_ns
        self._wait_start_ns = None  # first readiness query
        self.info: dict = {}
        if lidar2ego is None:
            from maptr_ros.data.rig import nuscenes_rig

            lidar2ego = nuscenes_rig().lidar2ego
        self.lidar2ego = np.asarray(lidar2ego, dtype=np.float64)
        self.camera_model = camera_model
        self.rig_k, self.rig_c2e, self.rig_size = {}, {}, None
        if rig is not None:
            by_name = {n.lower(): i for i, n in enumerate(rig.cam_names)}
            for cam in self.cameras:
                if cam.lower() in by_name:
                    i = by_name[cam.lower()]
                    what = f"rig camera {rig.cam_names[i]}"
                    self.rig_k[cam] = check_intrinsics(rig.intrinsics[i], rig.width, rig.height, what)
                    self.rig_c2e[cam] = rig.cam2ego[i]
            self.rig_size = (rig.height, rig.width)

    def set_camera_info(self, camera: str, info: CameraInfo) -> None:
        self.info[camera] = info

    def camera_frame(self, camera: str, image_frame: str = "") -> str:
        info = self.info.get(camera)
        return (info.frame_id if info and info.frame_id else image_frame.lstrip("/")) or camera

    # ------------------------------------------------------------------ readiness
    def start_camera_info_wait(self, now_ns: int | None = None) -> None:
        """Start the wait for CameraInfo (the first frame set calls it; later calls do nothing)."""
        if self._wait_start_ns is None:
            self._wait_start_ns = self.clock_ns() if now_ns is None else int(now_ns)

    def rig_intrinsics_usable(self, now_ns: int | None = None) -> bool:
        """The rig may stand in for missing CameraInfo: ``camera_info_wait_s`` has passed since
        :meth:`start_camera_info_wait` (at once when the wait is 0)."""
        if self.camera_info_wait_ns <= 0:
            return True
        if self._wait_start_ns is None:
            return False
        now = self.clock_ns() if now_ns is None else int(now_ns)
        return now - self._wait_start_ns >= self.camera_info_wait_ns

    def missing(self, image_frames: dict | None = None, now_ns: int | None = None) -> list[str]:
        """What is still unknown before inference can run (empty = ready); ``now_ns``: the time
        of the camera_info wait (default: ``clock_ns()``)."""
        frames = image_frames or {}
        rig_ok = self.rig_intrinsics_usable(now_ns)
        out = []
        for cam in self.cameras:
            if cam not in self.info and not (cam in self.rig_k and rig_ok):
                out.append(f"camera_info of {cam}")
        for cam in self.cameras:
            if cam in self.rig_c2e:
                continue
            frame = self.camera_frame(cam, frames.get(cam, ""))
            if not self.tf.can_transform(self.base, frame):
                out.append(f"transform {self.base} -> {frame}")
        # the output transform goes through base_frame with the model's lidar pose
        if self.output not in (self.base, self.lidar) and not self.tf.can_transform(self.output, self.base):
            out.append(f"transform {self.output} -> {self.base}")
        return out

    def stand_ins(self, image_frames: dict | None = None) -> list[str]:
        """What the rig fills in right now (e.g. ``camera_info of cam_back``,
        ``transform base_link -> cam_back``), for one log line."""
        frames = image_frames or {}
        out = [f"camera_info of {c}" for c in self.cameras if c not in self.info and c in self.rig_k]
        for cam in self.cameras:
            frame = self.camera_frame(cam, frames.get(cam, ""))
            if cam in self.rig_c2e and not self.tf.can_transform(self.base, frame):
                out.append(f"transform {self.base} -> {frame}")
        return out

    # ------------------------------------------------------------------ per frame set
    def full_size(self, camera: str):
        """(W, H) of the camera's images as sent (CameraInfo, else the rig), None if unknown."""
        info = self.info.get(camera)
        if info is not None and info.width and info.height:
            return info.width, info.height
        if info is None and camera in self.rig_k:
            return self.rig_size[1], self.rig_size[0]
        return None

    def intrinsics(self, camera: str, image_hw, reduction: int = 1) -> np.ndarray:
        """K (3, 3) for an image of size ``image_hw`` decoded at 1/``reduction`` of the sent size;
        raises on a size mismatch."""
        h, w = image_hw
        info = self.info.get(camera)
        if info is not None:
            if (
                info.width
                and info.height
                and (-(-info.width // reduction), -(-info.height // reduction)) != (w, h)
            ):
                sent = f"{w}x{h}" if reduction == 1 else f"{w}x{h} at 1/{reduction}"
                raise WrongImageSizeError(
                    f"{camera}: image is {sent} but camera_info says {info.width}x{info.height}"
                )
            if reduction == 1:
                return info.rectified_k
            k = info.rectified_k.copy()
            k[:2] /= reduction
            return k
        if camera not in self.rig_k:
            raise MissingCameraInfoError(f"no camera_info for {camera}")
        rh, rw = self.rig_size
        s = w / rw
        if abs(h - rh * s) > 1.0:
            raise WrongImageSizeError(f"{camera}: image {w}x{h} does not have the rig's aspect ({rw}x{rh})")
        k = self.rig_k[camera].copy()
        k[:2] *= s
        return k

    def ignored_distortion(self) -> list[str]:
        """Cameras whose CameraInfo has a non-zero D while ``camera_model`` is ``rectified`` (their
        images are used as they come)."""
        if self.camera_model != "rectified":
            return []
        return [c for c in self.cameras if c in self.info and self.info[c].distorted]

    def compensation(self) -> tuple[bool, str]:
        """(on, why): whether ego motion between exposures is compensated through the fixed frame."""
        if not self.motion_compensation:
            return False, "off (motion_compensation is false)"
        if not (
            self.tf.has_frame(self.fixed)
            and self.tf.has_frame(self.base)
            and self.tf.can_transform(self.fixed, self.base, None)
        ):
            return False, f"off: no transform {self.fixed} -> {self.base} on /tf"
        return True, f"on (through {self.fixed})"

    def lidar_disagreement(self) -> str | None:
        """A line when tf has ``lidar_frame`` in ``base_frame`` away from the model's pose (more
        than :data:`LIDAR_AGREE_M` / :data:`LIDAR_AGREE_DEG`); None when it agrees or is absent."""
        if self.lidar == self.base or not self.tf.can_transform(self.base, self.lidar):
            return None
        try:
            on_tf = self.tf.lookup(self.base, self.lidar, None)
        except (MissingTransformError, ValueError):
            return None
        delta = invert_rigid(self.lidar2ego) @ on_tf
        dist = float(np.linalg.norm(delta[:3, 3]))
        angle = float(np.degrees(np.arccos(np.clip((np.trace(delta[:3, :3]) - 1) / 2, -1.0, 1.0))))
        if dist <= LIDAR_AGREE_M and angle <= LIDAR_AGREE_DEG:
            return None
        t = ", ".join(f"{v:.3f}" for v in on_tf[:3, 3])
        m = ", ".join(f"{v:.3f}" for v in self.lidar2ego[:3, 3])
        return (
            f"tf has {self.base} -> {self.lidar} at ({t}) m, {dist:.3f} m and {angle:.2f} deg from the "
            f"model's frame at ({m}) m; using the model's (lidar_pose)"
        )

    def _static_or_rig(self, target, source, rig_value):
        try:
            return self.tf.lookup(target, source, None)
        except MissingTransformError:
            if rig_value is None:
                raise
            return np.asarray(rig_value, dtype=np.float64)

    def calib(
        self,
        stamp_ns: int,
        stamps_ns: dict,
        image_hw: dict,
        image_frames: dict,
        reductions: dict | None = None,
    ) -> tuple:
        """Calibration for the pipeline and ``T_output_lidar``.

        Args:
            stamp_ns: the anchor stamp (ego time every camera is compensated to).
            stamps_ns, image_hw, image_frames: camera -> stamp, (H, W), header frame id.
            reductions: camera -> decode reduction of its image (default 1).

        Returns:
            (:class:`~maptr_ros.calibration.Calibration` (intrinsics (N,3,3), cam2ego (N,4,4),
            lidar2ego (4,4)), T_output_lidar (4,4))

        Raises:
            WrongImageSizeError, MissingCameraInfoError, MissingTransformError,
            StaleTransformError; ValueError for an implausible result.
        """
        compensate = self.compensation()[0]
        ks, c2e = [], []
        for cam in self.cameras:
            ks.append(self.intrinsics(cam, image_hw[cam], (reductions or {}).get(cam, 1)))
            frame = self.camera_frame(cam, image_frames.get(cam, ""))
            mount = self._static_or_rig(self.base, frame, self.rig_c2e.get(cam))
            info = self.info.get(cam)
            if info is not None and info.r is not None:  # the image is in the rectified frame
                mount = mount @ transform_from_rotation(info.r.T, np.zeros(3))
            if compensate and stamps_ns[cam] != stamp_ns:
                motion = self.tf.lookup_full(self.base, stamp_ns, self.base, stamps_ns[cam], self.fixed)
                mount = motion @ mount
            c2e.append(mount)
        l2e = self.lidar2ego
        output_from_ego = None
        if self.output not in (self.base, self.lidar):
            output_from_ego = self.tf.lookup(self.output, self.base, stamp_ns)
        out = output_from_lidar(l2e, output_from_ego, self.output == self.lidar, self.ground_plane)
        return Calibration(np.stack(ks), np.stack(c2e), l2e), out
