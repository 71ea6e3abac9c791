"""Camera rig variation of the randomised synthetic world.

``vary_rig(rig, rng, "train")`` draws one car's cameras around a base rig (the nuScenes one by
default):

- every camera's mounting jitters by up to :data:`EXTRINSIC_JITTER_M` per axis and
  :data:`EXTRINSIC_JITTER_DEG` about each of its optical axes (x right, y down, z forward);
- the whole rig sits up to :data:`HEIGHT_OFFSET_M` higher or lower (another car body);
- the image size is one of :data:`TRAIN_RESOLUTIONS` (16:9 and 4:3; the model's preprocess resizes
  any size to the network input and scales K with it), the focal length is the base one scaled to
  the new width times a factor in :data:`FOCAL_SCALE` (one factor per car: same lens model on every
  camera), and the principal point moves by up to :data:`PRINCIPAL_SHIFT_PX` per camera.

``vary_rig(rig, rng, "holdout")`` is the one fixed rig of the style-holdout split
(:data:`HOLDOUT_RIG`): cameras :data:`HOLDOUT_RIG.height_offset_m` higher, focal 1.2x, a 3:2 image.
Each of those three lies outside what a train draw can produce, so no training scene ever has it.

The LiDAR pose (``lidar2ego``) is never changed: the ground truth is in the LiDAR frame, so it does
not depend on the rig.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..rig import Rig
from . import exact

FAMILIES = ("train", "holdout")
EXTRINSIC_JITTER_M = 0.03  # per camera, per axis, uniform +-
EXTRINSIC_JITTER_DEG = 2.0  # per camera, about each optical axis, uniform +-
HEIGHT_OFFSET_M = 0.2  # whole rig, uniform +-
FOCAL_SCALE = (0.85, 1.15)  # whole rig, uniform, times the base focal length (scaled to the new width)
PRINCIPAL_SHIFT_PX = 6.0  # per camera, per axis, uniform +- (pixels of the new image size)
TRAIN_RESOLUTIONS = ((1600, 900), (1280, 720), (1920, 1080), (1440, 1080))


@dataclass(frozen=True)
class RigParams:
    """What one draw changed: ``width`` x ``height`` image size, ``focal_scale``, ``height_offset_m``
    (the whole rig), per camera ``shift_m`` (N,3) ego translation, ``rotvec`` (N,3) optical-frame
    rotation vectors [rad] and ``principal_shift_px`` (N,2)."""

    width: int
    height: int
    focal_scale: float
    height_offset_m: float
    shift_m: tuple = ()
    rotvec: tuple = ()
    principal_shift_px: tuple = ()


# The style-holdout rig: higher cameras, a longer lens and a 3:2 sensor, none of which a train
# draw produces (height offset beyond +-HEIGHT_OFFSET_M + the jitter, focal beyond FOCAL_SCALE, a
# size not in TRAIN_RESOLUTIONS). No per-camera jitter: the same rig every holdout scene.
HOLDOUT_RIG = RigParams(width=1200, height=800, focal_scale=1.2, height_offset_m=0.35)


def apply_rig_params(rig: Rig, p: RigParams) -> Rig:
    """``rig`` with the changes of ``p`` (new K for the new image size, moved cameras; lidar2ego kept).

    K' = the base K scaled by ``p.width / rig.width`` (principal point kept at the same place relative
    to the image centre), focal times ``p.focal_scale``, principal point shifted."""
    n = len(rig.cam_names)
    sx = p.width / rig.width
    ks = np.array(rig.intrinsics, np.float64, copy=True)
    ts = np.array(rig.cam2ego, np.float64, copy=True)
    shift = np.asarray(p.shift_m, np.float64).reshape(-1, 3) if len(p.shift_m) else np.zeros((n, 3))
    rotvec = np.asarray(p.rotvec, np.float64).reshape(-1, 3) if len(p.rotvec) else np.zeros((n, 3))
    pp = (
        np.asarray(p.principal_shift_px, np.float64).reshape(-1, 2)
        if len(p.principal_shift_px)
        else np.zeros((n, 2))
    )
    for i in range(n):
        k = ks[i]
        cx = (k[0, 2] - rig.width / 2.0) * sx + p.width / 2.0 + pp[i, 0]
        cy = (k[1, 2] - rig.height / 2.0) * sx + p.height / 2.0 + pp[i, 1]
        ks[i] = [
            [k[0, 0] * sx * p.focal_scale, k[0, 1] * sx, cx],
            [0.0, k[1, 1] * sx * p.focal_scale, cy],
            [0.0, 0.0, 1.0],
        ]
        ts[i, :3, :3] = exact.matmul(ts[i, :3, :3], Rotation.from_rotvec(rotvec[i]).as_matrix())
        ts[i, :3, 3] += shift[i] + (0.0, 0.0, p.height_offset_m)
    return Rig(tuple(rig.cam_names), ks, ts, np.array(rig.lidar2ego, copy=True), int(p.width), int(p.height))


def sample_rig_params(num_cams: int, rng: np.random.Generator) -> RigParams:
    """One train-family draw (see the module docstring for the ranges)."""
    w, h = TRAIN_RESOLUTIONS[int(rng.integers(len(TRAIN_RESOLUTIONS)))]
    focal = float(rng.uniform(*FOCAL_SCALE))
    height = float(rng.uniform(-HEIGHT_OFFSET_M, HEIGHT_OFFSET_M))
    shift = rng.uniform(-EXTRINSIC_JITTER_M, EXTRINSIC_JITTER_M, (num_cams, 3))
    rotvec = np.deg2rad(rng.uniform(-EXTRINSIC_JITTER_DEG, EXTRINSIC_JITTER_DEG, (num_cams, 3)))
    pp = rng.uniform(-PRINCIPAL_SHIFT_PX, PRINCIPAL_SHIFT_PX, (num_cams, 2))
    return RigParams(
        int(w),
        int(h),
        focal,
        height,
        tuple(map(tuple, shift)),
        tuple(map(tuple, rotvec)),
        tuple(map(tuple, pp)),
    )


def vary_rig(rig: Rig, rng: np.random.Generator, family: str) -> Rig:
    """A varied copy of ``rig`` (full resolution): a random draw for ``family="train"``, the fixed
    :data:`HOLDOUT_RIG` for ``"holdout"`` (``rng`` unused). ``rig`` itself is not changed."""
    if family == "train":
        return apply_rig_params(rig, sample_rig_params(len(rig.cam_names), rng))
    if family == "holdout":
        return apply_rig_params(rig, HOLDOUT_RIG)
    raise ValueError(f"unknown appearance family {family!r} (expected one of {FAMILIES})")
