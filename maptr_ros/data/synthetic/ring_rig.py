"""A 7-camera ring rig for the synthetic world (the Argoverse 2 camera layout) and the body tilt
that gives its ground truth height variation.

``ring_rig()``: the seven AV2 ring cameras (names and order of
:data:`maptr_ros.vocabulary.AV2_CAM_NAMES`) around the roof at 1.6 m: front center (yaw 0),
front right / left (-/+45 deg), rear right / left (-/+153 deg), side right / left (-/+90 deg),
all landscape 2048 x 1550 with a 64 deg horizontal field of view (the rig's one image size: AV2's
front center camera is portrait, here it is not), and the nuScenes ``lidar_top`` as the model's
frame (x right, y forward, 1.84 m up), so the synthetic GT patch rules apply unchanged.

``body_tilt(...)``: the car body pitches and rolls over the flat ground (a slow sinusoid per
drive, amplitude ``max_deg``), and the rig and the lidar move with the body: the horizon moves
in the images and the ground, in the model's frame, is no longer the plane z = -1.84 m but
tilted, about +-1 m over the 60 m patch at 2 deg.
"""

from __future__ import annotations

import math

import numpy as np

from ...geometry import transform_from_rotation
from ...vocabulary import AV2_CAM_NAMES
from ..rig import Rig, nuscenes_rig
from . import exact

WIDTH, HEIGHT = 2048, 1550
HFOV_DEG = 64.0
CAM_YAWS_DEG = (0.0, -45.0, 45.0, -153.0, 153.0, -90.0, 90.0)
CAM_HEIGHT = 1.6
CAM_RADIUS = 1.0


def ring_rig() -> Rig:
    f = WIDTH / 2.0 / math.tan(math.radians(HFOV_DEG) / 2.0)
    k = np.array([[f, 0.0, WIDTH / 2.0], [0.0, f, HEIGHT / 2.0], [0.0, 0.0, 1.0]])
    ks, ts = [], []
    for yaw in CAM_YAWS_DEG:
        a = math.radians(yaw)
        fwd = np.array([math.cos(a), math.sin(a), 0.0])
        down = np.array([0.0, 0.0, -1.0])
        rot = np.stack([np.cross(down, fwd), down, fwd], axis=1)  # optical x right, y down, z forward
        ts.append(transform_from_rotation(rot, (CAM_RADIUS * fwd[0] + 0.5, CAM_RADIUS * fwd[1], CAM_HEIGHT)))
        ks.append(k.copy())
    return Rig(AV2_CAM_NAMES, np.stack(ks), np.stack(ts), nuscenes_rig().lidar2ego, WIDTH, HEIGHT)


def body_tilt(frame: int, phase: float, max_deg: float, period_frames: float = 40.0) -> np.ndarray:
    """(4, 4) body -> ground-aligned ego rotation at ``frame``: pitch ``max_deg * sin(w t + phase)``
    and roll half of that, a quarter period later (about the ego origin on the ground)."""
    w = 2.0 * math.pi * frame / period_frames + phase
    pitch = math.radians(max_deg) * math.sin(w)
    roll = 0.5 * math.radians(max_deg) * math.cos(w)
    cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    r_pitch = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])  # about y (left): nose down
    r_roll = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])  # about x (forward)
    return transform_from_rotation(exact.matmul(r_pitch, r_roll), (0.0, 0.0, 0.0))


def lift_to_ground(vectors: list, lidar2global: np.ndarray) -> list:
    """2-D GT vectors of the yaw-only patch frame (``patch_from_lidar2global``) -> (n, 3) points
    in the (tilted) lidar frame, on the ground plane z_global = 0."""
    t = np.asarray(lidar2global, np.float64)
    yaw = math.atan2(t[1, 0], t[0, 0])
    c, s = math.cos(yaw), math.sin(yaw)
    patch2global = np.array(
        [[c, -s, 0.0, t[0, 3]], [s, c, 0.0, t[1, 3]], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]]
    )
    global2lidar = np.eye(4)  # the rigid inverse, written out (no LAPACK / BLAS: CPU-independent bits)
    global2lidar[:3, :3] = t[:3, :3].T
    global2lidar[:3, 3] = -exact.matmul(t[:3, :3].T, t[:3, 3:4])[:, 0]
    to_lidar = exact.matmul(global2lidar, patch2global)  # patch frame with z = 0 on the ground
    out = []
    for v in vectors:
        p = np.asarray(v["pts"], np.float64)[:, :2]
        p4 = np.c_[p, np.zeros(len(p)), np.ones(len(p))]
        out.append({**v, "pts": exact.matmul(p4, to_lidar.T)[:, :3]})
    return out
