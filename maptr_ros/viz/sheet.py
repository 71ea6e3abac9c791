"""Contact sheets: many frames' cameras in one picture, one row per scene."""

from __future__ import annotations

import cv2
import numpy as np
from tqdm import tqdm

SHEET_CAMERAS = ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT")
SHEET_CELL_HEIGHT = 144


def contact_sheet(ds, num_scenes: int) -> np.ndarray:
    """(H, W, 3) BGR of a synthetic dataset ``ds`` (``SyntheticDataset``): per scene (a row) the
    front-row cameras of its first frame, each scaled to
    :data:`SHEET_CELL_HEIGHT` rows (aspect kept), the row labelled with scene name and image size."""
    rows = []
    for j in tqdm(range(num_scenes), desc="rendering", unit="scene"):
        sample = ds[j * ds.frames_per_scene]
        by_name = dict(zip(sample["cam_names"], sample["images"]))
        ims = [by_name[n] for n in SHEET_CAMERAS if n in by_name] or list(sample["images"][:3])
        h0, w0 = ims[0].shape[:2]
        w = int(round(w0 * SHEET_CELL_HEIGHT / h0))
        row = np.concatenate(
            [cv2.resize(im, (w, SHEET_CELL_HEIGHT), interpolation=cv2.INTER_AREA) for im in ims], axis=1
        )
        text = f"{sample['scene']} {w0}x{h0}"
        for color, thick in (((0, 0, 0), 3), ((255, 255, 255), 1)):
            cv2.putText(row, text, (5, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, thick, cv2.LINE_AA)
        rows.append(row)
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    return np.concatenate(rows, axis=0)
