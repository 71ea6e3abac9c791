"""``maptr-make-demo-bag OUT``: a rosbag2 MCAP bag of one synthetic drive.

See :mod:`maptr_ros.bag.demo_bag` for its contents. Exit codes: :mod:`maptr_ros.cli_errors`.
"""

from __future__ import annotations

import argparse

from maptr_ros.cli_errors import cli_main

PROG = "maptr-make-demo-bag"


def build_parser() -> argparse.ArgumentParser:
    from maptr_ros.bag.demo_bag import DEMO_FRAMES, DEMO_IMAGE_SCALE, DEMO_KIND, DEMO_SEED

    p = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.split("\n\n")[0] + " The defaults make the drive of maptr-demo.",
    )
    p.add_argument("out", help="bag folder to create (must not exist)")
    p.add_argument(
        "--frames", type=int, default=DEMO_FRAMES, help=f"frames at 12 Hz (default {DEMO_FRAMES} = 4 s)"
    )
    p.add_argument("--seed", type=int, default=DEMO_SEED, help="synthetic world seed")
    p.add_argument("--split", default="val", choices=("train", "val"))
    p.add_argument(
        "--image-scale",
        type=float,
        default=DEMO_IMAGE_SCALE,
        help=f"image size relative to 1600x900 (default {DEMO_IMAGE_SCALE})",
    )
    p.add_argument(
        "--output-frame",
        default=None,
        help="frame of /map/gt (default: output_frame of config/map_node.yaml)",
    )
    p.add_argument("--jpeg-quality", type=int, default=90)
    p.add_argument(
        "--kind",
        default=DEMO_KIND,
        choices=("road", "tjunction", "crossing", "any"),
        help=f"road layout (default {DEMO_KIND}; any: the synthetic world picks one)",
    )
    return p


@cli_main(PROG)
def main(argv=None) -> int:
    from maptr_ros.bag.demo_bag import write_demo_bag

    a = build_parser().parse_args(argv)
    kind = None if a.kind == "any" else a.kind
    info = write_demo_bag(
        a.out, a.frames, a.seed, a.image_scale, a.split, a.output_frame, a.jpeg_quality, kind=kind
    )
    w, h = info["image_size"]
    print(
        f"wrote {a.out}: {info['frames']} frames x 6 cameras ({w}x{h}), /map/gt in '{info['output_frame']}'"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
