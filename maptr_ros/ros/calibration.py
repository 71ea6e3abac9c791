"""Calibration for one frame set: intrinsics from CameraInfo, extrinsics from the transform buffer.

Where the inputs lack something, a rig YAML (``maptr_ros.data.rig.load_rig_yaml``, cameras matched
to the node's camera names case-insensitively) fills in: its intrinsics (rescaled to the incoming
image size) stand in for a missing CameraInfo and its ``cam2ego`` / ``lidar2ego`` for transforms
missing from ``/tf_static`` and ``/tf``. Ego motion between camera exposures is compensated through
the fixed frame (``map``) when it is on ``/tf``: camera(t_cam) -> map -> base_link(t_anchor).
No ROS imports (messages are read by attribute).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    """``sensor_msgs/CameraInfo`` -> :class:`CameraInfo`; raises ValueError for an unusable K."""
    k = np.asarray(msg.k, dtype=np.float64).reshape(3, 3)
    if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0 or k[2, 2] != 1:
        raise ValueError(f"camera_info '{msg.header.frame_id}' has an unusable K {k.ravel().tolist()}")
    return CameraInfo(k, int(msg.width), int(msg.height), msg.header.frame_id.lstrip("/"))


class CalibrationSource:
    """Collects CameraInfo per camera and answers calibration queries through a TransformBuffer.

    Args:
        cameras: camera names in model order.
        tf: the node's transform buffer.
        base_frame, lidar_frame, fixed_frame, output_frame: frame names.
        motion_compensation: compensate ego motion through ``fixed_frame`` when it is known.
        rig: optional ``maptr_ros.data.rig.Rig`` used where inputs lack data.
        ground_plane: move outputs from the lidar plane (z_lidar = 0, where 2-D models put them)
            down to the ego ground plane (z_base = 0) before the output transform.
    """

    def __init__(
        self,
        cameras,
        tf: TransformBuffer,
        base_frame="base_link",
        lidar_frame="lidar_top",
        fixed_frame="map",
        output_frame="base_link",
        motion_compensation=True,
        rig=None,
        ground_plane=True,
    ):
        self.cameras = list(cameras)
        self.tf = tf
        self.base, self.lidar, self.fixed, self.output = base_frame, lidar_frame, fixed_frame, output_frame
        self.motion_compensation = motion_compensation
        self.ground_plane = ground_plane
        self.info: dict = {}
        self.rig_k, self.rig_c2e, self.rig_size, self.rig_l2e = {}, {}, None, None
        if rig is not None:
            by_name = {n.lower(): i for i, n in enumerate(rig.cam_names)}
            for cam in self.cameras:
                if cam.lower() in by_name:
                    i = by_name[cam.lower()]
                    self.rig_k[cam], self.rig_c2e[cam] = rig.intrinsics[i], rig.cam2ego[i]
            self.rig_size = (rig.height, rig.width)
            self.rig_l2e = rig.lidar2ego

    def set_camera_info(self, camera: str, info: CameraInfo) -> None:
        self.info[camera] = info

    def camera_frame(self, camera: str, image_frame: str = "") -> str:
        info = self.info.get(camera)
        return (info.frame_id if info and info.frame_id else image_frame.lstrip("/")) or camera

    # ------------------------------------------------------------------ readiness
    def missing(self, image_frames: dict | None = None) -> list[str]:
        """What is still unknown before inference can run (empty = ready)."""
        frames = image_frames or {}
        out = []
        for cam in self.cameras:
            if cam not in self.info and cam not in self.rig_k:
                out.append(f"camera_info of {cam}")
        if self.rig_l2e is None and not self.tf.can_transform(self.base, self.lidar):
            out.append(f"transform {self.base} -> {self.lidar}")
        for cam in self.cameras:
            if cam in self.rig_c2e:
                continue
            frame = self.camera_frame(cam, frames.get(cam, ""))
            if not self.tf.can_transform(self.base, frame):
                out.append(f"transform {self.base} -> {frame}")
        if self.output not in (self.base, self.lidar) and not self.tf.can_transform(self.output, self.lidar):
            out.append(f"transform {self.output} -> {self.lidar}")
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
        """Calibration dict for the pipeline and ``T_output_lidar``.

        Args:
            stamp_ns: the anchor stamp (ego time every camera is compensated to).
            stamps_ns, image_hw, image_frames: camera -> stamp, (H, W), header frame id.
            reductions: camera -> decode reduction of its image (default 1).

        Returns:
            (dict(intrinsics (N,3,3), cam2ego (N,4,4), lidar2ego (4,4)), T_output_lidar (4,4))

        Raises:
            WrongImageSizeError, MissingCameraInfoError, MissingTransformError,
            StaleTransformError.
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
        if self.output == self.lidar:
            out = np.eye(4)
        elif self.output == self.base:
            out = l2e
        else:
            out = self.tf.lookup(self.output, self.base, stamp_ns) @ l2e
        if self.ground_plane:  # 2-D outputs lie on the lidar plane: drop them to z_ego = 0
            drop = np.eye(4)
            drop[2, 3] = -l2e[2, 3]
            out = out @ drop
        calib = dict(intrinsics=np.stack(ks), cam2ego=np.stack(c2e), lidar2ego=l2e)
        return calib, out
