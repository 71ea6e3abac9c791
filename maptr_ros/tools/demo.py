"""``maptr-demo``: the whole system end to end on a synthetic drive (make a demo bag, replay it
through ``map_node``, score the recording, draw it), everything in one folder.

See :mod:`maptr_ros.demo`. Exit codes: :mod:`maptr_ros.cli_errors`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from maptr_ros.cli_errors import cli_main
from maptr_ros.tools.common_args import add_node_args, tool_parser

PROG = "maptr-demo"


def build_parser() -> argparse.ArgumentParser:
    from maptr_ros.bag.demo_bag import DEMO_FRAMES, DEMO_IMAGE_SCALE, DEMO_KIND, DEMO_SEED
    from maptr_ros.demo import DEMO_RATE

    p = tool_parser(PROG, __doc__)
    p.add_argument("--out-dir", default=None, help="output folder (default: ./maptr_demo_<date>_<time>)")
    p.add_argument(
        "--frames", type=int, default=DEMO_FRAMES, help=f"frames at 12 Hz (default {DEMO_FRAMES} = 4 s)"
    )
    p.add_argument(
        "--image-scale",
        type=float,
        default=DEMO_IMAGE_SCALE,
        help=f"camera image size relative to 1600x900 (default {DEMO_IMAGE_SCALE})",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=DEMO_RATE,
        help=f"replay speed (default {DEMO_RATE}: 3 frame sets/s for a CPU)",
    )
    p.add_argument("--seed", type=int, default=DEMO_SEED, help="synthetic world seed")
    p.add_argument(
        "--kind",
        default=DEMO_KIND,
        choices=("road", "tjunction", "crossing"),
        help=f"road layout of the drive (default: {DEMO_KIND})",
    )
    p.add_argument(
        "--offline", action="store_true", help="run the pipeline in-process instead of through the ROS node"
    )
    p.add_argument(
        "--namespace",
        default="",
        help="run the node in this namespace, e.g. /perception (as a launch file would put it)",
    )
    add_node_args(p, domain_help="ROS_DOMAIN_ID for the node and the replay (default: a random one)")
    return p


@cli_main(PROG)
def main(argv=None) -> int:
    from maptr_ros.demo import run_demo

    p = build_parser()
    a = p.parse_args(argv)
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    out_dir = Path(a.out_dir or time.strftime("maptr_demo_%Y%m%d_%H%M%S")).resolve()
    if (out_dir / "demo_bag").exists() or (out_dir / "recording").exists():
        p.error(f"{out_dir} holds an earlier demo; give a new --out-dir")
    print(f"maptr-demo: outputs go to {out_dir}")
    t0 = time.time()
    report = run_demo(
        out_dir,
        a.frames,
        a.image_scale,
        a.rate,
        a.model_file,
        a.seed,
        a.offline,
        a.node_params,
        a.domain_id,
        a.kind,
        a.namespace,
    )
    acc = report["accuracy"].get("all_frames", {})
    print(
        f"\ndone in {time.time() - t0:.0f} s: mAP {acc.get('mAP', float('nan')):.4f}; "
        f"outputs in {out_dir} (score.json, pictures/, recording/, demo_bag/)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
