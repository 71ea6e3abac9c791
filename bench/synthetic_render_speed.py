"""CPU time of the synthetic world's renderer per frame (six camera images), by image size.

    .venv/bin/python bench/synthetic_render_speed.py                  # 256x144 (scale 0.16), 0.5, 1.0
    .venv/bin/python bench/synthetic_render_speed.py --scales 0.16 --frames 5
    .venv/bin/python bench/synthetic_render_speed.py --scales 0.16 --world randomised --scenes 8

For each image scale a dataset of ``--scenes`` drives is built; the first frame of every drive
builds its camera maps and paints its layout, then ``--frames`` more frames of the drive are
rendered; the CPU time per frame (process time, so other processes on the machine do not count) is
printed next to the budget of the small size (0.3 s per frame of six 256x144 images, what makes
on-the-fly training data affordable on a CPU). ``--world randomised`` renders the randomised world
(every scene its own appearance, rig and camera effects; the effects are timed with the frame).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import print_machine

from maptr_ros.data.synthetic import WORLDS, SyntheticDataset
from maptr_ros.data.synthetic.sensor import apply_sensor

SMALL_SCALE = 0.16
SMALL_BUDGET_S = 0.3


def render_seconds(scale: float, frames: int, seed: int = 0, world: str = "fixed", scenes: int = 1) -> float:
    """CPU seconds per rendered frame (six images) at image ``scale``, averaged over ``scenes``."""
    ds = SyntheticDataset("train", scenes, frames + 1, seed=seed, image_scale=scale, world=world)
    rng = np.random.default_rng(seed)
    total = 0.0
    for j in range(scenes):
        ds[j * (frames + 1)]  # builds the camera maps and paints the layout
        t = time.process_time()
        for k in range(1, frames + 1):
            scene, _, ego2global = ds.frame_pose(j * (frames + 1) + k)
            images, _ = ds.renderer_for(scene).render(scene.layout, ego2global, scene.vehicles, rng)
            if scene.sensor is not None:
                images = [apply_sensor(im, scene.sensor, rng) for im in images]
        total += time.process_time() - t
    return total / (frames * scenes)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scales", default=f"{SMALL_SCALE},0.5,1.0", help="comma-separated image scales")
    p.add_argument("--frames", type=int, default=3, help="frames rendered per scale and scene")
    p.add_argument("--world", choices=WORLDS, default="fixed", help="the synthetic world rendered")
    p.add_argument("--scenes", type=int, default=1, help="drives rendered per scale (each its own look)")
    a = p.parse_args(argv)
    if a.frames < 1 or a.scenes < 1:
        p.error("--frames and --scenes must be >= 1")
    print_machine()
    for scale in (float(s) for s in a.scales.split(",")):
        per_frame = render_seconds(scale, a.frames, world=a.world, scenes=a.scenes)
        w, h = round(1600 * scale), round(900 * scale)
        note = ""
        if scale == SMALL_SCALE:
            note = f"  (budget {SMALL_BUDGET_S} s: {'ok' if per_frame < SMALL_BUDGET_S else 'OVER'})"
        print(f"scale {scale:g} ({w}x{h}): {per_frame:.3f} s CPU per frame of six images{note}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
