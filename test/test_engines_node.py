"""map_node with ``backend`` through real DDS: ``onnxruntime`` publishes the elements the torch
pipeline computes (the export made at configure into the engine cache), ``tensorrt`` on a CPU
machine fails the start with one clear line and exit code 1."""

import signal

import pytest

from maptr_ros.model import get_config
from maptr_ros.testing.launch import RosProcesses

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CLASSES = ["divider", "ped_crossing", "boundary"]


def node_args(model_file, *extra):
    # tracking off: per-frame outputs, at most max_num elements each (coasting tracks add more)
    args = ["-p", f"model_file:={model_file}", "-p", "torch_threads:=1", "-p", "tracking:=false"]
    for c in ["default", *CLASSES]:
        args += ["-p", f"score_threshold.{c}:=0.0"]
    for e in extra:
        args += ["-p", e]
    return args


@pytest.fixture
def procs(ros_env, tmp_path):
    ros_env = dict(ros_env, MAPTR_ENGINE_CACHE=str(tmp_path / "engine_cache"))
    p = RosProcesses(ros_env, tmp_path)
    yield p
    p.close()


@pytest.mark.timeout(240)
def test_onnxruntime_backend_publishes(procs, model_file, tmp_path):
    procs.start_node(*node_args(model_file, "backend:=onnxruntime"))
    procs.start_listener()
    procs.start_publisher()  # frames until the outputs are there, however slow the machine
    procs.wait_for(
        lambda: sum(r["topic"] == "elements" for r in procs.records("listener")) >= 3,
        180,
        "3 outputs from the onnxruntime backend",
    )
    assert procs.stop("node", signal.SIGINT) == 0, procs.log("node")
    assert list((tmp_path / "engine_cache").glob("tiny_random-*.onnx")), "no cached export"
    elements = [r for r in procs.records("listener") if r["topic"] == "elements"]
    k = get_config("tiny").max_num
    assert all(r["model_name"] == "tiny_random" and len(r["class_ids"]) <= k for r in elements)
    assert all(set(r["n_points"]) <= {20} for r in elements)


@pytest.mark.timeout(90)
def test_unusable_backend_fails_the_start_with_one_line(procs, model_file):
    procs.start_node(*node_args(model_file, "backend:=tensorrt"))
    rc = procs.procs["node"].wait(timeout=60)
    log = procs.log("node")
    assert rc == 1 and "backend 'tensorrt' needs a CUDA device (device 'cpu')" in log, log
