"""Calibration for one frame set: intrinsics from CameraInfo, extrinsics from the transform buffer.

Where the inputs lack something, a rig YAML (``maptr_ros.data.rig.load_rig_yaml``, cameras matched
to the node's camera names case-insensitively) fills in: its intrinsics (rescaled to the incoming
image size) stand in for a missing CameraInfo and its ``cam2ego`` / ``lidar2ego`` for transforms
missing from ``/tf_static`` and ``/tf``. Ego motion between camera exposures is compensated through
the fixed frame (``map``) when it is on ``/tf``: camera(t_cam) -> map -> base_link(t_anchor).

Start-up: the rig's intrinsics stand in for a camera's CameraInfo only once ``camera_info_wait_s``
has passed since the first frame set (:meth:`CalibrationSource.start_camera_info_wait`) without one; the
lidar pose and the output transform follow the same lidar pose as :meth:`CalibrationSource.calib`
(tf, else the rig). :meth:`CalibrationSource.stand_ins` says what the rig fills in.
No ROS imports (messages are read by attribute).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from maptr_ros.calibration import Calibration, check_intrinsics
from maptr_ros.geometry import output_from_lidar
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, MAP_FRAME

from .tf_buffer import MissingTransformError, TransformBuffer


class WrongImageSizeError(ValueError):
    """An image whose size does not match its CameraInfo (or the rig)."""


class MissingCameraInfoError(LookupError):
    """No CameraInfo (and no rig intrinsics) for a camera."""


@dataclass
class CameraInfo:
    """What the node keeps of a ``sensor_msgs/CameraInfo``."""

    k: np.ndarray  # (3, 3)
    width: int
    height: int
    frame_id: str


def camera_info_from_msg(msg) -> CameraInfo:
    """``sensor_msgs/CameraInfo`` -> :class:`CameraInfo`; raises ValueError for an unusable K
    (:func:`maptr_ros.calibration.check_intrinsics` against the message's width and height)."""
    k = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
    check_intrinsics(k, int(msg.width), int(msg.height), f"camera_info '{msg.header.frame_id}'")
    return CameraInfo(k, int(msg.width), int(msg.height), msg.header.frame_id.lstrip("/"))


class CalibrationSource:
    """Collects CameraInfo per camera and answers calibration queries through a TransformBuffer.

    Args:
        cameras: camera names in model order.
        tf: the node's transform buffer.
        base_frame, lidar_frame, fixed_frame, output_frame: frame names.
        motion_compensation: compensate ego motion through ``fixed_frame`` when it is known.
        rig: optional ``maptr_ros.data.rig.Rig`` used where inputs lack data (its intrinsics are
            checked here: ValueError for an implausible K).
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
        fixed_frame=MAP_FRAME,
        output_frame=BASE_FRAME,
        motion_compensation=True,
        rig=None,
        ground_plane=True,
        camera_info_wait_s: float = 0.0,
        clock_ns=time.monotonic_ns,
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
        self.rig_k, self.rig_c2e, self.rig_size, self.rig_l2e = {}, {}, None, None
        if rig is not None:
            by_name = {n.lower(): i for i, n in enumerate(rig.cam_names)}
            for cam in self.cameras:
                if cam.lower() in by_name:
                    i = by_name[cam.lower()]
                    what = f"rig camera {rig.cam_names[i]}"
                    self.rig_k[cam] = check_intrinsics(rig.intrinsics[i], rig.width, rig.height, what)
                    self.rig_c2e[cam] = rig.cam2ego[i]
            self.rig_size = (rig.height, rig.width)
            self.rig_l2e = rig.lidar2ego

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
        if self.rig_l2e is None and not self.tf.can_transform(self.base, self.lidar):
            out.append(f"transform {self.base} -> {self.lidar}")
        for cam in self.cameras:
            if cam in self.rig_c2e:
                continue
            frame = self.camera_frame(cam, frames.get(cam, ""))
            if not self.tf.can_transform(self.base, frame):
                out.append(f"transform {self.base} -> {frame}")
        # the output transform goes through base_frame with the lidar pose of calib() (tf or rig)
        if self.output not in (self.base, self.lidar) and not self.tf.can_transform(self.output, self.base):
            out.append(f"transform {self.output} -> {self.base}")
        return out

    def stand_ins(self, image_frames: dict | None = None) -> list[str]:
        """What the rig fills in right now (e.g. ``camera_info of cam_back``,
        ``transform base_link -> lidar_top``), for one log line."""
        frames = image_frames or {}
        out = [f"camera_info of {c}" for c in self.cameras if c not in self.info and c in self.rig_k]
        if self.rig_l2e is not None and not self.tf.can_transform(self.base, self.lidar):
            out.append(f"transform {self.base} -> {self.lidar}")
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
                return info.k
            k = info.k.copy()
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
        compensate = (
            self.motion_compensation
            and self.tf.has_frame(self.fixed)
            and self.tf.has_frame(self.base)
            and self.tf.can_transform(self.fixed, self.base, None)
        )
        ks, c2e = [], []
        for cam in self.cameras:
            ks.append(self.intrinsics(cam, image_hw[cam], (reductions or {}).get(cam, 1)))
            frame = self.camera_frame(cam, image_frames.get(cam, ""))
            mount = self._static_or_rig(self.base, frame, self.rig_c2e.get(cam))
            if compensate and stamps_ns[cam] != stamp_ns:
                motion = self.tf.lookup_full(self.base, stamp_ns, self.base, stamps_ns[cam], self.fixed)
                mount = motion @ mount
            c2e.append(mount)
        l2e = self._static_or_rig(self.base, self.lidar, self.rig_l2e)
        output_from_ego = None
        if self.output not in (self.base, self.lidar):
            output_from_ego = self.tf.lookup(self.output, self.base, stamp_ns)
        out = output_from_lidar(l2e, output_from_ego, self.output == self.lidar, self.ground_plane)
        return Calibration(np.stack(ks), np.stack(c2e), l2e), out
