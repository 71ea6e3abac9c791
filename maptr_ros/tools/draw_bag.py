"""``maptr-draw-bag OUT``: pictures of a recorded replay (BEV PNGs, camera PNGs, a video).

See :mod:`maptr_ros.bag.draw`. Exit codes: :mod:`maptr_ros.cli_errors`.
"""

from __future__ import annotations

import argparse

from maptr_ros.cli_errors import cli_main
from maptr_ros.tools.common_args import beside, tool_parser

PROG = "maptr-draw-bag"


def build_parser() -> argparse.ArgumentParser:
    p = tool_parser(PROG, __doc__)
    p.add_argument("bag", help="output bag of maptr-replay")
    p.add_argument("--out-dir", default=None, help="picture folder (default: <bag>_pictures)")
    p.add_argument("--input", default=None, help="input bag (default: the one the replay played)")
    p.add_argument("--every", type=int, default=12, help="PNG of every N-th frame (default 12)")
    p.add_argument("--no-video", dest="video", action="store_false")
    p.add_argument("--no-cameras", dest="cameras", action="store_false")
    p.add_argument(
        "--score-threshold",
        type=float,
        default=None,
        help="draw outputs with at least this score (default: all recorded)",
    )
    return p


@cli_main(PROG)
def main(argv=None) -> int:
    from maptr_ros.bag.draw import draw_bag

    a = build_parser().parse_args(argv)
    out_dir = a.out_dir or beside(a.bag, "pictures")
    info = draw_bag(a.bag, out_dir, a.input, a.every, a.video, a.cameras, a.score_threshold)
    print(
        f"wrote {len(info['png'])} PNGs to {out_dir}"
        + (f" and the video {info['video']}" if info["video"] else "")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
