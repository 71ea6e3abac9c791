"""The six-camera nuScenes rig (intrinsics, extrinsics; names and order from
:mod:`maptr_ros.vocabulary`) and the LiDAR pose, and rig YAML files.

Frames (see docs/DESIGN.md): ego x forward / y left / z up (the ground is z = 0), camera optical
frames x right / y down / z forward, LiDAR ("LiDAR-yaw") frame x right / y forward / z up.
The values are those of a nuScenes car (scene-0061 calibration, 1600x900 images); the LiDAR pose
keeps only its yaw of -90 deg so that lidar x = -ego y exactly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import yaml

from ..geometry import (
    scale_intrinsics,
    transform_from_quat_wxyz,
    transform_from_rotation,
    yaw_matrix,
)
from ..vocabulary import CAM_NAMES

IMAGE_WIDTH = 1600
IMAGE_HEIGHT = 900

# name: (translation xyz in ego [m], rotation quaternion wxyz cam->ego, fx=fy, cx, cy)
_NUSCENES_CAMERAS = {
    "CAM_FRONT": (
        (1.70079119, 0.01594563, 1.51095764),
        (0.49980154, -0.50303162, 0.49977981, -0.49737084),
        1266.41720305,
        816.26701974,
        491.50706579,
    ),
    "CAM_FRONT_RIGHT": (
        (1.55084775, -0.49340480, 1.49574801),
        (0.20603480, -0.20269406, 0.68245078, -0.67136109),
        1260.84744460,
        807.96824453,
        495.33442687,
    ),
    "CAM_FRONT_LEFT": (
        (1.52387798, 0.49463134, 1.50932822),
        (0.67572650, -0.67362665, 0.21214015, -0.21122827),
        1272.59794706,
        826.61549274,
        479.75165386,
    ),
    "CAM_BACK": (
        (0.02832603, 0.00345137, 1.57910346),
        (0.50378727, -0.49740250, -0.49418502, 0.50454961),
        809.22099057,
        829.21960033,
        481.77842385,
    ),
    "CAM_BACK_LEFT": (
        (1.03569100, 0.48479503, 1.59097015),
        (0.69241856, -0.70316194, -0.11648343, 0.11203318),
        1256.74148121,
        792.11257408,
        492.77574652,
    ),
    "CAM_BACK_RIGHT": (
        (1.01487810, -0.48056822, 1.56239545),
        (0.12280980, -0.13240084, -0.70043058, 0.69049603),
        1259.51374058,
        807.25290536,
        501.19579885,
    ),
}
_LIDAR_TRANSLATION = (0.943713, 0.0, 1.84023)
_LIDAR_YAW_DEG = -90.0


@dataclass(frozen=True)
class Rig:
    """Camera rig: ``cam_names`` (N), ``intrinsics`` (N,3,3), ``cam2ego`` (N,4,4), ``lidar2ego`` (4,4),
    image size ``width`` x ``height`` in pixels (the size the intrinsics belong to)."""

    cam_names: tuple
    intrinsics: np.ndarray
    cam2ego: np.ndarray
    lidar2ego: np.ndarray
    width: int
    height: int

    def scaled(self, scale: float) -> Rig:
        """The rig for images resized by ``scale`` (K' = diag(s, s, 1) K, the MapTR convention)."""
        return Rig(
            self.cam_names,
            scale_intrinsics(self.intrinsics, scale),
            self.cam2ego.copy(),
            self.lidar2ego.copy(),
            int(round(self.width * scale)),
            int(round(self.height * scale)),
        )

    def calib(self) -> dict:
        """Calibration dict as the model's ``preprocess`` takes it."""
        return {
            "intrinsics": self.intrinsics.copy(),
            "cam2ego": self.cam2ego.copy(),
            "lidar2ego": self.lidar2ego.copy(),
        }


def nuscenes_rig() -> Rig:
    """The nuScenes rig at 1600x900 in MapTRv2 camera order."""
    Ks, Ts = [], []
    for name in CAM_NAMES:
        t, q, f, cx, cy = _NUSCENES_CAMERAS[name]
        Ks.append(np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]]))
        Ts.append(transform_from_quat_wxyz(t, q))
    lidar2ego = transform_from_rotation(yaw_matrix(np.deg2rad(_LIDAR_YAW_DEG)), _LIDAR_TRANSLATION)
    return Rig(CAM_NAMES, np.stack(Ks), np.stack(Ts), lidar2ego, IMAGE_WIDTH, IMAGE_HEIGHT)


def rig_to_dict(rig: Rig) -> dict:
    """Plain-YAML form of a rig (the layout of config/rig_nuscenes.yaml)."""
    return {
        "image_width": rig.width,
        "image_height": rig.height,
        "lidar2ego": np.round(rig.lidar2ego, 9).tolist(),
        "cameras": [
            {"name": name, "intrinsics": np.round(K, 9).tolist(), "cam2ego": np.round(T, 9).tolist()}
            for name, K, T in zip(rig.cam_names, rig.intrinsics, rig.cam2ego)
        ],
    }


def _matrix(value, shape, path, what) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: {what} is not a numeric matrix ({exc})") from None
    if m.shape != shape:
        raise ValueError(f"{path}: {what} has shape {m.shape}, expected {shape}")
    return m


def load_rig_yaml(path: str) -> Rig:
    """Read a rig YAML (see config/rig_nuscenes.yaml); a bad file raises ValueError naming it."""
    path = os.fspath(path)
    with open(path) as f:
        data = yaml.safe_load(f)
    if not isinstance(data, dict) or "cameras" not in data or "lidar2ego" not in data:
        raise ValueError(f"{path}: a rig file needs the keys 'cameras' and 'lidar2ego'")
    names, Ks, Ts = [], [], []
    for i, cam in enumerate(data["cameras"]):
        if not isinstance(cam, dict) or not {"name", "intrinsics", "cam2ego"} <= set(cam):
            raise ValueError(f"{path}: camera #{i} needs 'name', 'intrinsics' and 'cam2ego'")
        names.append(str(cam["name"]))
        Ks.append(_matrix(cam["intrinsics"], (3, 3), path, f"{cam['name']} intrinsics"))
        Ts.append(_matrix(cam["cam2ego"], (4, 4), path, f"{cam['name']} cam2ego"))
    if not names:
        raise ValueError(f"{path}: no cameras")
    lidar = _matrix(data["lidar2ego"], (4, 4), path, "lidar2ego")
    return Rig(
        tuple(names),
        np.stack(Ks),
        np.stack(Ts),
        lidar,
        int(data.get("image_width", IMAGE_WIDTH)),
        int(data.get("image_height", IMAGE_HEIGHT)),
    )


def save_rig_yaml(rig: Rig, path: str) -> None:
    """Write ``rig`` as YAML (the inverse of :func:`load_rig_yaml`)."""
    with open(path, "w") as f:
        f.write(
            "# Camera rig: nuScenes car, 1600x900, MapTRv2 camera order. Written by\n"
            "# maptr_ros.data.rig.save_rig_yaml; cam2ego maps the optical frame (x right, y down,\n"
            "# z forward) to base_link (x forward, y left, z up); lidar2ego maps lidar_top\n"
            "# (x right, y forward, z up) to base_link.\n"
        )
        yaml.safe_dump(rig_to_dict(rig), f, sort_keys=False, default_flow_style=None)
