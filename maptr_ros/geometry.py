"""Rigid-body geometry shared by the data, model, ROS and bag code (numpy; quaternions via scipy).

Conventions are in the names:

* quaternions are ``_xyzw`` (ROS / ``geometry_msgs``, scipy) or ``_wxyz`` (nuScenes, pyquaternion);
* a transform ``T_a_b`` / ``a_from_b`` is a 4x4 matrix mapping points given in frame ``b`` into
  frame ``a`` (tf2's ``lookup(a, b)``); ``cam2ego`` = ``ego_from_cam``;
* points are (P, 3) metres (or (P, 2), taken at z = 0).

Frames (docs/DESIGN.md): ego ``base_link`` x forward / y left / z up with the ground at z = 0;
camera optical frames x right / y down / z forward; the model's lidar frame (nuScenes
``lidar_top``) x right / y forward / z up.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


# --------------------------------------------------------------------------------- rotations
def quat_xyzw_to_matrix(q_xyzw) -> np.ndarray:
    """(3, 3) rotation of a quaternion (x, y, z, w), normalised first."""
    return Rotation.from_quat(np.asarray(q_xyzw, dtype=np.float64)).as_matrix()


def quat_wxyz_to_matrix(q_wxyz) -> np.ndarray:
    """(3, 3) rotation of a quaternion (w, x, y, z) (nuScenes order), normalised first."""
    w, x, y, z = np.asarray(q_wxyz, dtype=np.float64)
    return quat_xyzw_to_matrix((x, y, z, w))


def matrix_to_quat_xyzw(rotation) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (x, y, z, w) with w >= 0."""
    return Rotation.from_matrix(np.asarray(rotation, dtype=np.float64)).as_quat(canonical=True)


def yaw_matrix(yaw: float) -> np.ndarray:
    """(3, 3) rotation about z by ``yaw`` radians."""
    return Rotation.from_euler("z", float(yaw)).as_matrix()


def slerp_xyzw(q0_xyzw, q1_xyzw, a: float) -> np.ndarray:
    """Spherical interpolation between quaternions (x, y, z, w), ``a`` in [0, 1] (shortest arc)."""
    r0, r1 = Rotation.from_quat(q0_xyzw), Rotation.from_quat(q1_xyzw)
    step = (r0.inv() * r1).as_rotvec()
    return (r0 * Rotation.from_rotvec(float(a) * step)).as_quat(canonical=True)


def quat_norm_error(q) -> float:
    """|(|q| - 1)| of a quaternion (any order); inf for a non-finite one."""
    q = np.asarray(q, dtype=np.float64)
    if not np.all(np.isfinite(q)):
        return float("inf")
    return abs(float(np.linalg.norm(q)) - 1.0)


# --------------------------------------------------------------------------------- transforms
def transform_from_rotation(rotation, translation) -> np.ndarray:
    """4x4 transform from a (3, 3) rotation and a translation (3,)."""
    t = np.eye(4)
    t[:3, :3] = np.asarray(rotation, dtype=np.float64)
    t[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return t


def transform_from_quat_xyzw(translation, q_xyzw) -> np.ndarray:
    """4x4 transform from a translation (3,) and a quaternion (x, y, z, w) (``geometry_msgs``)."""
    return transform_from_rotation(quat_xyzw_to_matrix(q_xyzw), translation)


def transform_from_quat_wxyz(translation, q_wxyz) -> np.ndarray:
    """4x4 transform from a translation (3,) and a quaternion (w, x, y, z) (nuScenes records)."""
    return transform_from_rotation(quat_wxyz_to_matrix(q_wxyz), translation)


def transform_to_translation_quat_xyzw(matrix) -> tuple[np.ndarray, np.ndarray]:
    """4x4 transform -> (translation (3,), quaternion (x, y, z, w) with w >= 0)."""
    m = np.asarray(matrix, dtype=np.float64)
    return m[:3, 3].copy(), matrix_to_quat_xyzw(m[:3, :3])


def invert_rigid(matrix) -> np.ndarray:
    """Inverse of a 4x4 rigid transform (R^T, -R^T t)."""
    m = np.asarray(matrix, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def transform_points(matrix, points) -> np.ndarray:
    """Apply a 4x4 transform to (P, 3) points (or (P, 2), taken at z = 0); returns (P, 3) float64."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"points must be (P, 2) or (P, 3), got {pts.shape}")
    if pts.shape[1] == 2:
        pts = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
    t = np.asarray(matrix, dtype=np.float64)
    return pts @ t[:3, :3].T + t[:3, 3]


# --------------------------------------------------------------------------------- cameras
def lidar2img(intrinsics, cam2ego, lidar2ego, img_aug=None):
    """Projection lidar -> pixels: ``img_aug @ K4 @ inv(cam2ego) @ lidar2ego`` (..., N, 4, 4).

    Args:
        intrinsics: (..., N, 3, 3) K for the images as given.
        cam2ego: (..., N, 4, 4) camera optical frame -> ego.
        lidar2ego: (..., 4, 4) lidar -> ego.
        img_aug: optional (..., N, 4, 4) image augmentation (resize / pad) applied after K.

    Numpy arrays give float64 numpy; torch tensors give tensors of their dtype (batch tensors of
    the model's ``preprocess``).
    """
    if hasattr(intrinsics, "new_zeros"):  # torch tensors (the model's batch)
        import torch

        eye, inv = torch.eye(4, dtype=intrinsics.dtype, device=intrinsics.device), torch.inverse
        k4 = eye.expand(*intrinsics.shape[:-2], 4, 4).clone()
    else:
        intrinsics, cam2ego, lidar2ego = (np.asarray(a, np.float64) for a in (intrinsics, cam2ego, lidar2ego))
        img_aug = None if img_aug is None else np.asarray(img_aug, np.float64)
        inv = np.linalg.inv
        k4 = np.broadcast_to(np.eye(4), intrinsics.shape[:-2] + (4, 4)).copy()
    k4[..., :3, :3] = intrinsics
    proj = k4 if img_aug is None else img_aug @ k4
    return proj @ inv(cam2ego) @ lidar2ego[..., None, :, :]


def scale_intrinsics(intrinsics, scale: float) -> np.ndarray:
    """Intrinsics (..., 3, 3) for an image resized by ``scale``: the first two rows times ``scale``."""
    k = np.array(intrinsics, dtype=np.float64, copy=True)
    k[..., :2, :] *= scale
    return k


# --------------------------------------------------------------------------------- output frame
def ground_drop(lidar2ego) -> np.ndarray:
    """4x4 that moves 2-D map points from the lidar plane (z_lidar = 0, where 2-D models put them)
    down to the ego ground plane (z_ego = 0)."""
    drop = np.eye(4)
    drop[2, 3] = -float(np.asarray(lidar2ego)[2, 3])
    return drop


def output_from_lidar(lidar2ego, output_from_ego=None, output_is_lidar: bool = False, ground_plane=True):
    """``T_output_lidar`` (4x4): model outputs (lidar frame) -> the output frame.

    The one rule for the node's outputs and the bags' ground truth.

    Args:
        lidar2ego: (4, 4) lidar -> ego (``base_link``).
        output_from_ego: (4, 4) ego -> output frame (None: the output frame is the ego frame).
        output_is_lidar: the output frame is the lidar frame itself (``output_from_ego`` ignored).
        ground_plane: put 2-D points on the ground plane first (:func:`ground_drop`).
    """
    l2e = np.asarray(lidar2ego, dtype=np.float64)
    if output_is_lidar:
        out = np.eye(4)
    elif output_from_ego is None:
        out = l2e.copy()
    else:
        out = np.asarray(output_from_ego, dtype=np.float64) @ l2e
    return out @ ground_drop(l2e) if ground_plane else out
