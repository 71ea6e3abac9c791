"""Images as a raw (distorted) camera sees them, for the undistortion tests and the driver helper.

:func:`distort` renders the raw image of a camera with matrix K and distortion D (OpenCV models:
``plumb_bob`` / ``rational_polynomial`` through ``cv2.undistortPoints``, ``equidistant`` through
``cv2.fisheye.undistortPoints``) from the pinhole image of the same scene with matrix P: each raw
pixel samples the pinhole image where its undistorted ray lands (black outside it).
"""

from __future__ import annotations

import cv2
import numpy as np

DISTORTIONS = {
    "plumb_bob": (-0.28, 0.09, 0.001, -0.0008, 0.0),
    "rational_polynomial": (-0.2, 0.05, 0.0005, 0.0005, 0.0, 0.05, 0.0, 0.01),
    "equidistant": (-0.05, 0.01, 0.0, 0.0),
}
"""A noticeable distortion of each supported model (barrel, as wide-angle automotive lenses)."""


def raw_k(p: np.ndarray) -> np.ndarray:
    """A raw camera matrix a little off the pinhole one (focal +4 %, principal point moved)."""
    k = np.array(p, dtype=np.float64)
    k[0, 0] *= 1.04
    k[1, 1] *= 1.04
    k[0, 2] += 3.0
    k[1, 2] -= 2.0
    return k


def distortion_maps(k: np.ndarray, d, model: str, p: np.ndarray, size_wh) -> tuple:
    """(map_x, map_y) float32 (H, W): for each raw pixel, where it lies in the pinhole image."""
    w, h = int(size_wh[0]), int(size_wh[1])
    uv = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 1, 2).astype(np.float64)
    if model == "equidistant":
        rect = cv2.fisheye.undistortPoints(uv, k, np.asarray(d[:4], dtype=np.float64), P=p)
    else:
        rect = cv2.undistortPoints(uv, k, np.asarray(d, dtype=np.float64), P=p)
    maps = rect.reshape(h, w, 2).astype(np.float32)
    return maps[..., 0].copy(), maps[..., 1].copy()


def distort(clean: np.ndarray, k: np.ndarray, d, model: str, p: np.ndarray, maps=None) -> np.ndarray:
    """The raw image (same size) of the scene whose pinhole image (matrix ``p``) is ``clean``."""
    h, w = clean.shape[:2]
    mx, my = maps if maps is not None else distortion_maps(k, d, model, p, (w, h))
    return cv2.remap(clean, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def mosaic(bgr: np.ndarray, pattern: str = "bayer_rggb8") -> np.ndarray:
    """A BGR image sampled through a Bayer filter (``bayer_rggb8``, ``bayer_bggr8``,
    ``bayer_gbrg8``, ``bayer_grbg8``: the 2x2 pattern from the top-left pixel) -> (H, W) uint8."""
    channel = {"r": 2, "g": 1, "b": 0}
    letters = pattern.split("_")[1][:4]
    out = np.empty(bgr.shape[:2], np.uint8)
    for i, letter in enumerate(letters):
        dy, dx = divmod(i, 2)
        out[dy::2, dx::2] = bgr[dy::2, dx::2, channel[letter]]
    return out
