"""``maptr-preview-world``: pictures of the synthetic world.

    maptr-preview-world --out preview.png [--world randomised] [--split holdout] [--scene 3 --frames 2]

Renders frames of one scene and writes one PNG per frame (cameras with the GT projected + BEV).
``--sheet N`` instead writes one contact sheet: the front cameras of the first frame of scenes
0..N-1, one row per scene, labelled with the scene's image size (e.g. to look at the randomised
world: ``--world randomised --split holdout --sheet 6``).
"""

from __future__ import annotations

import argparse
import os

from tqdm import tqdm

from maptr_ros.cli_errors import cli_main
from maptr_ros.data.synthetic.dataset import SPLITS, WORLDS
from maptr_ros.viz.sheet import contact_sheet

PROG = "maptr-preview-world"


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
    from maptr_ros.data.synthetic.dataset import SyntheticDataset
    from maptr_ros.viz.sample import draw_sample
    from maptr_ros.viz.tile import save_png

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
