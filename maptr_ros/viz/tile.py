"""Tiling camera images into one picture and writing PNGs."""

from __future__ import annotations

import os

import cv2
import numpy as np

# picture layout of the six nuScenes cameras: front row left-to-right, back row left-to-right
CAMERA_GRID = (
    ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT"),
    ("CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"),
)


def save_png(path: str, image: np.ndarray) -> str:
    """Write a BGR uint8 image as PNG (parent directories created); returns ``path``."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    if not cv2.imwrite(path, image):
        raise OSError(f"{path}: could not write the PNG")
    return path


def _labelled(img: np.ndarray, text: str) -> np.ndarray:
    img = img.copy()
    cv2.putText(img, text, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def tile_cameras(images, cam_names, width: int | None = None, labels: bool = True) -> np.ndarray:
    """The six camera images (list (N) of (H,W,3) BGR) in a 2x3 grid (front row, back row), each
    resized to ``width`` pixels wide (default: its own width). Cameras not in the rig stay grey."""
    by_name = dict(zip(cam_names, images))
    h0, w0 = images[0].shape[:2]
    w = width or w0
    h = int(round(h0 * w / w0))
    rows = []
    for row in CAMERA_GRID:
        cells = []
        for name in row:
            im = by_name.get(name)
            cell = (
                np.full((h, w, 3), 128, np.uint8)
                if im is None
                else cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA)
            )
            cells.append(_labelled(cell, name) if labels else cell)
        rows.append(np.concatenate(cells, axis=1))
    return np.concatenate(rows, axis=0)


def side_by_side(left: np.ndarray, right: np.ndarray, height: int | None = None) -> np.ndarray:
    """Two pictures next to each other, both scaled to ``height`` (default: the left one's)."""
    h = height or left.shape[0]

    def fit(im):
        return cv2.resize(im, (int(round(im.shape[1] * h / im.shape[0])), h), interpolation=cv2.INTER_AREA)

    return np.concatenate([fit(left), np.full((h, 6, 3), 255, np.uint8), fit(right)], axis=1)
