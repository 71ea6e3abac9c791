"""Topic names of the bag tools (docs/DESIGN.md "ROS topics"), camera discovery and the node's
parameters as the tools read them (frame and camera names: :mod:`maptr_ros.vocabulary`).

Bags written here use lower-case camera names: ``/cam_front/image_raw/compressed``,
``/cam_front/camera_info``, frames ``map``, ``base_link``, ``lidar_top``, ``cam_front``...
Bags of other converters (``/CAM_FRONT/image_rect_compressed``, upper-case frames) are found by
:func:`find_cameras`, which matches the wanted cameras (the node's ``cameras``: six nuScenes
cameras, seven AV2 ring cameras, ...) by the first topic component, any case.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from maptr_ros.vocabulary import DRIVABLE_TOPIC, ELEMENTS_TOPIC, LANES_TOPIC, LOCAL_MAP_TOPIC, MARKERS_TOPIC

from . import messages as M

TF = "/tf"
TF_STATIC = "/tf_static"
GT = "/map/gt"
ELEMENTS = "/" + ELEMENTS_TOPIC
MARKERS = "/" + MARKERS_TOPIC
LANES = "/" + LANES_TOPIC
DRIVABLE = "/" + DRIVABLE_TOPIC
LOCAL_MAP = "/" + LOCAL_MAP_TOPIC
GT_LANES = "/map/gt_lanes"
"""Lane ground truth (``maptr_msgs/LaneArray`` in the GT's frame, the stamp of its set)."""
GT_DRIVABLE = "/map/gt_drivable"
"""Drivable-area ground truth (``nav_msgs/OccupancyGrid``: 0 road, 100 off the road, -1 unknown)."""
GT_TOPICS = (GT, GT_LANES, GT_DRIVABLE)
"""Ground truth topics: never played, copied into replay outputs as they are."""
DIAGNOSTICS = "/diagnostics"
REPLAY_LOG = "/replay/published"  # std_msgs/Header per replayed image: stamp + topic, log time = send time

GT_MODEL_NAME = "ground_truth"
"""``model_name`` of ``/map/gt`` messages (planar ground truth: scored with the 2-D Chamfer AP)."""
GT_3D_MODEL_NAME = "ground_truth_3d"
"""``model_name`` of ``/map/gt`` messages whose heights are part of the truth (AV2 bags): scored
with the 3-D Chamfer AP."""

_IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
_REPO_CONFIG = Path(__file__).resolve().parents[2] / "config"


def image_topic(cam: str, compressed: bool = True) -> str:
    """``/<cam>/image_raw/compressed`` (or ``/<cam>/image_raw``), lower-case camera name."""
    return f"/{cam.lower()}/image_raw" + ("/compressed" if compressed else "")


def info_topic(cam: str) -> str:
    return f"/{cam.lower()}/camera_info"


def conventional_topic(topic: str, msgtype: str) -> str:
    """The project's name for a camera topic of another converter's layout (``/CAM_FRONT/raw`` ->
    ``/cam_front/image_raw``); other topics unchanged."""
    cam = topic.strip("/").split("/")[0].lower()
    if msgtype in (M.COMPRESSED_IMAGE, M.IMAGE):
        return image_topic(cam, compressed=msgtype == M.COMPRESSED_IMAGE)
    if msgtype == M.CAMERA_INFO:
        return info_topic(cam)
    return topic


@dataclass(frozen=True)
class CameraTopics:
    """One camera of a bag: canonical (lower-case) name, its image and camera_info topics."""

    name: str
    image: str
    image_type: str
    info: str | None


def find_cameras(topics: dict, cameras: Sequence[str]) -> list[CameraTopics]:
    """The wanted ``cameras`` of a bag from its topic -> type map, in the order of ``cameras``.

    A camera is a topic of type ``CompressedImage`` or ``Image`` whose first component names it
    (``/cam_front/...``, ``/CAM_FRONT/...``, ``/ring_front_center/...``); its camera_info is the
    ``CameraInfo`` topic with the same first component. Compressed streams are preferred over raw
    ones. ``cameras``: the names (any case; the node's ``cameras`` parameter, or a model's
    ``cam_names``).

    Raises:
        ValueError: a wanted camera is missing, listing what the bag has.
    """
    wanted = [c.lower() for c in cameras]
    images, infos = {}, {}
    for topic, msgtype in sorted(topics.items()):
        cam = topic.strip("/").split("/")[0].lower()
        if msgtype in _IMAGE_TYPES:
            old = images.get(cam)
            if old is None or (old[1] != _IMAGE_TYPES[0] and msgtype == _IMAGE_TYPES[0]):
                images[cam] = (topic, msgtype)
        elif msgtype == _INFO_TYPE:
            infos[cam] = topic
    missing = [c for c in wanted if c not in images]
    if missing:
        raise ValueError(
            f"no image topic for camera(s) {missing}; image topics in the bag: "
            f"{sorted(t for t, m in topics.items() if m in _IMAGE_TYPES)}"
        )
    return [CameraTopics(c, images[c][0], images[c][1], infos.get(c)) for c in wanted]


def node_config_path() -> Path:
    """``config/map_node.yaml`` of the installed package (share), else of the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("maptr_ros")) / "config" / "map_node.yaml"
        if path.is_file():
            return path
    except Exception:
        pass
    return _REPO_CONFIG / "map_node.yaml"


def node_params(params_file: str | Path | None = None):
    """The node's parameters as :class:`maptr_ros.ros.node_params.NodeParams`: the defaults,
    overridden by ``params_file`` (default: config/map_node.yaml when present), read the way the
    node reads them (:meth:`NodeParams.from_yaml`; ValueError naming the file)."""
    from maptr_ros.ros.node_params import NodeParams

    path = Path(params_file) if params_file else node_config_path()
    if params_file is None and not path.is_file():
        return NodeParams()
    return NodeParams.from_yaml(path)
