"""``maptr-convert-nuscenes --dataroot D --version V --scenes ... OUT``: nuScenes scenes as rosbag2
MCAP bags, one per scene.

See :mod:`maptr_ros.bag.nuscenes_to_bag` for the bags' contents. Exit codes:
:mod:`maptr_ros.cli_errors` (1: a missing folder, a truncated table naming its file, an unknown
scene...).
"""

from __future__ import annotations

import argparse

from maptr_ros.cli_errors import cli_main
from maptr_ros.tools.common_args import take_out_folder, tool_parser

PROG = "maptr-convert-nuscenes"


def build_parser() -> argparse.ArgumentParser:
    p = tool_parser(PROG, __doc__)
    p.add_argument("--dataroot", required=True, help="nuScenes root (holds <version>/ and maps/)")
    p.add_argument("--version", default="v1.0-mini", help="table version (default v1.0-mini)")
    p.add_argument("--scenes", nargs="*", default=[], help="scene names (default: all)")
    p.add_argument(
        "--output-frame",
        default=None,
        help="frame of /map/gt, /map/gt_lanes and /map/gt_drivable (default: output_frame of "
        "config/map_node.yaml)",
    )
    p.add_argument("--keyframes-only", action="store_true", help="only the 2 Hz key frames")
    p.add_argument("out", nargs="?", help="folder for the bags (one sub-folder per scene)")
    return p


@cli_main(PROG)
def main(argv=None) -> int:
    from maptr_ros.bag.nuscenes_to_bag import convert

    p = build_parser()
    a = p.parse_args(argv)
    take_out_folder(p, a, "scenes")
    convert(a.dataroot, a.version, a.scenes, a.out, a.output_frame, a.keyframes_only)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
