"""The calibration of one frame set, checked once: :class:`Calibration` and the intrinsics rule.

Everything that hands a calibration to the pipeline (the node, the bag tools, the tests) builds a
:class:`Calibration`; its shapes, finiteness and the plausibility of the intrinsics are checked in
``__post_init__`` and nowhere else. :func:`check_intrinsics` is the one rule for a K matrix, used
for CameraInfo messages and rig files as well. No ROS, no torch.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

KEYS = ("intrinsics", "cam2ego", "lidar2ego")
PRINCIPAL_POINT_MARGIN = 0.5
"""How far (in image sizes) the principal point may lie outside the image: cx in
[-0.5 W, 1.5 W], cy in [-0.5 H, 1.5 H] (crops move it; a wrong or unscaled K puts it far off)."""
FOV_RANGE_DEG = {"pinhole": (10.0, 200.0), "fisheye": (10.0, 360.0)}
"""Accepted horizontal field of view (degrees) of a K and its image width, per projection:
pinhole 2 atan(W / 2 fx) (under 180 by construction, so only the lower bound bites: fx = 1e9 at
800 px wide is 0.00005 deg), fisheye (equidistant, r = f theta) W / fx radians, up to a full turn."""
PIXEL_ASPECT_RANGE = (0.25, 4.0)
"""Accepted fy / fx (square pixels are 1; anamorphic optics stay well inside)."""


def horizontal_fov_deg(fx: float, width: int, projection: str = "pinhole") -> float:
    """Horizontal field of view (degrees) of focal length ``fx`` over ``width`` pixels."""
    if projection == "fisheye":
        return math.degrees(width / fx)
    return math.degrees(2.0 * math.atan(width / (2.0 * fx)))


def check_intrinsics(
    k, width: int = 0, height: int = 0, what: str = "intrinsics", projection: str = "pinhole"
) -> np.ndarray:
    """Return ``k`` as a (3, 3) float64 array, or raise ValueError naming ``what``.

    Rejected: non-finite entries, a focal length <= 0, a last row other than (0, 0, 1), a
    non-zero K[1, 0], fy / fx outside :data:`PIXEL_ASPECT_RANGE`, and (when ``width`` and
    ``height`` are known, > 0) a principal point further than :data:`PRINCIPAL_POINT_MARGIN` image
    sizes outside the image or a horizontal field of view outside :data:`FOV_RANGE_DEG` of the
    ``projection`` (``pinhole``, or ``fisheye`` for an equidistant camera's K).
    """
    k = np.asarray(k, dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"{what}: K must be 3x3, got shape {k.shape}")
    flat = [round(float(v), 6) for v in k.ravel()]
    if not np.all(np.isfinite(k)):
        raise ValueError(f"{what}: K contains NaN or inf {flat}")
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise ValueError(f"{what}: K has a focal length <= 0 (fx {k[0, 0]:g}, fy {k[1, 1]:g})")
    if not np.array_equal(k[2], [0.0, 0.0, 1.0]) or k[1, 0] != 0:
        raise ValueError(f"{what}: K is not a camera matrix (last row must be 0 0 1) {flat}")
    if width and width > 0 and height and height > 0:
        fov = horizontal_fov_deg(float(k[0, 0]), width, projection)
        lo, hi = FOV_RANGE_DEG[projection]
        if not lo <= fov <= hi:
            raise ValueError(
                f"{what}: focal length fx {k[0, 0]:g} gives a horizontal field of view of {fov:.3g} deg "
                f"over {width} px ({projection}: {lo:g} to {hi:g} deg accepted)"
            )
    lo, hi = PIXEL_ASPECT_RANGE
    if not lo <= k[1, 1] / k[0, 0] <= hi:
        raise ValueError(
            f"{what}: K's fy / fx = {k[1, 1] / k[0, 0]:g} is not a pixel aspect ratio (fx {k[0, 0]:g}, fy {k[1, 1]:g})"
        )
    m = PRINCIPAL_POINT_MARGIN
    for value, size, axis in ((k[0, 2], width, "cx"), (k[1, 2], height, "cy")):
        if size and size > 0 and not -m * size <= value <= (1 + m) * size:
            raise ValueError(
                f"{what}: principal point {axis} {value:g} lies far outside the {width}x{height} image"
            )
    return k


def checked_matrices(name: str, value, shape) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"calibration '{name}' is not numeric") from None
    if arr.shape != shape:
        raise ValueError(f"calibration '{name}' must be {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"calibration '{name}' contains NaN or inf")
    if arr.shape[-2:] == (4, 4) and not np.allclose(arr[..., 3, :], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"calibration '{name}' is not a rigid transform (last row must be 0 0 0 1)")
    return arr


@dataclass(frozen=True)
class Calibration(Mapping):
    """Calibration of N cameras for one frame set (read-only; a Mapping over :data:`KEYS`).

    Attributes:
        intrinsics: (N, 3, 3) K for the images as given to the pipeline.
        cam2ego: (N, 4, 4) camera optical frame -> ego (``base_link``).
        lidar2ego: (4, 4) lidar (the model's frame) -> ego.

    Raises (at construction):
        ValueError: wrong shapes, NaN or inf, non-rigid transforms or implausible intrinsics.
    """

    intrinsics: np.ndarray
    cam2ego: np.ndarray
    lidar2ego: np.ndarray

    def __post_init__(self):
        n = np.shape(self.intrinsics)[0] if np.ndim(self.intrinsics) == 3 else -1
        if n < 1:
            raise ValueError(f"calibration 'intrinsics' must be (N, 3, 3), got {np.shape(self.intrinsics)}")
        for name, shape in (("intrinsics", (n, 3, 3)), ("cam2ego", (n, 4, 4)), ("lidar2ego", (4, 4))):
            arr = checked_matrices(name, getattr(self, name), shape)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        for i, k in enumerate(self.intrinsics):
            check_intrinsics(k, what=f"calibration 'intrinsics' of camera {i}")

    @classmethod
    def of(cls, calib, num_cams: int | None = None) -> Calibration:
        """A :class:`Calibration` from one or a dict with :data:`KEYS` (``num_cams``: expected N)."""
        if not isinstance(calib, Calibration):
            if not isinstance(calib, Mapping):
                raise ValueError(f"calibration must be a Calibration or a dict, got {type(calib).__name__}")
            for key in KEYS:
                if key not in calib:
                    raise ValueError(f"calibration lacks '{key}'")
            calib = cls(*(calib[k] for k in KEYS))
        if num_cams is not None and calib.num_cams != num_cams:
            raise ValueError(
                f"calibration 'intrinsics' must be ({num_cams}, 3, 3), got {tuple(calib.intrinsics.shape)}"
            )
        return calib

    @property
    def num_cams(self) -> int:
        return int(self.intrinsics.shape[0])

    def check_image_sizes(self, sizes_hw) -> None:
        """Raise ValueError when a camera's principal point lies far outside its image ((H, W) each)."""
        for i, (k, (h, w)) in enumerate(zip(self.intrinsics, sizes_hw)):
            check_intrinsics(k, int(w), int(h), f"calibration 'intrinsics' of camera {i}")

    def as_dict(self) -> dict:
        """dict(intrinsics, cam2ego, lidar2ego) of writable copies (the model's ``preprocess`` input)."""
        return {k: np.array(getattr(self, k)) for k in KEYS}

    # Mapping
    def __getitem__(self, key):
        if key not in KEYS:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(KEYS)

    def __len__(self):
        return len(KEYS)
