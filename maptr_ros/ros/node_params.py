"""The map node's deployment parameters: one dataclass, declared as ROS parameters from its defaults.

Model parameters (classes, dimensions, normalisation) travel with the model file; everything here
is deployment: topics, thresholds, frames, sync tolerance, QoS. ``config/map_node.yaml`` lists
every field under ``/**: ros__parameters:``; per-class thresholds are the nested parameters
``score_threshold.<class name>``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from maptr_ros.model.config import CLASS_NAMES

CAMERAS = ("cam_front", "cam_front_right", "cam_front_left", "cam_back", "cam_back_left", "cam_back_right")


@dataclass
class NodeParams:
    """Every parameter of ``map_node`` (names = ROS parameter names)."""

    autostart: bool = True  # configure + activate at start (False: wait
    # for lifecycle transitions, e.g. ros2 lifecycle)
    cameras: list = field(default_factory=lambda: list(CAMERAS))  # model camera order
    compressed: bool = True  # CompressedImage (True) or Image (False)
    image_topic: str = "/{camera}/image_raw/compressed"  # {camera} = camera name
    raw_image_topic: str = "/{camera}/image_raw"
    jpeg_reduced_decode: bool = True  # decode JPEGs at 1/2, 1/4, 1/8 when the model
    # input is that much smaller (much faster)
    camera_info_topic: str = "/{camera}/camera_info"
    model_file: str = ""  # "" = the shipped default weights
    device: str = "cpu"  # cpu | cuda | cuda:N
    precision: str = "fp32"  # fp32 | fp16 (cuda) | bf16 | bf16all
    torch_threads: int = 0  # 0 = torch's default
    score_threshold_default: float = 0.3  # classes without their own threshold
    score_thresholds: dict = field(default_factory=lambda: dict.fromkeys(CLASS_NAMES, 0.3))
    max_elements: int = 0  # top-k before thresholds (0 = model's max_num)
    anchor_camera: str = "cam_front"
    sync_slop_s: float = 0.1  # |stamp - anchor stamp| accepted
    max_pending_sets: int = 3  # anchor frames waiting for other cameras
    base_frame: str = "base_link"
    lidar_frame: str = "lidar_top"  # the model's output frame
    fixed_frame: str = "map"  # for ego-motion compensation between cameras
    motion_compensation: bool = True  # when fixed_frame is on /tf
    output_frame: str = "base_link"
    tf_tolerance_s: float = 0.1  # max gap to a timed transform before "stale"
    tf_cache_s: float = 10.0
    rig_file: str = ""  # rig YAML used where tf / camera_info lack data
    marker_lifetime_s: float = 0.25  # about two frame periods at 12 Hz
    marker_line_width: float = 0.15
    image_qos: str = "sensor_data"  # sensor_data (best effort) | reliable
    image_qos_depth: int = 5
    output_qos_depth: int = 10
    skip_without_subscribers: bool = True
    diagnostics_period_s: float = 1.0
    log_throttle_s: float = 5.0

    def validate(self) -> None:
        """Raise ValueError naming the first inconsistent parameter."""
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"parameter 'cameras' must list unique names, got {self.cameras}")
        if self.anchor_camera not in self.cameras:
            raise ValueError(
                f"parameter 'anchor_camera' '{self.anchor_camera}' is not in 'cameras' {self.cameras}"
            )
        if self.sync_slop_s < 0 or self.tf_tolerance_s < 0 or self.max_pending_sets < 1:
            raise ValueError("sync_slop_s and tf_tolerance_s must be >= 0, max_pending_sets >= 1")
        if self.image_qos not in ("sensor_data", "reliable"):
            raise ValueError(f"parameter 'image_qos' must be sensor_data or reliable, got '{self.image_qos}'")
        for key in ("image_topic", "raw_image_topic", "camera_info_topic"):
            if "{camera}" not in getattr(self, key):
                raise ValueError(f"parameter '{key}' must contain '{{camera}}'")

    def thresholds(self, class_names) -> dict:
        """Thresholds for a model's classes ({class: thr, "default": thr}); parameters of classes
        the model does not have (centerline for a 3-class model) are left out."""
        own = {c: v for c, v in self.score_thresholds.items() if c in class_names}
        return {"default": self.score_threshold_default, **own}

    def topic(self, template: str, camera: str) -> str:
        return template.replace("{camera}", camera)


def coerce_param(name: str, value, default):
    """A parameter value as the type of its default (ints accepted for floats: ``-p x:=0``)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"parameter '{name}' must be true or false, got {value!r}")
        return value
    if isinstance(default, float) and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, list) and isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    if type(value) is not type(default):
        raise ValueError(f"parameter '{name}' must be a {type(default).__name__}, got {value!r}")
    return value


def _ros_names():
    """(dataclass field, ROS parameter name or None for the per-class thresholds) pairs."""
    for f in dataclasses.fields(NodeParams):
        if f.name == "score_thresholds":
            yield f.name, None
        elif f.name == "score_threshold_default":
            yield f.name, "score_threshold.default"
        else:
            yield f.name, f.name


def declare_params(node) -> None:
    """Declare every field of :class:`NodeParams` on ``node`` with its default (any type accepted
    here; :func:`read_params` checks the types)."""
    from rcl_interfaces.msg import ParameterDescriptor

    loose = ParameterDescriptor(dynamic_typing=True)
    defaults = NodeParams()
    for field_name, ros_name in _ros_names():
        if ros_name is None:
            for c, v in defaults.score_thresholds.items():
                node.declare_parameter(f"score_threshold.{c}", v, loose)
        else:
            node.declare_parameter(ros_name, getattr(defaults, field_name), loose)


def read_params(node) -> NodeParams:
    """The declared parameters' current values as a validated :class:`NodeParams`.

    Raises:
        ValueError: a parameter of the wrong type or an inconsistent combination.
    """

    def read(name, default):
        return coerce_param(name, node.get_parameter(name).value, default)

    defaults = NodeParams()
    values = {}
    for field_name, ros_name in _ros_names():
        if ros_name is None:
            values[field_name] = {
                c: read(f"score_threshold.{c}", v) for c, v in defaults.score_thresholds.items()
            }
        else:
            values[field_name] = read(ros_name, getattr(defaults, field_name))
    params = NodeParams(**values)
    params.validate()
    return params
