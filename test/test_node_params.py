"""NodeParams: one parser for the node, parameter files and ``name:=value`` overrides; defaults and
config/map_node.yaml agree (docs/node.md's table is generated from the same schema:
test/test_docs.py); every range is validated; each ROS parameter has a descriptor of its own
(through the node's describe_parameters service, real DDS)."""

import math
import re
import threading
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from maptr_ros.engines import BACKENDS
from maptr_ros.pipeline import PRECISIONS
from maptr_ros.ros.node_params import NodeParams, ros_defaults, spec
from maptr_ros.ros.param_declaration import declare_params, read_params

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]


def test_defaults_and_config_file_agree():
    defaults = ros_defaults()
    assert NodeParams.from_yaml(ROOT / "config" / "map_node.yaml") == NodeParams()
    flat = {}
    for key, value in yaml.safe_load((ROOT / "config" / "map_node.yaml").read_text())["/**"][
        "ros__parameters"
    ].items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    assert set(flat) == set(defaults)  # the file lists every parameter, each with a value
    for name, default in defaults.items():
        assert flat[name] == default, name
        assert spec(name).doc, name
    assert set(NodeParams().score_thresholds) >= {"divider", "ped_crossing", "boundary", "centerline"}
    assert set(spec("precision").choices) == set(PRECISIONS)
    assert spec("backend").choices == BACKENDS


def test_file_and_overrides_are_parsed_like_the_ros_path(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(
        "map_node:\n  ros__parameters:\n    tf_cache_s: 20\n    cameras: [a, b]\n    anchor_camera: b\n"
        "    score_threshold:\n      default: 0.5\n      divider: 0\n"
    )
    p = NodeParams.from_yaml(path)
    assert p.tf_cache_s == 20.0 and isinstance(p.tf_cache_s, float)  # an int for a float
    assert (
        p.cameras == ["a", "b"] and p.score_threshold_default == 0.5 and p.score_thresholds["divider"] == 0.0
    )
    q = p.with_overrides(["sync_slop_s:=0", "score_threshold.boundary:=0.25", "cameras:=[b, c]"])
    assert q.sync_slop_s == 0.0 and q.score_thresholds["boundary"] == 0.25 and q.cameras == ["b", "c"]
    assert p.cameras == ["a", "b"]  # a copy

    # the node's path gives the same values for the same overrides
    items = ["tf_cache_s:=20", "compressed:=false", "max_elements:=7", "score_threshold.default:=0.5"]
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", *[x for i in items for x in ("-p", i)]], context=ctx)
    try:
        node = rclpy.create_node("params_probe", context=ctx)
        refused = declare_params(node)
        assert refused == {}
        assert read_params(node) == NodeParams().with_overrides(items)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)

    for bad, message in [
        ("nope: 1", "unknown node parameter 'nope'"),
        ("sync_slop_s: fast", "parameter 'sync_slop_s' must be a float, got 'fast'"),
        ("compressed: 1", "parameter 'compressed' must be true or false"),
    ]:
        path.write_text(f"/**:\n  ros__parameters:\n    {bad}\n")
        with pytest.raises(ValueError, match=re.escape(f"{path}: {message}")):
            NodeParams.from_yaml(path)
    path.write_text("just: text\n")
    with pytest.raises(ValueError, match="not a readable ROS parameter file"):
        NodeParams.from_yaml(path)
    with pytest.raises(ValueError, match="must look like NAME:=VALUE"):
        NodeParams().with_overrides(["tf_cache_s=1"])


@pytest.mark.parametrize(
    "item, message",
    [
        ("tf_cache_s:=-1.0", "parameter 'tf_cache_s' must be >= 0.0, got -1.0"),
        ("max_elements:=-1", "parameter 'max_elements' must be >= 0, got -1"),
        ("diagnostics_period_s:=0.0", "parameter 'diagnostics_period_s' must be > 0.0, got 0.0"),
        ("diagnostics_period_s:=.nan", "parameter 'diagnostics_period_s' must be a finite number, got nan"),
        ("sync_slop_s:=-0.1", "parameter 'sync_slop_s' must be >= 0.0"),
        ("max_pending_sets:=0", "parameter 'max_pending_sets' must be >= 1"),
        ("image_qos_depth:=0", "parameter 'image_qos_depth' must be >= 1"),
        ("output_qos_depth:=-3", "parameter 'output_qos_depth' must be >= 1"),
        ("torch_threads:=-2", "parameter 'torch_threads' must be >= 0"),
        ("marker_line_width:=0", "parameter 'marker_line_width' must be > 0.0"),
        ("log_throttle_s:=-1", "parameter 'log_throttle_s' must be >= 0.0"),
        ("camera_info_wait_s:=-1", "parameter 'camera_info_wait_s' must be >= 0.0"),
        ("tf_tolerance_s:=.inf", "parameter 'tf_tolerance_s' must be a finite number"),
        ("score_threshold.divider:=1.5", "parameter 'score_threshold.divider' must be <= 1.0"),
        ("score_threshold.default:=-0.1", "parameter 'score_threshold.default' must be >= 0.0"),
        ("image_qos:=fast", "parameter 'image_qos' must be one of sensor_data|reliable"),
        ("precision:=int4", "parameter 'precision' must be one of fp32|fp16|bf16|bf16all|bf16mixed|int8"),
        ("precision:=int8", "parameters 'backend' / 'precision': backend 'torch'"),  # openvino's
        ("cameras:=[]", "parameter 'cameras' must list unique"),
        ("image_topic:=/images", "parameter 'image_topic' must be a relative topic name"),
        ("raw_image_topic:=image raw", "parameter 'raw_image_topic' must be a relative topic name"),
        ("image_topic:=''", "parameter 'image_topic' must be a relative topic name"),
        ("camera_info_topic:=~/info", "parameter 'camera_info_topic' must be a relative topic name"),
        (
            "raw_image_topic:='/{camera}/image'",
            "parameter 'raw_image_topic' no longer takes a {camera} template ('/{camera}/image'): write "
            "the name under each camera (e.g. raw_image_topic:=image_raw) and remap any other topic "
            "(-r cam_front/image_raw:=/your/topic)",
        ),
        ("output_frame:=''", "parameter 'output_frame' must name a frame"),
        ("fixed_frame:=''", "parameter 'fixed_frame' must name a frame"),
        ("camera_model:=fisheye", "parameter 'camera_model' must be one of rectified|raw"),
        ("fault_window_s:=0", "parameter 'fault_window_s' must be > 0.0"),
        ("lidar_pose:=[1.0, 2.0]", "parameter 'lidar_pose' must be 7 finite numbers"),
        ("lidar_pose:=[a, b]", "parameter 'lidar_pose' must be a list of numbers"),
        (
            "lidar_pose:=[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 2.0]",
            "quaternion [0.0, 0.0, 0.0, 2.0] is not of unit length",
        ),
    ],
)
def test_every_range_is_validated(item, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        NodeParams().with_overrides([item])


def test_camera_info_topic_may_be_empty():
    assert NodeParams().with_overrides(["camera_info_topic:=''"]).camera_info_topic == ""


def _call(client_node, executor, client, request, timeout=30.0):
    assert client.wait_for_service(timeout_sec=timeout), "describe_parameters service not found"
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    assert future.done(), "no describe_parameters response"
    return future.result()


def test_describe_parameters_gives_each_parameter_its_own_descriptor():
    """Through the node's ``describe_parameters`` service (a client node, real DDS): one
    descriptor per parameter with its name, type, description and range; an out-of-range override
    does not kill the node at construction but fails configure with the reason."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import DescribeParameters, GetParameters
    from rclpy.parameter import parameter_value_to_python

    from maptr_ros.ros.map_node import MapNode

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = MapNode(context=ctx, parameter_overrides=[Parameter("tf_cache_s", value=-1.0)])
    node_exec = SingleThreadedExecutor(context=ctx)
    node_exec.add_node(node)
    spinner = threading.Thread(target=node_exec.spin, daemon=True)
    spinner.start()
    client_node = rclpy.create_node("describe_client", context=ctx)
    client_exec = SingleThreadedExecutor(context=ctx)
    client_exec.add_node(client_node)
    try:
        names = list(ros_defaults())
        client = client_node.create_client(DescribeParameters, "/map_node/describe_parameters")
        response = _call(client_node, client_exec, client, DescribeParameters.Request(names=names))
        got = {d.name: d for d in response.descriptors}
        assert list(got) == names  # each descriptor names its own parameter (not the last one declared)
        for name, default in ros_defaults().items():
            d = got[name]
            assert d.description.startswith(spec(name).doc), name
            expected_type = {
                bool: ParameterType.PARAMETER_BOOL,
                int: ParameterType.PARAMETER_INTEGER,
                float: ParameterType.PARAMETER_DOUBLE,
                str: ParameterType.PARAMETER_STRING,
                list: ParameterType.PARAMETER_STRING_ARRAY,
            }[type(default)]
            if name == "lidar_pose":
                expected_type = ParameterType.PARAMETER_DOUBLE_ARRAY
            assert d.type == expected_type, name
        (r,) = got["tf_cache_s"].floating_point_range
        assert r.from_value == 0.0 and math.isinf(r.to_value)
        (r,) = got["score_threshold.divider"].floating_point_range
        assert (r.from_value, r.to_value) == (0.0, 1.0)
        (r,) = got["max_pending_sets"].integer_range
        assert r.from_value == 1
        assert got["diagnostics_period_s"].additional_constraints.startswith("> 0.0; read at configure")
        assert got["score_threshold.divider"].additional_constraints == ""  # live
        assert "refused while configured" in got["cameras"].additional_constraints
        assert not got["model_file"].floating_point_range and not got["model_file"].integer_range

        # every parameter has a value: get_parameters of all of them (what ros2 param dump asks)
        values = _call(
            client_node,
            client_exec,
            client_node.create_client(GetParameters, "/map_node/get_parameters"),
            GetParameters.Request(names=names),
        ).values
        assert len(values) == len(names)
        got_values = {n: parameter_value_to_python(v) for n, v in zip(names, values)}
        assert all(v.type != ParameterType.PARAMETER_NOT_SET for v in values)
        assert (
            list(got_values["lidar_pose"]) == [0.0] * 7
            and got_values["image_topic"] == "image_raw/compressed"
        )

        # the refused override: the parameter shows its default, configure fails with the reason
        assert node.get_parameter("tf_cache_s").value == 10.0
        with pytest.raises(ValueError, match=re.escape("parameter 'tf_cache_s' must be >= 0.0, got -1.0")):
            read_params(node, node._refused_params)
        assert not node.set_parameters([Parameter("tf_cache_s", value=-2.0)])[0].successful  # the range
        assert node.set_parameters([Parameter("tf_cache_s", value=5.0)])[0].successful
        assert read_params(node, node._refused_params).tf_cache_s == 5.0  # a valid value replaces it
    finally:
        node_exec.shutdown()
        client_exec.shutdown()
        spinner.join(timeout=5)
        client_node.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_lidar_pose_and_live_parameters():
    from maptr_ros.ros.assembly import model_lidar_pose
    from maptr_ros.ros.node_params import is_live

    pose = NodeParams().with_overrides(["lidar_pose:=[1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0]"])
    assert pose.lidar_pose_matrix()[:3, 3].tolist() == [1.0, 0.0, 2.0]
    assert (
        model_lidar_pose(pose, {"lidar2ego": [[1, 0, 0, 5], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]})[0, 3]
        == 1.0
    )
    meta = model_lidar_pose(
        NodeParams(), {"lidar2ego": [[1, 0, 0, 5], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}
    )
    assert meta[0, 3] == 5.0  # the model file's, without the parameter
    assert model_lidar_pose(NodeParams())[:3, 3].tolist() == pytest.approx(
        [0.943713, 0.0, 1.84023]
    )  # nuScenes
    with pytest.raises(ValueError, match="lidar2ego.*set lidar_pose to override"):
        model_lidar_pose(NodeParams(), {"lidar2ego": [[1, 0], [0, 1]]})
    live = {n for n in ros_defaults() if is_live(n)}
    assert live == {
        "score_threshold.default",
        *(f"score_threshold.{c}" for c in NodeParams().score_thresholds),
        "max_elements",
        "marker_lifetime_s",
        "marker_line_width",
        "skip_without_subscribers",
        "fault_window_s",
        "log_throttle_s",
        "lanes",
        "drivable",
        "drivable_resolution",
        "lane_min_width",
        "lane_max_width",
    }
    assert NodeParams().lidar_pose_matrix() is None  # all 0: the model file's
    assert NodeParams().with_overrides(["lidar_pose:=[]"]).lidar_pose_matrix() is None


def test_topics_are_relative_names_under_each_camera(tmp_path):
    p = NodeParams()
    assert p.node_topic(p.image_topic, "cam_front") == "cam_front/image_raw/compressed"  # relative
    assert p.topic(p.raw_image_topic, "cam_front") == "/cam_front/image_raw"  # bag tools: root namespace
    assert p.node_topic(p.camera_info_topic, "CAM_BACK") == "CAM_BACK/camera_info"
    assert p.node_topic("{camera}/image_raw", "cam_front") == "cam_front/image_raw"  # old recordings
    assert p.with_overrides(["image_topic:=image_rect/compressed"]).image_topic == "image_rect/compressed"


def test_old_camera_templates_load_with_a_deprecation_note(tmp_path):
    """A params file of the template era (``{camera}/image_rect/compressed``) still loads, with one
    note per parameter saying what to write; through the node's path the note is collected too."""
    path = tmp_path / "old.yaml"
    path.write_text(
        '/**:\n  ros__parameters:\n    image_topic: "{camera}/image_rect/compressed"\n'
        '    camera_info_topic: "{camera}/camera_info"\n'
    )
    notes = []
    p = NodeParams.from_yaml(path, notes)
    assert (p.image_topic, p.camera_info_topic) == ("image_rect/compressed", "camera_info")
    assert notes == [
        f"{path}: parameter 'image_topic': the template '{{camera}}/image_rect/compressed' is deprecated, "
        "write image_topic: image_rect/compressed (each camera's topic is <camera>/image_rect/compressed)",
        f"{path}: parameter 'camera_info_topic': the template '{{camera}}/camera_info' is deprecated, "
        "write camera_info_topic: camera_info (each camera's topic is <camera>/camera_info)",
    ]
    with pytest.warns(FutureWarning) as caught:
        assert NodeParams.from_yaml(path) == p
    assert [str(w.message) for w in caught] == notes  # without a list: one warning per note
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", "--params-file", str(path)], context=ctx)
    try:
        node = rclpy.create_node("params_probe", context=ctx)
        declare_params(node)
        node_notes = []
        assert read_params(node, notes=node_notes) == p
        assert [n.split(": ", 1)[0] for n in node_notes] == [
            "parameter 'image_topic'",
            "parameter 'camera_info_topic'",
        ]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
