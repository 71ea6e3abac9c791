"""Preview of the synthetic world: ``python -m maptr_ros.data.synthetic --out preview.png``.

Renders frames of one scene and writes one PNG per frame (cameras with the GT projected + BEV).
"""

from __future__ import annotations

import argparse
import os

from tqdm import tqdm

from ...cli_errors import cli_main

PROG = "python -m maptr_ros.data.synthetic"


@cli_main(PROG)
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--split", default="val", choices=("train", "val"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scene", type=int, default=0)
    p.add_argument("--frames", type=int, default=1, help="frames of the scene to draw (12 Hz)")
    p.add_argument("--kind", choices=("road", "tjunction", "crossing"), default=None)
    p.add_argument("--scale", type=float, default=0.4, help="image scale (1.0 = 1600x900)")
    p.add_argument("--out", default="synthetic_preview.png", help="PNG path; frame k > 0 gets a _k suffix")
    a = p.parse_args(argv)
    from ...viz.sample import draw_sample
    from ...viz.tile import save_png
    from .dataset import SyntheticDataset

    ds = SyntheticDataset(
        a.split,
        num_scenes=a.scene + 1,
        frames_per_scene=a.frames,
        seed=a.seed,
        image_scale=a.scale,
        kind=a.kind,
    )
    stem, ext = os.path.splitext(a.out)
    for k in tqdm(range(a.frames), desc="rendering", unit="frame"):
        sample = ds[a.scene * a.frames + k]
        path = a.out if k == 0 else f"{stem}_{k}{ext or '.png'}"
        save_png(path, draw_sample(sample))
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
