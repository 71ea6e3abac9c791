"""map/lanes and map/drivable through real DDS: a demo bag replayed into a running map_node (started
through the ament index) publishes both in the output frame with their QoS (the grid transient
local), the replay records them and maptr-score-bag scores them against the bag's lane ground
truth; the parameters switch them live; the offline replay writes the same topics; the example
subscriber consumes them. A random-weight tiny model keeps inference cheap."""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy

from maptr_ros.bag import topics as T
from maptr_ros.bag.demo_bag import write_demo_bag
from maptr_ros.bag.io import BagReader
from maptr_ros.bag.offline import replay_offline
from maptr_ros.bag.replay_options import ReplayOptions
from maptr_ros.bag.score import format_report, score_bag
from maptr_ros.ros_process import claim_domain, local_dds_env, release_domain
from maptr_ros.testing.launch import RosProcesses, map_node_params
from maptr_ros.testing.replay_checks import PER_FRAME_PARAMS, replay_summary, tool
from maptr_ros.vocabulary import BASE_FRAME

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 14  # > 1 s: a second replay into the node steps back beyond its time-jump bound
OFFLINE_S, OFFLINE_FRAMES = 0.45, 6  # the offline replays run the first 6 sets only
FEW = "max_elements:=12"
"""A random model's top 12 queries: every query of it (score threshold 0) makes lanes slow."""
ON = [FEW, "lanes:=true", "drivable:=true"]  # the test helpers' parameters turn them off
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bag") / "demo"
    write_demo_bag(path, frames=FRAMES, image_scale=0.1, kind="crossing", progress=False)
    return path


@pytest.fixture(scope="module")
def node(tmp_path_factory, model_file):
    """(env, processes) of a map_node on its own domain."""
    domain = claim_domain()
    env = local_dds_env(domain)
    procs = RosProcesses(env, tmp_path_factory.mktemp("node"))
    procs.start_node(*map_node_params(model_file, "image_qos:=reliable", FEW, lanes=True))
    procs.wait_for(lambda: "publishing /map/elements" in procs.log("node"), 120, "the node to come up")
    yield env, procs
    procs.close()
    release_domain(domain)


def _replay(bag, out, env):
    argv = [
        tool("maptr-replay"),
        str(bag),
        "--out",
        str(out),
        "--rate",
        "0.5",
        "--drain",
        "1",
        "--no-progress",
    ]
    run = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return replay_summary(run)


def _topics(path) -> dict:
    out = {}
    for m in BagReader(path).messages([T.LANES, T.DRIVABLE, T.GT_LANES, T.GT_DRIVABLE]):
        out.setdefault(m.topic, []).append(m.decode())
    return out


class _Client:
    """An rclpy node of its own context on the node's domain (graph queries, parameter service)."""

    def __init__(self, env):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("lanes_test_client", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)

    def set_params(self, **values) -> list:
        cli = self.node.create_client(SetParameters, "/map_node/set_parameters")
        assert cli.wait_for_service(timeout_sec=30)
        req = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        fut = cli.call_async(req)
        self.executor.spin_until_future_complete(fut, timeout_sec=30)
        return fut.result().results

    def drivable_durability(self):
        """Durability of the map/drivable publisher, as graph discovery sees it."""
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            infos = self.node.get_publishers_info_by_topic("/map/drivable")
            if infos:
                return infos[0].qos_profile.durability
            time.sleep(0.2)
        return None


def test_node_publishes_lanes_and_grid_recorded_scored_and_drawn(bag, node, tmp_path):
    env, procs = node
    with _Client(env) as client:
        assert client.drivable_durability() == DurabilityPolicy.TRANSIENT_LOCAL
    # the example subscriber consumes both (started before the replay: its lanes come live)
    ex = subprocess.Popen(
        [sys.executable, str(ROOT / "examples" / "lane_subscriber.py"), "--count", "1", "--frame", "odom"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    summary = _replay(bag, tmp_path / "rec", env)
    out, _ = ex.communicate(timeout=60)
    assert ex.returncode == 0, out
    assert "lanes: " in out and "drivable: " in out and "% drivable" in out
    assert "in 'odom'" in out  # moved with /tf at the messages' stamps
    assert summary["outputs"] >= 1
    got = _topics(tmp_path / "rec")
    lanes, grids = got.get(T.LANES, []), got.get(T.DRIVABLE, [])
    assert len(lanes) == len(grids) == summary["outputs"]
    assert len(got[T.GT_LANES]) == len(got[T.GT_DRIVABLE]) == FRAMES  # GT copied into the recording
    assert all(m.header.frame_id == BASE_FRAME for m in lanes + grids)
    g = grids[0]
    assert abs(g.info.resolution - 0.2) < 1e-6 and g.info.width * g.info.height == len(g.data)
    report = score_bag(tmp_path / "rec")
    sc = report["lanes"]
    assert sc["frames"] == FRAMES and sc["frames_with_lanes"] == summary["outputs"]
    assert 0.0 <= sc["drivable"]["iou"] <= 1.0 and 0.0 <= sc["lane_AP"]["road"]["AP"] <= 1.0
    assert sc["lane_AP"]["road"]["num_gts"] > 0
    assert "drivable IoU" in format_report(report)
    pics = tmp_path / "pics"
    run = subprocess.run(
        [tool("maptr-draw-bag"), str(tmp_path / "rec"), "--out", str(pics), "--every", "3"],
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert sorted(pics.glob("bev_*.png"))


def test_parameters_switch_lanes_and_grid_live(bag, node, tmp_path):
    env, procs = node
    with _Client(env) as client:
        results = client.set_params(lanes=False, drivable_resolution=0.5)
        assert all(r.successful for r in results), [r.reason for r in results]
        refused = client.set_params(lane_min_width=9.0)  # not below lane_max_width
        assert not refused[0].successful and "lane_max_width" in refused[0].reason
        try:
            summary = _replay(bag, tmp_path / "rec", env)
            got = _topics(tmp_path / "rec")
            assert summary["outputs"] >= 1 and T.LANES not in got
            assert len(got[T.DRIVABLE]) == summary["outputs"]
            assert all(abs(g.info.resolution - 0.5) < 1e-6 for g in got[T.DRIVABLE])
        finally:
            client.set_params(lanes=True, drivable_resolution=0.2)


def test_offline_replay_writes_lanes_and_grid(bag, model_file, tmp_path):
    opt = ReplayOptions(
        model_file=str(model_file), node_params=[*PER_FRAME_PARAMS, *ON], stop_s=OFFLINE_S, progress=False
    )
    summary = replay_offline(bag, tmp_path / "off", opt)
    got = _topics(tmp_path / "off")
    assert len(got[T.LANES]) == len(got[T.DRIVABLE]) == summary["outputs"] == OFFLINE_FRAMES
    assert not summary["faults"]
    assert score_bag(tmp_path / "off")["lanes"]["frames_with_lanes"] == OFFLINE_FRAMES
    off = ReplayOptions(
        model_file=str(model_file),
        node_params=[*PER_FRAME_PARAMS, *ON, "lanes:=false", "drivable:=false"],
        stop_s=OFFLINE_S,
        progress=False,
    )
    replay_offline(bag, tmp_path / "none", off)
    got = _topics(tmp_path / "none")
    assert T.LANES not in got and T.DRIVABLE not in got


def test_a_lane_failure_is_counted_and_the_set_kept(model_file):
    """A lane-building exception: fault 'lanes', no lane messages, the elements still out."""
    from maptr_ros.ros.assembly import build_pipeline
    from maptr_ros.ros.diagnostics import NodeStats
    from maptr_ros.ros.frame_processor import FrameSetProcessor
    from maptr_ros.ros.node_params import NodeParams
    from maptr_ros.ros.tf_buffer import TransformBuffer

    params = NodeParams(model_file=str(model_file), tracking=False)
    pipe = build_pipeline(params)
    stats = NodeStats(params.cameras)

    class Calib:  # what the processor reads at construction (lane_msgs needs no calibration)
        lidar2ego = np.eye(4)
        tf = TransformBuffer()

    proc = FrameSetProcessor(params, Calib(), pipe, stats)
    try:
        proc._last_set = (1, [object()], np.eye(4))  # not an element: lanes fail
        assert proc.lane_msgs() == (None, None)
        assert stats.faults["lanes"] == 1
        proc._last_set = (1, [], np.eye(4))
        lanes, grid = proc.lane_msgs()
        assert lanes is not None and lanes.lanes == [] and grid is not None
    finally:
        proc.close()
