"""Preview of the synthetic world: ``python -m maptr_ros.data.synthetic --out preview.png``.

Renders frames of one scene and writes one PNG per frame (cameras with the GT projected + BEV).
``--sheet N`` instead writes one contact sheet: the front cameras of the first frame of scenes
0..N-1, one row per scene, labelled with the scene's image size (e.g. to look at the randomised
world: ``--world randomised --split holdout --sheet 6``).
"""

from __future__ import annotations

import argparse
import os

import cv2
import numpy as np
from tqdm import tqdm

from ...cli_errors import cli_main
from .dataset import SPLITS, WORLDS

PROG = "python -m maptr_ros.data.synthetic"
SHEET_CAMERAS = ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT")
SHEET_CELL_HEIGHT = 144


def contact_sheet(ds, num_scenes: int) -> np.ndarray:
    """(H, W, 3) BGR: per scene (a row) the front-row cameras of its first frame, each scaled to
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


@cli_main(PROG)
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--split", default="val", choices=tuple(SPLITS))
    p.add_argument("--world", default="fixed", choices=WORLDS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scene", type=int, default=0)
    p.add_argument("--frames", type=int, default=1, help="frames of the scene to draw (12 Hz)")
    p.add_argument("--kind", choices=("road", "tjunction", "crossing"), default=None)
    p.add_argument("--scale", type=float, default=0.4, help="image scale (1.0 = 1600x900)")
    p.add_argument("--sheet", type=int, default=0, metavar="N", help="one contact sheet of scenes 0..N-1")
    p.add_argument("--out", default="synthetic_preview.png", help="PNG path; frame k > 0 gets a _k suffix")
    a = p.parse_args(argv)
    from ...viz.sample import draw_sample
    from ...viz.tile import save_png
    from .dataset import SyntheticDataset

    ds = SyntheticDataset(
        a.split,
        num_scenes=max(a.scene + 1, a.sheet),
        frames_per_scene=a.frames,
        seed=a.seed,
        image_scale=a.scale,
        kind=a.kind,
        world=a.world,
    )
    if a.sheet > 0:
        print(save_png(a.out, contact_sheet(ds, a.sheet)))
        return 0
    stem, ext = os.path.splitext(a.out)
    for k in tqdm(range(a.frames), desc="rendering", unit="frame"):
        sample = ds[a.scene * a.frames + k]
        path = a.out if k == 0 else f"{stem}_{k}{ext or '.png'}"
        save_png(path, draw_sample(sample))
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
