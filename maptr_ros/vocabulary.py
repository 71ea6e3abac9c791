"""The project's shared vocabulary: class names and ids, shapes of classes, colours, camera order,
frames, the perception range, fault kinds, diagnostic key names and the default score threshold.

Every module takes these facts from here; nothing else defines them. Pure Python (no ROS, no torch).
"""

from __future__ import annotations

# --------------------------------------------------------------------------------- classes
CLASS_NAMES = ("divider", "ped_crossing", "boundary", "centerline")
"""Class id -> name for every model config (a 3-class config uses the first three)."""

CLASS_IDS = {name: i for i, name in enumerate(CLASS_NAMES)}
"""Class name -> id."""

CLOSED_CLASSES = frozenset({"ped_crossing"})
"""Classes whose points form a closed polygon."""

DIRECTED_CLASSES = frozenset({"centerline"})
"""Classes whose point order is the driving direction."""

DEFAULT_SCORE_THRESHOLD = 0.3
"""Score threshold of every class unless configured otherwise (node, tools, pictures)."""

CLASS_COLORS_RGB = {
    "divider": (255, 150, 0),  # orange
    "ped_crossing": (20, 120, 230),  # blue
    "boundary": (220, 40, 40),  # red
    "centerline": (60, 180, 60),  # green
}
"""One palette for markers and pictures, 0..255 RGB by class name."""

FALLBACK_COLORS_RGB = ((200, 50, 200), (50, 200, 200), (200, 200, 50))
"""Colours of classes outside :data:`CLASS_NAMES`, by class id."""


def class_name(class_id: int, class_names=CLASS_NAMES) -> str:
    """Name of ``class_id`` in ``class_names``, ``"class_<id>"`` where it has none."""
    i = int(class_id)
    return class_names[i] if 0 <= i < len(class_names) else f"class_{i}"


def is_closed(name: str) -> bool:
    return name in CLOSED_CLASSES


def is_directed(name: str) -> bool:
    return name in DIRECTED_CLASSES


def class_color_rgb(class_id: int, name: str | None = None) -> tuple[int, int, int]:
    """0..255 RGB of a class (by name when known, else by id in :data:`CLASS_NAMES`)."""
    name = name if name is not None else class_name(class_id)
    if name in CLASS_COLORS_RGB:
        return CLASS_COLORS_RGB[name]
    return FALLBACK_COLORS_RGB[int(class_id) % len(FALLBACK_COLORS_RGB)]


def class_color_bgr(class_id: int, name: str | None = None) -> tuple[int, int, int]:
    """0..255 BGR (OpenCV order) of a class."""
    r, g, b = class_color_rgb(class_id, name)
    return b, g, r


def class_color_rgba(class_id: int, name: str | None = None, alpha: float = 1.0) -> tuple:
    """0..1 RGBA floats (``std_msgs/ColorRGBA``) of a class."""
    r, g, b = class_color_rgb(class_id, name)
    return r / 255.0, g / 255.0, b / 255.0, float(alpha)


# --------------------------------------------------------------------------------- cameras
CAM_NAMES = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
"""The nuScenes / MapTRv2 camera order (model input order)."""

ROS_CAMERA_NAMES = tuple(name.lower() for name in CAM_NAMES)
"""The same cameras as ROS names (topics ``/cam_front/...``, frames ``cam_front``)."""

AV2_CAM_NAMES = (
    "ring_front_center",
    "ring_front_right",
    "ring_front_left",
    "ring_rear_right",
    "ring_rear_left",
    "ring_side_right",
    "ring_side_left",
)
"""The 7 Argoverse 2 ring cameras in the official MapTRv2 AV2 order (model input order; also
their ROS names and frames)."""

# --------------------------------------------------------------------------------- frames
BASE_FRAME = "base_link"
LIDAR_FRAME = "lidar_top"
MAP_FRAME = "map"
ODOM_FRAME = "odom"
MODEL_LIDAR_POSE_KEY = "lidar2ego"
"""Key of a model file's meta holding the pose (4x4 nested lists) of the frame the model works in
(its "lidar" frame) in the ego frame: nuScenes ``lidar_top`` when absent; the identity for
Argoverse 2 models, whose frame is the ego frame."""

# --------------------------------------------------------------------------------- topics
ELEMENTS_TOPIC = "map/elements"
MARKERS_TOPIC = "map/markers"
LOCAL_MAP_TOPIC = "map/local"
LANES_TOPIC = "map/lanes"
DRIVABLE_TOPIC = "map/drivable"
"""The node's output topics, relative names (a namespace moves them); bags and listeners name
them in the root namespace with a leading ``/``."""

# --------------------------------------------------------------------------------- space
PC_RANGE = (-15.0, -30.0, -10.0, 15.0, 30.0, 10.0)
"""The nuScenes perception range of MapTRv2 in the lidar frame, metres: (x_min, y_min, z_min,
x_max, y_max, z_max), x right in [-15, 15], y forward in [-30, 30]. The default of every model
config, of the dense GT masks, of the BEV pictures and (its x / y extent) of the nuScenes GT patch."""

PV_GROUND_Z = -1.6
"""Height of a 2-D map in the lidar frame (metres): where the PV mask draws it and PV cross-attention
lifts its reference points (the official PV-mask value)."""

# --------------------------------------------------------------------------------- faults
FAULT_KINDS = (
    "decode",
    "wrong_size",
    "missing_camera_info",
    "missing_transform",
    "stale_transform",
    "nonfinite_output",
    "bad_input",
    "inference",
    "lanes",
)
"""Fault kinds the node counts (keys of ``NodeStats.faults`` and of the faults diagnostics)."""

INPUT_FAULT_KINDS = ("bad_input",)
"""Faults of single input messages (a rejected camera_info or transform), not of a frame set."""

OUTPUT_FAULT_KINDS = ("lanes",)
"""Faults of a derived output (lanes, drivable grid) of a set whose elements were published."""

SET_FAULT_KINDS = tuple(k for k in FAULT_KINDS if k not in INPUT_FAULT_KINDS + OUTPUT_FAULT_KINDS)
"""Faults that end one frame set without output."""


# --------------------------------------------------------------------------------- diagnostics
class DiagKey:
    """Key names of the node's ``/diagnostics`` values (written by the node, read by the scorer)."""

    # status names are "<node name>: <suffix>"
    INPUTS = "inputs"
    INFERENCE = "inference"
    FAULTS = "faults"
    # inputs
    SETS_COMPLETE = "sets_complete"
    SETS_INCOMPLETE = "sets_incomplete"
    OUT_OF_ORDER = "out_of_order_frames"
    WAITING_FOR = "waiting_for"
    # inference counters
    OUTPUT_HZ = "output_hz"
    PUBLISHED = "published"
    DROPPED = "dropped"
    NO_SUBSCRIBERS = "no_subscribers"
    WAITING = "waiting"
    # time jumps of the inputs (image or /tf stamps far off their stream: an outlier dropped or a
    # clock step back that reset the synchroniser / a transform history)
    TIME_JUMPS = "time_jumps"
    COUNTERS = (PUBLISHED, DROPPED, NO_SUBSCRIBERS, WAITING, TIME_JUMPS)
    # whether ego motion between exposures is compensated, persistent warnings
    # (a lidar frame on tf away from the model's, distortion ignored) and faults in the window
    MOTION_COMPENSATION = "motion_compensation"
    FAULT_WINDOW_S = "fault_window_s"

    @staticmethod
    def note(key: str) -> str:
        return f"note/{key}"

    @staticmethod
    def recent(kind: str) -> str:
        return f"recent/{kind}"

    @staticmethod
    def rate(camera: str) -> str:
        return f"rate_hz/{camera}"

    @staticmethod
    def missing(camera: str) -> str:
        return f"missing/{camera}"

    @staticmethod
    def latency(stage: str) -> str:
        return f"latency_ms/{stage}"

    @staticmethod
    def latency_max(stage: str) -> str:
        return f"latency_max_ms/{stage}"

    @staticmethod
    def last_fault(kind: str) -> str:
        return f"last/{kind}"

    @staticmethod
    def status_name(node_name: str, suffix: str) -> str:
        return f"{node_name}: {suffix}"
