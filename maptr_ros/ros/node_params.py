"""The map node's deployment parameters: one dataclass, one parser, declared as ROS parameters.

Model parameters (classes, dimensions, normalisation) travel with the model file; everything here
is deployment: topics, thresholds, frames, sync tolerance, QoS. ``config/map_node.yaml`` lists
every field under ``/**: ros__parameters:``; per-class thresholds are the nested parameters
``score_threshold.<class name>`` (``score_threshold.default`` for any other class).

Each field carries its description and, where one exists, its range (:class:`Spec`); the ROS
declaration (:mod:`.param_declaration`), :meth:`NodeParams.validate`, ``ros2 param describe`` and
the parameter table of docs/node.md all follow from them. Values from the node
(:func:`~.param_declaration.read_params`), from a parameter file (:meth:`NodeParams.from_yaml`)
and from ``name:=value`` overrides (:meth:`NodeParams.with_overrides`, parsed like ``-p
name:=value``) go through the same :meth:`NodeParams.from_ros_values`: the same type coercion and
the same validation. The topic parameters are relative names under each camera's name
(:data:`TOPIC_PARAMS`); cameras left at their default follow the model (:mod:`.model_cameras`).
"""

from __future__ import annotations

import array
import dataclasses
import math
import re
import warnings
from dataclasses import dataclass, field

from maptr_ros.engines.names import BACKENDS, PRECISIONS, check_route
from maptr_ros.lanes.config import LaneConfig
from maptr_ros.tracking.tracker import TrackerConfig
from maptr_ros.vocabulary import (
    BASE_FRAME,
    CLASS_NAMES,
    DEFAULT_SCORE_THRESHOLD,
    LIDAR_FRAME,
    ODOM_FRAME,
    ROS_CAMERA_NAMES,
)

THRESHOLD_PREFIX = "score_threshold."
IMAGE_QOS = ("sensor_data", "reliable")
TRACKER = TrackerConfig()
"""The tracker's defaults (its one home): the ``track_*`` parameters start from them."""
LANES = LaneConfig()
"""The lanes' defaults (their one home): ``lanes``, ``drivable``, ``drivable_resolution`` and
``lane_*_width`` start from them."""


@dataclass(frozen=True)
class Spec:
    """What is known about one parameter besides its default.

    Attributes:
        doc: one-line description (``ros2 param describe``).
        lo, hi: inclusive bounds (None = unbounded).
        lo_open: the lower bound itself is excluded (``> lo``).
        choices: the allowed values of a string parameter.
        live: a change applies at once while the node is configured (thresholds, top-k, markers,
            logging); any other parameter is read at ``configure`` only, and a change while the
            node is configured (inactive or active) is refused with the reason.
        item_type: element type of a list parameter (str or float).
    """

    doc: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    choices: tuple = ()
    live: bool = False
    item_type: type = str

    def check(self, name: str, value) -> None:
        """Raise ValueError when ``value`` lies outside the range or the choices (or is NaN)."""
        if self.choices and value not in self.choices:
            raise ValueError(f"parameter '{name}' must be one of {'|'.join(self.choices)}, got {value!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"parameter '{name}' must be a finite number, got {value}")
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            raise ValueError(
                f"parameter '{name}' must be {'>' if self.lo_open else '>='} {self.lo}, got {value}"
            )
        if self.hi is not None and value > self.hi:
            raise ValueError(f"parameter '{name}' must be <= {self.hi}, got {value}")


def _param(default, doc: str, **spec):
    """A dataclass field with its :class:`Spec` in the metadata."""
    meta = {"spec": Spec(doc, **spec)}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


THRESHOLD_SPEC = Spec(
    "score threshold of the class (elements below it are not published)", 0.0, 1.0, live=True
)
DEFAULT_THRESHOLD_SPEC = Spec(
    "score threshold of classes without their own score_threshold.<class>", 0.0, 1.0, live=True
)
CAMERA_MODELS = ("rectified", "raw")
LIDAR_POSE_SIZE = 7  # x y z qx qy qz qw
LIDAR_POSE_FROM_MODEL = (0.0,) * LIDAR_POSE_SIZE
"""``lidar_pose`` meaning "the model file's pose" (a zero quaternion is no rotation): a value, so
that ``ros2 param get`` / ``dump`` show it and a dumped file loads again (rcl refuses ``[]``)."""
RCLPY_PARAMS = ("use_sim_time", "start_type_description_service")
"""Parameters every rclpy node declares itself (``ros2 param dump`` writes them): ignored here."""
TOPIC_PARAMS = ("image_topic", "raw_image_topic", "camera_info_topic")
"""Per-camera topic names, each under its camera's name: ``<camera>/<name>``."""
_TOPIC_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


@dataclass
class NodeParams:
    """Every parameter of ``map_node`` (names = ROS parameter names; thresholds: see the module)."""

    autostart: bool = _param(True, "configure + activate at start (false: wait for lifecycle transitions)")
    cameras: list = _param(
        list(ROS_CAMERA_NAMES),
        "camera names in the model's camera order (left at this default: the model file's own "
        "cameras where it names others, e.g. the 7 AV2 ring cameras)",
    )
    compressed: bool = _param(True, "subscribe to CompressedImage (true) or raw Image (false)")
    image_topic: str = _param(
        "image_raw/compressed",
        "compressed image topic of each camera, under its name: <camera>/<image_topic> (relative: "
        "in the node's namespace; -r remaps any other name)",
    )
    raw_image_topic: str = _param(
        "image_raw", "raw image topic of each camera, under its name (<camera>/image_raw); compressed: false"
    )
    camera_model: str = _param(
        "rectified",
        "rectified: images without distortion, K' = P (K where P is zero); raw: images undistorted "
        "here with K and D (plumb_bob, rational_polynomial, equidistant) into P",
        choices=CAMERA_MODELS,
    )
    jpeg_reduced_decode: bool = _param(
        True, "decode JPEGs at 1/2, 1/4 or 1/8 size when the model input stays covered"
    )
    camera_info_topic: str = _param(
        "camera_info", "CameraInfo topic of each camera, under its name ('' = none: rig_file only)"
    )
    camera_info_wait_s: float = _param(
        2.0, "how long camera_info is waited for before rig_file intrinsics stand in", lo=0.0
    )
    model_file: str = _param("", "model file ('' = the shipped default weights)")
    device: str = _param("cpu", "torch device: cpu | cuda | cuda:N")
    precision: str = _param(
        "fp32",
        "numeric precision of the network (fp16: cuda only; which backend runs which: "
        "maptr_ros.engines.names.ROUTES)",
        choices=PRECISIONS,
    )
    backend: str = _param(
        "torch",
        "what runs the network (tensorrt: cuda only)",
        choices=BACKENDS,
    )
    torch_threads: int = _param(0, "CPU threads for torch (0 = torch's default)", lo=0)
    score_threshold_default: float = _param(
        DEFAULT_SCORE_THRESHOLD, DEFAULT_THRESHOLD_SPEC.doc, lo=0.0, hi=1.0, live=True
    )
    score_thresholds: dict = _param(dict.fromkeys(CLASS_NAMES, DEFAULT_SCORE_THRESHOLD), THRESHOLD_SPEC.doc)
    max_elements: int = _param(0, "top-k before the thresholds (0 = the model's max_num)", lo=0, live=True)
    anchor_camera: str = _param(ROS_CAMERA_NAMES[0], "its frames trigger sets; outputs carry its stamp")
    sync_slop_s: float = _param(0.1, "largest |camera stamp - anchor stamp| accepted (s)", lo=0.0)
    max_pending_sets: int = _param(3, "anchor frames that may wait for the other cameras", lo=1)
    base_frame: str = _param(BASE_FRAME, "ego frame (x forward, y left, z up, ground at z = 0)")
    lidar_frame: str = _param(
        LIDAR_FRAME, "name of the model's own frame (x right, y forward): output_frame may name it"
    )
    lidar_pose: list = _param(
        list(LIDAR_POSE_FROM_MODEL),
        "pose of the model's frame in base_frame, x y z qx qy qz qw (all 0 = the model file's, else "
        "the nuScenes lidar_top); a lidar frame on tf is only compared with it",
        item_type=float,
    )
    fixed_frame: str = _param(ODOM_FRAME, "fixed frame for ego-motion compensation between cameras (REP 105)")
    motion_compensation: bool = _param(True, "compensate ego motion through fixed_frame when it is on /tf")
    output_frame: str = _param(BASE_FRAME, "frame of /map/elements and /map/markers")
    tf_tolerance_s: float = _param(0.1, "largest gap to a timed transform before it is stale (s)", lo=0.0)
    tf_cache_s: float = _param(10.0, "history of timed transforms kept (s)", lo=0.0)
    rig_file: str = _param("", "rig YAML standing in for missing camera_info and extrinsics")
    tracking: bool = _param(
        True,
        "track elements over frame sets: instance_id = track id, smoothed points, births and deaths "
        "with hysteresis (false: every output as the model gives it)",
    )
    track_gate_m: float = _param(
        TRACKER.gate_m, "largest Chamfer distance of a track-detection match (m)", lo=0.0, lo_open=True
    )
    track_min_hits: int = _param(TRACKER.min_hits, "detections before a track is published", lo=1)
    track_max_misses: int = _param(
        TRACKER.max_misses, "frame sets a track survives without a detection", lo=0
    )
    track_smoothing: float = _param(
        TRACKER.smoothing,
        "weight of the new detection per point (1 = no smoothing)",
        lo=0.0,
        hi=1.0,
        lo_open=True,
    )
    track_merge_m: float = _param(
        TRACKER.merge_m,
        "two tracks of a class closer than this are one element: the younger ends (m, 0 = never)",
        lo=0.0,
    )
    track_coast: bool = _param(
        TRACKER.coast, "publish confirmed tracks while they coast (missed, within max_misses)"
    )
    local_map: bool = _param(
        True, "publish the accumulated local map (map/local) in fixed_frame; needs tracking"
    )
    local_map_period_s: float = _param(1.0, "period of map/local (s)", lo=0.0, lo_open=True)
    local_map_radius_m: float = _param(
        60.0, "local map elements farther than this from the ego are dropped (m)", lo=0.0, lo_open=True
    )
    local_map_max_elements: int = _param(200, "most elements of the local map (the farthest go)", lo=1)
    lanes: bool = _param(
        LANES.enable_lanes,
        "publish map/lanes (maptr_msgs/LaneArray): lanes between the borders, neighbours, lane graph",
        live=True,
    )
    drivable: bool = _param(
        LANES.enable_drivable,
        "publish map/drivable (nav_msgs/OccupancyGrid, transient local): the drivable area",
        live=True,
    )
    drivable_resolution: float = _param(
        LANES.resolution, "cell size of map/drivable (m)", lo=0.01, hi=5.0, live=True
    )
    lane_min_width: float = _param(
        LANES.min_lane_width,
        "narrowest lane: borders closer than this bound none (m)",
        lo=0.0,
        lo_open=True,
        live=True,
    )
    lane_max_width: float = _param(
        LANES.max_lane_width,
        "widest lane: borders farther apart bound two (a missed divider), over twice none (m)",
        lo=0.0,
        lo_open=True,
        live=True,
    )
    marker_lifetime_s: float = _param(0.25, "marker lifetime (s, 0 = forever)", lo=0.0, live=True)
    marker_line_width: float = _param(0.15, "marker line width (m)", lo=0.0, lo_open=True, live=True)
    image_qos: str = _param("sensor_data", "sensor_data (best effort) | reliable", choices=IMAGE_QOS)
    image_qos_depth: int = _param(5, "image subscription depth", lo=1)
    output_qos_depth: int = _param(10, "depth of the map outputs (reliable, volatile)", lo=1)
    skip_without_subscribers: bool = _param(
        True, "no inference while nobody subscribes to the map outputs", live=True
    )
    diagnostics_period_s: float = _param(1.0, "period of /diagnostics (s)", lo=0.0, lo_open=True)
    fault_window_s: float = _param(
        10.0,
        "faults warn on /diagnostics while one happened in this window (s)",
        lo=0.0,
        lo_open=True,
        live=True,
    )
    log_throttle_s: float = _param(5.0, "throttle of repeated warnings (s)", lo=0.0, live=True)

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise ValueError naming the first parameter of the wrong type, out of its range or
        inconsistent with another."""
        defaults = ros_defaults()
        for name, value in self.ros_values().items():
            coerce_param(name, value, defaults.get(name, DEFAULT_SCORE_THRESHOLD))
            spec(name).check(name, value)
        if not self.cameras or len(set(self.cameras)) != len(self.cameras) or not all(self.cameras):
            raise ValueError(f"parameter 'cameras' must list unique, non-empty names, got {self.cameras}")
        if self.anchor_camera not in self.cameras:
            raise ValueError(
                f"parameter 'anchor_camera' '{self.anchor_camera}' is not in 'cameras' {self.cameras}"
            )
        for key in TOPIC_PARAMS:
            check_camera_topic(key, getattr(self, key))
        for key in ("base_frame", "lidar_frame", "output_frame", "fixed_frame"):
            if not getattr(self, key):
                raise ValueError(f"parameter '{key}' must name a frame")
        if self.lane_min_width >= self.lane_max_width:
            raise ValueError(
                f"parameter 'lane_min_width' {self.lane_min_width} must be below 'lane_max_width' "
                f"{self.lane_max_width}"
            )
        self.lidar_pose_matrix()  # raises for a malformed pose
        try:
            check_route(self.backend, self.precision)
        except ValueError as exc:
            raise ValueError(f"parameters 'backend' / 'precision': {exc}") from None

    # ------------------------------------------------------------------ values
    def ros_values(self) -> dict:
        """{ROS parameter name: value} (thresholds as ``score_threshold.<class>``)."""
        out = {}
        for f in dataclasses.fields(self):
            if f.name == "score_thresholds":
                out.update({THRESHOLD_PREFIX + c: v for c, v in self.score_thresholds.items()})
            elif f.name == "score_threshold_default":
                out[THRESHOLD_PREFIX + "default"] = self.score_threshold_default
            else:
                out[f.name] = getattr(self, f.name)
        return out

    @classmethod
    def from_ros_values(cls, values: dict, where: str = "", notes: list | None = None) -> NodeParams:
        """Parameters from {ROS parameter name: value} (missing ones: defaults), coerced to the
        defaults' types and validated. Unknown names and bad values raise ValueError (prefixed by
        ``where``, e.g. the file). A deprecated value that still has a meaning (a topic template
        ``{camera}/image_raw``, see :func:`legacy_camera_topic`) is taken with a warning: appended
        to ``notes``, else issued as a ``FutureWarning``."""
        prefix = f"{where}: " if where else ""
        defaults = ros_defaults()
        fields = {}
        thresholds = dict(NodeParams().score_thresholds)
        try:
            for name, value in values.items():
                if name.startswith(THRESHOLD_PREFIX) and name != THRESHOLD_PREFIX + "default":
                    thresholds[name[len(THRESHOLD_PREFIX) :]] = coerce_param(
                        name, value, DEFAULT_SCORE_THRESHOLD
                    )
                elif name in RCLPY_PARAMS:
                    continue
                elif name in TOPIC_PARAMS:
                    topic, note = legacy_camera_topic(name, coerce_param(name, value, defaults[name]))
                    fields[name] = topic
                    if note and notes is not None:
                        notes.append(prefix + note)
                    elif note:
                        warnings.warn(prefix + note, FutureWarning, stacklevel=2)
                elif name in defaults:
                    fields[_field_name(name)] = coerce_param(name, value, defaults[name])
                else:
                    raise ValueError(f"unknown node parameter '{name}'")
            params = cls(**fields, score_thresholds=thresholds)
            params.validate()
        except ValueError as exc:
            raise ValueError(f"{prefix}{exc}") from None
        return params

    @classmethod
    def from_yaml(cls, path, notes: list | None = None) -> NodeParams:
        """Parameters of a ROS parameter file (``<node or /**>: ros__parameters:``, nested names
        flattened with dots as ``--params-file`` does), on top of the defaults.

        Raises:
            ValueError: an unreadable file, an unknown parameter or a bad value, naming the file.
        """
        import yaml
        from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python

        try:
            msgs = parameter_dict_from_yaml_file(str(path), use_wildcard=True)
        except (OSError, RuntimeError, yaml.YAMLError, AttributeError, TypeError) as exc:
            raise ValueError(f"{path}: not a readable ROS parameter file ({exc})") from None
        values = {name: parameter_value_to_python(m.value) for name, m in msgs.items()}
        return cls.from_ros_values(values, str(path), notes)

    def with_overrides(self, items) -> NodeParams:
        """A copy with ``["name:=value", ...]`` applied, each value parsed as ``-p name:=value``
        parses it (YAML)."""
        from rclpy.parameter import get_parameter_value, parameter_value_to_python

        values = self.ros_values()
        for item in items or ():
            name, sep, value = str(item).partition(":=")
            if not sep or not name:
                raise ValueError(f"node parameter '{item}' must look like NAME:=VALUE")
            values[name] = parameter_value_to_python(get_parameter_value(value))
        return NodeParams.from_ros_values(values)

    def with_values(self, values: dict) -> NodeParams:
        """A validated copy with {ROS parameter name: value} applied (ValueError as from_ros_values)."""
        return NodeParams.from_ros_values({**self.ros_values(), **values})

    def thresholds(self, class_names) -> dict:
        """Thresholds for a model's classes ({class: thr, "default": thr}); parameters of classes
        the model does not have (centerline for a 3-class model) are left out."""
        own = {c: v for c, v in self.score_thresholds.items() if c in class_names}
        return {"default": self.score_threshold_default, **own}

    def lane_config(self) -> LaneConfig:
        """The :class:`LaneConfig` of the ``lanes`` / ``drivable`` / ``lane_*`` parameters."""
        return dataclasses.replace(
            LANES,
            enable_lanes=self.lanes,
            enable_drivable=self.drivable,
            resolution=self.drivable_resolution,
            min_lane_width=self.lane_min_width,
            max_lane_width=self.lane_max_width,
        ).check()

    def lidar_pose_matrix(self):
        """``lidar_pose`` as a (4, 4) model frame -> base_frame transform, None for "the model
        file's" (:data:`LIDAR_POSE_FROM_MODEL`, or an empty list).

        Raises:
            ValueError: not 7 finite numbers, or a quaternion far from unit length.
        """
        if not self.lidar_pose or tuple(self.lidar_pose) == LIDAR_POSE_FROM_MODEL:
            return None
        import numpy as np

        from maptr_ros.geometry import quat_norm_error, transform_from_quat_xyzw

        v = np.asarray(self.lidar_pose, dtype=np.float64)
        if v.shape != (LIDAR_POSE_SIZE,) or not np.all(np.isfinite(v)):
            raise ValueError(
                f"parameter 'lidar_pose' must be 7 finite numbers x y z qx qy qz qw (all 0: the model file's), "
                f"got {self.lidar_pose}"
            )
        if quat_norm_error(v[3:]) > 1e-3:
            raise ValueError(f"parameter 'lidar_pose': quaternion {v[3:].tolist()} is not of unit length")
        return transform_from_quat_xyzw(v[:3], v[3:] / np.linalg.norm(v[3:]))

    def node_topic(self, name: str, camera: str) -> str:
        """The topic of ``camera`` as the node names it, ``<camera>/<name>`` (``name``: the value
        of a topic parameter, e.g. ``image_raw/compressed``; a legacy ``{camera}`` template is
        filled in): relative, so ROS resolves it in the node's namespace."""
        if "{camera}" in name:
            return name.replace("{camera}", camera)
        return f"{camera}/{name}"

    def topic(self, name: str, camera: str) -> str:
        """The topic of ``camera`` for a node in the root namespace (the bag tools: ``image_raw``
        of ``cam_front`` is ``/cam_front/image_raw``)."""
        full = self.node_topic(name, camera)
        return full if full.startswith("/") else "/" + full


def _field_name(ros_name: str) -> str:
    return "score_threshold_default" if ros_name == THRESHOLD_PREFIX + "default" else ros_name


def check_camera_topic(name: str, value: str) -> None:
    """Raise ValueError unless ``value`` is a relative topic name to put under each camera's name
    (``image_rect/compressed``; ``''`` for ``camera_info_topic``), with what to write instead."""
    if name == "camera_info_topic" and value == "":
        return
    if "{" in value or "}" in value:
        raise ValueError(
            f"parameter '{name}' no longer takes a {{camera}} template ('{value}'): write the name "
            f"under each camera (e.g. {name}:={NodeParams().ros_values()[name]}) and remap any other "
            f"topic (-r cam_front/{NodeParams().ros_values()[name]}:=/your/topic)"
        )
    if not _TOPIC_NAME.fullmatch(value):
        hint = (
            " (relative: it goes under each camera's name; remap absolute names)"
            if value.startswith(("/", "~"))
            else ""
        )
        raise ValueError(
            f"parameter '{name}' must be a relative topic name such as "
            f"'{NodeParams().ros_values()[name]}' (letters, digits, _ and /), got '{value}'{hint}"
        )


def legacy_camera_topic(name: str, value: str) -> tuple[str, str | None]:
    """(value, deprecation note): an old ``{camera}/<name>`` template becomes ``<name>`` with a
    note saying what to write; any other value is returned as it is (and validated later)."""
    if value.startswith("{camera}/") and "{" not in value[len("{camera}/") :]:
        new = value[len("{camera}/") :]
        return new, (
            f"parameter '{name}': the template '{value}' is deprecated, write {name}: {new} (each "
            f"camera's topic is <camera>/{new})"
        )
    return value, None


def ros_defaults() -> dict:
    """{ROS parameter name: default} of every parameter."""
    return NodeParams().ros_values()


def spec(ros_name: str) -> Spec:
    """The :class:`Spec` of a ROS parameter name."""
    if ros_name == THRESHOLD_PREFIX + "default":
        return DEFAULT_THRESHOLD_SPEC
    if ros_name.startswith(THRESHOLD_PREFIX):
        return THRESHOLD_SPEC
    return {f.name: f.metadata["spec"] for f in dataclasses.fields(NodeParams)}[ros_name]


def is_live(ros_name: str) -> bool:
    """A change of the parameter applies at once while the node runs (see :class:`Spec`)."""
    return spec(ros_name).live


def coerce_param(name: str, value, default):
    """A parameter value as the type of its default (ints accepted for floats: ``-p x:=0``)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"parameter '{name}' must be true or false, got {value!r}")
        return value
    if isinstance(default, float) and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, list) and isinstance(value, array.array):  # rclpy's arrays of numbers
        value = value.tolist()
    if isinstance(default, list) and isinstance(value, (list, tuple)):
        if spec(name).item_type is float:
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise ValueError(f"parameter '{name}' must be a list of numbers, got {list(value)!r}")
            return [float(v) for v in value]
        if not all(isinstance(v, str) for v in value):
            raise ValueError(f"parameter '{name}' must be a list of strings, got {list(value)!r}")
        return list(value)
    if type(value) is not type(default):
        raise ValueError(f"parameter '{name}' must be a {type(default).__name__}, got {value!r}")
    return value
