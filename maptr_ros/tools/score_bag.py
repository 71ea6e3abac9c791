"""``maptr-score-bag OUT``: score a recorded replay (accuracy against ``/map/gt``, latency, drops).

``--nuscenes DATAROOT --version V`` scores against the official MapTRv2 ground truth of the key
frames built from a nuScenes dataroot instead (recordings of bags without ``/map/gt``, e.g. those
of foxglove/nuscenes2mcap; :mod:`maptr_ros.bag.nuscenes_gt`). See :mod:`maptr_ros.bag.score`. Exit codes: :mod:`maptr_ros.cli_errors` (1: unreadable bag, a
recording without outputs or without ground truth, a failed replay).
"""

from __future__ import annotations

import argparse
import json

from maptr_ros.cli_errors import ToolError, cli_main

PROG = "maptr-score-bag"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("bag", help="output bag of maptr-replay")
    gt = p.add_mutually_exclusive_group()
    gt.add_argument("--gt", default=None, help="take /map/gt from this bag instead")
    gt.add_argument(
        "--nuscenes",
        default=None,
        metavar="DATAROOT",
        help="build the ground truth of each output's key frame from this nuScenes dataroot "
        "(tables and maps/expansion) instead",
    )
    p.add_argument("--version", default="v1.0-trainval", help="nuScenes table version for --nuscenes")
    p.add_argument("--json", default=None, help="write the report as JSON here")
    p.add_argument("--thresholds", default="0.5,1.0,1.5", help="Chamfer thresholds in metres")
    return p


@cli_main(PROG)
def main(argv=None) -> int:
    from maptr_ros.bag.score import format_report, score_bag

    p = build_parser()
    a = p.parse_args(argv)
    try:
        thresholds = tuple(float(t) for t in a.thresholds.split(","))
    except ValueError:
        p.error(f"--thresholds must be comma-separated numbers, got {a.thresholds!r}")
    source = None
    if a.nuscenes:
        from maptr_ros.bag.nuscenes_gt import nuscenes_gt_source

        source = nuscenes_gt_source(a.nuscenes, a.version)
    report = score_bag(a.bag, a.gt, thresholds, gt_source=source)
    print(format_report(report))
    if a.json:
        try:
            with open(a.json, "w") as f:
                json.dump(report, f, indent=1)
        except OSError as exc:
            raise ToolError(f"{a.json}: cannot write the report ({exc.strerror})") from exc
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
