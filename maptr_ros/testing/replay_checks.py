"""What the replay tests share: per-frame node parameters under which the live node and the
offline replay publish the same elements, a tool resolved as ``ros2 run`` resolves it, and the
elements a recording holds."""

from __future__ import annotations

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
]
"""Node parameters of a random-weight model: per-frame outputs, every element published."""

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
