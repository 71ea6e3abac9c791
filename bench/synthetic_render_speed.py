"""CPU time of the synthetic world's renderer per frame (six camera images), by image size.

    .venv/bin/python bench/synthetic_render_speed.py                  # 256x144 (scale 0.16), 0.5, 1.0
    .venv/bin/python bench/synthetic_render_speed.py --scales 0.16 --frames 5

For each image scale a one-scene dataset is built (its camera maps are precomputed by the first
frame), then ``--frames`` frames of the drive are rendered; the CPU time per frame (process time,
so other processes on the machine do not count) is printed next to the budget of the small size
(0.3 s per frame of six 256x144 images, what makes on-the-fly training data affordable on a CPU).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from maptr_ros.data.synthetic import SyntheticDataset

SMALL_SCALE = 0.16
SMALL_BUDGET_S = 0.3


def render_seconds(scale: float, frames: int, seed: int = 0) -> float:
    """CPU seconds per rendered frame (six images) at image ``scale``."""
    ds = SyntheticDataset("train", 1, frames + 1, seed=seed, image_scale=scale)
    ds[0]  # builds the camera maps
    rng = np.random.default_rng(seed)
    t = time.process_time()
    for k in range(1, frames + 1):
        scene, _, ego2global = ds.frame_pose(k)
        ds.renderer.render(scene.layout, ego2global, scene.vehicles, rng)
    return (time.process_time() - t) / frames


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scales", default=f"{SMALL_SCALE},0.5,1.0", help="comma-separated image scales")
    p.add_argument("--frames", type=int, default=3, help="frames rendered per scale")
    a = p.parse_args(argv)
    for scale in (float(s) for s in a.scales.split(",")):
        per_frame = render_seconds(scale, a.frames)
        w, h = round(1600 * scale), round(900 * scale)
        note = ""
        if scale == SMALL_SCALE:
            note = f"  (budget {SMALL_BUDGET_S} s: {'ok' if per_frame < SMALL_BUDGET_S else 'OVER'})"
        print(f"scale {scale:g} ({w}x{h}): {per_frame:.3f} s CPU per frame of six images{note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
