"""What the replay tests share: per-frame node parameters under which the live node and the
offline replay publish the same elements, a tool resolved as ``ros2 run`` resolves it, and the
elements a recording holds."""

from __future__ import annotations

import json
import subprocess

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.io import BagReader
from maptr_ros.ros_process import resolve_executable

PER_FRAME_PARAMS = [
    "torch_threads:=1",
    "tracking:=false",  # per-frame outputs: the live node (latest-frame policy) and offline agree
    "score_threshold.default:=0.0",
    "score_threshold.divider:=0.0",
    "score_threshold.ped_crossing:=0.0",
    "score_threshold.boundary:=0.0",
    "lanes:=false",  # lanes between every query of a random model cost seconds a set
    "drivable:=false",
]
"""Node parameters of a random-weight model: per-frame outputs, every element published, no
lanes or drivable grid (the lane tests turn them on)."""

LIVE_PARAMS = PER_FRAME_PARAMS + ["image_qos:=reliable"]
"""... and reliable image transport: every set the replay sends reaches the node (exact accounting)."""


def tool(name: str) -> str:
    """``ros2 run maptr_ros <name>``, resolved through the ament index."""
    return str(resolve_executable("maptr_ros", name))


def recorded_elements(bag) -> dict:
    """stamp (ns) -> (frame id, [MapElement]) of the ``/map/elements`` messages in ``bag``."""
    out = {}
    for m in BagReader(bag).messages([T.ELEMENTS]):
        msg = m.decode()
        out[M.stamp_ns(msg.header)] = (msg.header.frame_id, M.elements_of(msg))
    return out


def run_live_replay(bag, out, model_file, env: dict, *extra: str, rate="0.5", timeout: float = 180):
    """``maptr-replay BAG --out OUT --start-node --model-file M --rate R`` live into the node it
    starts (on ``env``'s ROS_DOMAIN_ID, with :data:`LIVE_PARAMS`), ``extra`` arguments appended;
    returns the finished ``subprocess.CompletedProcess`` (text output captured)."""
    argv = [
        tool("maptr-replay"),
        str(bag),
        "--out",
        str(out),
        "--start-node",
        "--model-file",
        str(model_file),
        "--rate",
        str(rate),
        "--domain-id",
        env["ROS_DOMAIN_ID"],
        "--no-progress",
        *extra,
    ] + [x for p in LIVE_PARAMS for x in ("--node-param", p)]
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout)


def replay_summary(run) -> dict:
    """The JSON summary a ``maptr-replay`` run printed."""
    return json.loads(run.stdout[run.stdout.index("{") :])
