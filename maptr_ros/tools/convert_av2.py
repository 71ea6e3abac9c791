"""``maptr-convert-av2 --root SPLIT_DIR [--logs ID ...] OUT``: Argoverse 2 sensor logs as rosbag2
MCAP bags, one per log.

See :mod:`maptr_ros.bag.av2_to_bag` for the bags' contents and :mod:`maptr_ros.data.av2` for the
files read. Exit codes: :mod:`maptr_ros.cli_errors` (1: a missing or unreadable file, named; an
unknown log).
"""

from __future__ import annotations

import argparse

from maptr_ros.cli_errors import cli_main
from maptr_ros.tools.common_args import take_out_folder, tool_parser
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, MAP_FRAME

PROG = "maptr-convert-av2"


def build_parser() -> argparse.ArgumentParser:
    p = tool_parser(PROG, __doc__)
    p.add_argument("--root", required=True, help="an AV2 split folder (holds <log id>/), or one log folder")
    p.add_argument("--logs", nargs="*", default=[], help="log ids (default: all)")
    p.add_argument(
        "--output-frame",
        default=BASE_FRAME,
        choices=(BASE_FRAME, LIDAR_FRAME, MAP_FRAME),
        help="frame of /map/gt (default base_link)",
    )
    p.add_argument("out", nargs="?", help="folder for the bags (one sub-folder per log)")
    return p


@cli_main(PROG)
def main(argv=None) -> int:
    from maptr_ros.bag.av2_to_bag import convert

    p = build_parser()
    a = p.parse_args(argv)
    take_out_folder(p, a, "logs")
    convert(a.root, a.logs, a.out, a.output_frame)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
