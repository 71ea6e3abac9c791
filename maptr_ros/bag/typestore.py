"""The rosbags type store used by every bag tool: ROS 2 Jazzy types plus ``maptr_msgs``.

The ``maptr_msgs`` definitions are read from the installed package share
(``<prefix>/share/maptr_msgs/msg/*.msg``) and, when the package is not installed, from the
source tree (``msg_defs/maptr_msgs/msg``). Types found only in a bag (its own schema text) are
added with :func:`register_msgdef`.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

_SOURCE_MSG_DIR = Path(__file__).resolve().parents[2] / "msg_defs" / "maptr_msgs" / "msg"

ELEMENT_ARRAY = "maptr_msgs/msg/MapElementArray"
ELEMENT = "maptr_msgs/msg/MapElement"
LANE_ARRAY = "maptr_msgs/msg/LaneArray"
LANE = "maptr_msgs/msg/Lane"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
"""A ROS 2 Jazzy type (in the store already); named here with the ``maptr_msgs`` lane types."""


def maptr_msg_dir() -> Path:
    """Folder holding ``MapElement.msg`` and ``MapElementArray.msg`` (share first, then source)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory("maptr_msgs")) / "msg"
        if (share / "MapElementArray.msg").is_file():
            return share
    except Exception:
        pass
    if (_SOURCE_MSG_DIR / "MapElementArray.msg").is_file():
        return _SOURCE_MSG_DIR
    raise FileNotFoundError(f"maptr_msgs message definitions not found (ament index or {_SOURCE_MSG_DIR})")


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Jazzy type store with the ``maptr_msgs`` types registered (shared, built once)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(maptr_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"maptr_msgs/msg/{path.stem}"))
    store.register(types)
    return store


_SEPARATOR = re.compile(r"^=+\s*$", re.M)
_MSG_HEADER = re.compile(r"^MSG:\s*(\S+)\s*$", re.M)


def _normalise_name(name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def register_msgdef(store: Typestore, msgtype: str, msgdef: str) -> None:
    """Register ``msgtype`` (and its dependencies) from a bag's ``ros2msg`` schema text.

    The schema text is the message definition followed by ``===`` separated ``MSG: pkg/Type``
    blocks for every type it uses (the rosbag2 / MCAP convention). Types already known keep
    their definitions.
    """
    if msgtype in store.fielddefs:
        return
    blocks = _SEPARATOR.split(msgdef)
    types = {}
    for i, block in enumerate(blocks):
        if i == 0:
            name, text = msgtype, block
        else:
            match = _MSG_HEADER.search(block)
            if not match:
                continue
            name, text = _normalise_name(match.group(1)), block[match.end() :]
        if name not in store.fielddefs:
            types.update(get_types_from_msg(text, name))
    store.register(types)
