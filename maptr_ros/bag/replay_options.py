"""The settings of one replay and what the live and the offline replay share: the played window,
the copied topics and the output bag's ``custom_data``."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from . import messages as M
from .io import BagReader

STATUS_KEY = "maptr.status"
"""``custom_data`` key of a recording's outcome: ``complete`` or ``failed: <why>``."""
INPUT_PROBLEMS_KEY = "maptr.input_problems"
"""``custom_data`` key listing (JSON) what was damaged in the input bag (salvaged messages)."""


@dataclass
class ReplayOptions:
    """Settings of one replay (CLI flags of the same names)."""

    rate: float = 1.0
    start_s: float | None = None  # seconds after the bag's first message
    stop_s: float | None = None
    remap: list = field(default_factory=list)  # ["OLD:=NEW", ...]
    conventional_names: bool = False
    static_from_tf: bool = False
    offline: bool = False
    start_node: bool = False
    model_file: str | None = None
    params_file: str | None = None
    node_params: list = field(default_factory=list)  # ["name:=value", ...] for the node
    domain_id: int | None = None
    wait_s: float = 120.0  # for the node to come up (model loading)
    drain_s: float = 5.0  # quiet time after the last input before stopping
    progress: bool = True
    namespace: str = ""  # live: the node runs in this namespace (-r __ns:=...); "" = root


def played_window(reader: BagReader, opt: ReplayOptions) -> tuple[int, int | None, int]:
    """(first log time of the bag, start ns, stop ns or None) of the replay window."""
    first = next(reader.messages(), None)
    if first is None:
        raise ValueError(f"{reader.path}: the bag holds no messages")
    t0 = first.log_time
    start = t0 + int((opt.start_s or 0.0) * 1e9)
    stop = None if opt.stop_s is None else t0 + int(opt.stop_s * 1e9)
    if stop is not None and stop <= start:
        raise ValueError(f"--stop ({opt.stop_s}) must come after --start ({opt.start_s or 0})")
    return t0, start, stop


def copied_topics(played: dict) -> set:
    """Played topics that are also copied into the output bag (small ones: tf and camera_info)."""
    return {t for t, m in played.items() if m in (M.TF_MESSAGE, M.CAMERA_INFO)}


def outcome_data(reader: BagReader, error: BaseException | None = None) -> dict:
    """``custom_data`` a recording gets when the replay ends: its status and the input bag's damage
    (:attr:`BagReader.problems`, known only once its messages were read)."""
    lines = str(error).strip().splitlines() if error is not None else []
    why = lines[0][:300] if lines else type(error).__name__
    status = "complete" if error is None else f"failed: {why}"
    return {STATUS_KEY: status, INPUT_PROBLEMS_KEY: json.dumps(list(reader.problems))}


def node_image_topic(params, camera: str) -> str:
    """The image topic the node (``params``, root namespace) subscribes for ``camera``."""
    template = params.image_topic if params.compressed else params.raw_image_topic
    return params.topic(template, camera)


def camera_topics(params, remap: dict, played) -> dict:
    """{camera: the played image topic the node gets its images from, or None} for the node's
    cameras: the node's own topic when it is played, else the topic a ``--remap`` renamed it to
    (the node is remapped the same way, e.g. in a launch file's ``remaps``)."""
    played = set(played)
    out = {}
    for cam in params.cameras:
        topic = node_image_topic(params, cam)
        renamed = remap.get(topic)
        out[cam] = topic if topic in played else (renamed if renamed in played else None)
    return out


DDS_KEYS = (
    "ROS_DOMAIN_ID",
    "RMW_IMPLEMENTATION",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
    "ROS_AUTOMATIC_DISCOVERY_RANGE",
)
"""Environment variables that decide whom a ROS process talks to (recorded with a live replay)."""


def dds_settings(env) -> dict:
    """{variable: value} of :data:`DDS_KEYS` set in ``env``."""
    return {k: env[k] for k in DDS_KEYS if env.get(k)}


def custom_data(bag, opt: ReplayOptions, mode: str, params, cameras: dict | None = None) -> dict:
    """``custom_data`` of a recording: the input bag and the replay's settings; ``cameras``
    (live): {camera: played image topic} of the node's cameras (:func:`camera_topics`)."""
    extra = {}
    if cameras is not None:
        extra = {
            "maptr.camera_topics": json.dumps({c: t for c, t in cameras.items() if t}),
            "maptr.anchor_topic": cameras.get(params.anchor_camera) or "",
        }
    return extra | {
        "maptr.input_bag": str(Path(bag).resolve()),
        "maptr.mode": mode,
        "maptr.rate": opt.rate,
        "maptr.start_s": opt.start_s,
        "maptr.stop_s": opt.stop_s,
        "maptr.remap": json.dumps(opt.remap),
        "maptr.conventional_names": opt.conventional_names,
        "maptr.static_from_tf": opt.static_from_tf,
        "maptr.anchor_camera": params.anchor_camera,
        "maptr.sync_slop_s": params.sync_slop_s,
        "maptr.cameras": json.dumps(params.cameras),
        "maptr.image_topic": params.image_topic if params.compressed else params.raw_image_topic,
        "maptr.namespace": opt.namespace,
    }


GLOBAL_TOPICS = ("/tf", "/tf_static", "/diagnostics")
"""Topics a namespaced node still uses in the root namespace (REP 105 tf, diagnostics aggregators)."""


def in_namespace(namespace: str, topic: str) -> str:
    """``topic`` (absolute, as the bag and the recording name it) as a node in ``namespace`` sees it:
    ``/perception`` + ``/map/elements``; global topics stay as they are."""
    ns = namespace.strip().rstrip("/")
    if not ns or topic in GLOBAL_TOPICS:
        return topic
    return (ns if ns.startswith("/") else "/" + ns) + topic
