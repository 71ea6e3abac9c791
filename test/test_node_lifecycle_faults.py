"""Regressions of the node's process: refused lifecycle transitions keep it running
(rclpy 7.1.6 let an exception escape from the change_state service: the node exited 1), and
start-up problems end with one line instead of a traceback."""

import os
import signal
import subprocess
import time

import pytest

from maptr_ros.ros_process import ros2_run_argv
from maptr_ros.testing.launch import lifecycle

pytestmark = pytest.mark.ros

# lifecycle_msgs/Transition ids
CONFIGURE, CLEANUP, ACTIVATE, DEACTIVATE = 1, 2, 3, 4


def steps(ros_env, *names):
    return [(s["step"], s.get("success"), s["state"]) for s in lifecycle(ros_env, *names)]


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_invalid_transitions_are_refused_and_the_node_keeps_running(procs, model_file, ros_env):
    procs.start_node("-p", f"model_file:={model_file}", "-p", "torch_threads:=1", "-p", "autostart:=false")
    assert steps(ros_env, f"id:{ACTIVATE}", f"id:{DEACTIVATE}", f"id:{CLEANUP}", "activate") == [
        (f"id:{ACTIVATE}", False, "unconfigured"),  # activate before configure
        (f"id:{DEACTIVATE}", False, "unconfigured"),
        (f"id:{CLEANUP}", False, "unconfigured"),
        ("activate", False, "unconfigured"),  # by label too
    ]
    assert procs.procs["node"].poll() is None, procs.log("node")
    assert steps(ros_env, f"id:{CONFIGURE}", f"id:{DEACTIVATE}", f"id:{ACTIVATE}") == [
        (f"id:{CONFIGURE}", True, "inactive"),
        (f"id:{DEACTIVATE}", False, "inactive"),  # not active yet
        (f"id:{ACTIVATE}", True, "active"),
    ]
    assert steps(
        ros_env, f"id:{CLEANUP}", "cleanup", f"id:{CONFIGURE}", f"id:{DEACTIVATE}", "deactivate"
    ) == [
        (f"id:{CLEANUP}", False, "active"),  # cleanup while active
        ("cleanup", False, "active"),
        (f"id:{CONFIGURE}", False, "active"),
        (f"id:{DEACTIVATE}", True, "inactive"),
        ("deactivate", False, "inactive"),  # deactivate twice
    ]
    assert steps(ros_env, f"id:{CLEANUP}", "get") == [
        (f"id:{CLEANUP}", True, "unconfigured"),
        ("get", None, "unconfigured"),
    ]
    assert procs.procs["node"].poll() is None, procs.log("node")
    log = procs.log("node")
    assert "refused lifecycle transition id 3 in state 'unconfigured' (valid: 1 configure, 5 shutdown)" in log
    assert "Traceback" not in log
    assert procs.stop("node", signal.SIGINT) == 0, procs.log("node")


def run_node(ros_env, *args, timeout=60):
    out = subprocess.run(
        ros2_run_argv("maptr_ros", "map_node", *args),
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return out.returncode, (out.stdout + out.stderr).strip().splitlines()


@pytest.mark.timeout(120)
def test_missing_or_malformed_params_file_is_one_line(ros_env, tmp_path):
    missing = tmp_path / "nope.yaml"
    assert run_node(ros_env, "--ros-args", "--params-file", str(missing)) == (
        1,
        [f"map_node: {missing}: params file not found"],
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("map_node: [\n")
    rc, lines = run_node(ros_env, "--ros-args", "--params-file", str(bad))
    assert (
        rc == 1 and len(lines) == 1 and lines[0].startswith(f"map_node: {bad}: not a YAML params file (")
    ), lines


def wait_for_mapping(p: subprocess.Popen, needle: str, timeout_s: float = 60.0) -> None:
    """Wait until the process ``p`` has mapped a file whose path holds ``needle`` (a shared
    library it imports, a shared-memory segment it opens); fail if it ends or takes too long."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert p.poll() is None, f"ended with {p.returncode} before mapping {needle}"
        try:
            with open(f"/proc/{p.pid}/maps") as f:
                if needle in f.read():
                    return
        except OSError:
            pass
        time.sleep(0.005)
    raise AssertionError(f"no {needle} mapped within {timeout_s} s")


@pytest.mark.slow
@pytest.mark.timeout(120)
# The phase of the start-up is recognised by what the process has mapped: rclpy's C extension or
# torch's library (the node module's imports are loading; our handler is installed by then, the
# console-script wrapper runs before any of our code) or a Fast DDS shared-memory segment (rclpy is
# up; the node is being made and configured, the model read).
@pytest.mark.parametrize(
    "phase, needle",
    [("rclpy", "_rclpy_pybind11"), ("torch", "libtorch_cpu"), ("dds", "/dev/shm/fastrtps_")],
)
def test_ctrl_c_during_start_up_is_one_line(ros_env, model_file, phase, needle):
    """Ctrl-C while the node's modules load or its model is read: exit 0, one line, no traceback."""
    p = subprocess.Popen(
        ros2_run_argv("maptr_ros", "map_node", "--ros-args", "-p", f"model_file:={model_file}"),
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        wait_for_mapping(p, needle)
    except AssertionError:
        p.kill()
        raise
    os.kill(p.pid, signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    lines = out.strip().splitlines()
    assert p.returncode == 0 and "Traceback" not in out, out
    if "listening to" not in out:  # (a fast machine may have started the node already)
        assert lines[-1] == "map_node: interrupted during start-up", out
        assert not any("Error" in line or "error" in line for line in lines), out
