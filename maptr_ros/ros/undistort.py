"""Undistortion of raw camera images (``camera_model: raw``): K and D of a CameraInfo -> P.

The remap tables (``cv2.initUndistortRectifyMap``, ``cv2.fisheye.initUndistortRectifyMap`` for
``equidistant``) are built once per camera and kept until its CameraInfo or the decoded image size
changes. The target camera matrix is P's left 3x3 (K where P is all zero) and the rectification
rotation R is applied, as ``image_proc``'s rectify does, so the undistorted image matches the
intrinsics :class:`~maptr_ros.ros.calibration.CalibrationSource` hands to the model. An image
decoded at 1/``reduction`` size uses K and P scaled by the same factor (distortion coefficients
act on normalised coordinates and do not change). An image without distortion, rotation or a
change of camera matrix is returned as it is. No ROS imports.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np

PINHOLE_MODELS = {"plumb_bob": 5, "rational_polynomial": 8}
"""Distortion models cv2.initUndistortRectifyMap takes -> how many coefficients it reads."""
FISHEYE_MODELS = {"equidistant": 4}
SUPPORTED = (*PINHOLE_MODELS, *FISHEYE_MODELS)


def _scaled(k: np.ndarray, reduction: int) -> np.ndarray:
    out = np.array(k, dtype=np.float64)
    out[:2] /= reduction
    return out


def undistort_maps(info, size_wh, reduction: int = 1):
    """(map1, map2) for ``cv2.remap`` of an image of ``size_wh`` = (W, H), or None when the image
    needs no remapping.

    Args:
        info: :class:`~maptr_ros.ros.calibration.CameraInfo` (k, d, distortion_model, p, r).
        size_wh: the decoded image size.
        reduction: the decode reduction of that image (1, 2, 4 or 8).

    Raises:
        ValueError: a distortion model other than :data:`SUPPORTED` with a non-zero D, or too
            few coefficients for the model.
    """
    k = _scaled(info.k, reduction)
    new = _scaled(info.rectified_k, reduction)
    r = np.eye(3) if info.r is None else np.asarray(info.r, dtype=np.float64)
    if not info.distorted and info.r is None and np.allclose(k, new):
        return None
    model = info.distortion_model.lower()
    d = np.asarray(info.d, dtype=np.float64)
    size = (int(size_wh[0]), int(size_wh[1]))
    if model in FISHEYE_MODELS:
        if d.size < FISHEYE_MODELS[model]:
            raise ValueError(f"distortion model '{model}' needs 4 coefficients, got {d.size}")
        return cv2.fisheye.initUndistortRectifyMap(k, d[:4], r, new, size, cv2.CV_16SC2)
    if model in PINHOLE_MODELS:
        d = np.concatenate([d, np.zeros(max(0, PINHOLE_MODELS[model] - d.size))])
    elif info.distorted:
        raise ValueError(
            f"distortion model '{info.distortion_model}' is not supported (supported: {', '.join(SUPPORTED)})"
        )
    else:  # no distortion under any (or no) model name: only R and P apply
        d = np.zeros(5)
    return cv2.initUndistortRectifyMap(k, d, r, new, size, cv2.CV_16SC2)


def _signature(info, size_wh, reduction):
    return (
        info.k.tobytes(),
        tuple(info.d),
        info.distortion_model,
        None if info.p is None else info.p.tobytes(),
        None if info.r is None else info.r.tobytes(),
        tuple(size_wh),
        reduction,
    )


class Undistorter:
    """Undistorts images per camera with cached remap tables (thread-safe: the node's decode pool
    calls it for several cameras at once)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._maps: dict = {}  # camera -> (signature, maps or None)
        self.builds = 0  # remap tables built (a test counts the rebuilds)

    def __call__(self, camera: str, info, image: np.ndarray, reduction: int = 1) -> np.ndarray:
        """``image`` (H, W, 3) uint8 undistorted into the rectified camera matrix (same size)."""
        size = (image.shape[1], image.shape[0])
        sig = _signature(info, size, reduction)
        with self._lock:
            cached = self._maps.get(camera)
        if cached is None or cached[0] != sig:
            try:
                maps = undistort_maps(info, size, reduction)
            except ValueError as exc:
                raise ValueError(f"{camera}: {exc}") from None
            with self._lock:
                self._maps[camera] = (sig, maps)
                self.builds += 1
        else:
            maps = cached[1]
        if maps is None:
            return image
        return cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
