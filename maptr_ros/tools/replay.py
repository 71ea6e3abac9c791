"""``maptr-replay BAG``: play a bag into the map node through real DDS (or, ``--offline``, through the
node's pipeline in-process) and record what it publishes.

See :mod:`maptr_ros.bag.replay` (live) and :mod:`maptr_ros.bag.offline` for what the output bag
holds. Exit codes: :mod:`maptr_ros.cli_errors` (1: unreadable bag, node failure, no output).
"""

from __future__ import annotations

import argparse
import json

from maptr_ros.bag.replay_options import ReplayOptions
from maptr_ros.cli_errors import cli_main
from maptr_ros.tools.common_args import add_node_args, beside, tool_parser

PROG = "maptr-replay"


def build_parser() -> argparse.ArgumentParser:
    d = ReplayOptions()  # the defaults' one home
    p = tool_parser(PROG, __doc__)
    p.add_argument(
        "bag", help="input bag: rosbag2 folder, .mcap file (ROS 2, Foxglove protobuf, ROS 1) or ROS 1 .bag"
    )
    p.add_argument("--out", help="output bag folder (default: <bag>_replay, must not exist)")
    p.add_argument(
        "--rate",
        type=float,
        default=d.rate,
        help=f"playback speed factor (default {d.rate}: real time; a node slower than the bag "
        "drops frame sets, and the replay then names a rate it keeps up with)",
    )
    p.add_argument(
        "--start",
        dest="start_s",
        type=float,
        default=d.start_s,
        help="start this many seconds after the bag's first message",
    )
    p.add_argument(
        "--stop",
        dest="stop_s",
        type=float,
        default=d.stop_s,
        help="stop this many seconds after the bag's first message",
    )
    p.add_argument(
        "--remap", action="append", default=[], metavar="OLD:=NEW", help="rename a topic (repeatable)"
    )
    p.add_argument(
        "--conventional-names",
        action="store_true",
        help="camera topics to /<cam>/image_raw/compressed, /<cam>/camera_info and "
        "frame ids to lower case (bags of other nuScenes converters; where such a "
        "bag has no lidar_top transform add --node-param "
        "rig_file:=config/rig_nuscenes.yaml)",
    )
    p.add_argument(
        "--static-from-tf", action="store_true", help="publish constant /tf transforms once on /tf_static"
    )
    p.add_argument(
        "--offline",
        action="store_true",
        help="run the pipeline in-process over every frame set (no DDS, no drops)",
    )
    p.add_argument(
        "--start-node",
        action="store_true",
        help="start map_node (ros2 run maptr_ros map_node) in a private local-only DDS set-up "
        "(shared memory, a domain of its own or --domain-id)",
    )
    p.add_argument(
        "--params-file", default=d.params_file, help="node parameter YAML (default: config/map_node.yaml)"
    )
    p.add_argument(
        "--namespace",
        default=d.namespace,
        help="live: the node runs in this namespace (-r __ns:=NS); inputs are played and outputs "
        "recorded under it (/tf, /tf_static, /diagnostics stay global); the recording keeps the "
        "bag's names",
    )
    add_node_args(
        p,
        domain_help="ROS_DOMAIN_ID to use; without --start-node only the domain changes (the "
        "caller's DDS profile, discovery range and RMW stay)",
    )
    p.add_argument(
        "--wait", dest="wait_s", type=float, default=d.wait_s, help="seconds to wait for the node to come up"
    )
    p.add_argument(
        "--drain",
        dest="drain_s",
        type=float,
        default=d.drain_s,
        help="seconds of silence after the last input before stopping",
    )
    p.add_argument("--no-progress", dest="progress", action="store_false", default=d.progress)
    return p


@cli_main(PROG)
def main(argv=None) -> int:
    a = vars(build_parser().parse_args(argv))
    bag, out = a.pop("bag"), a.pop("out")
    out = out or beside(bag, "replay")
    opt = ReplayOptions(**a)
    if opt.offline:
        from maptr_ros.bag.offline import replay_offline

        summary = replay_offline(bag, out, opt)
    else:
        from maptr_ros.bag.replay import replay_live

        summary = replay_live(bag, out, opt)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
