"""Start the map node (resolved like ``ros2 run``) and the helper processes, read their records."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from maptr_ros.ros_process import ros2_run_argv, start_logged, stop_process

HELPERS = "maptr_ros.testing"


TINY_CLASSES = ("divider", "ped_crossing", "boundary")
"""The classes of the tiny test model (:mod:`maptr_ros.testing.model_file`)."""


def map_node_params(
    model_file,
    *extra: str,
    log_throttle_s: float = 0.5,
    tracking: bool = False,
    classes=TINY_CLASSES,
    lanes: bool = False,
) -> list[str]:
    """``--ros-args`` of map_node on a test model: 1 torch thread, log lines throttled to
    ``log_throttle_s``, ``tracking`` off by default (per-frame outputs, comparable with the
    pipeline's), every score threshold 0 (a random model then outputs every query), ``lanes`` and
    ``drivable`` off unless ``lanes`` (lanes between every query of a random model cost seconds a
    set), then ``-p`` per ``extra`` item (``NAME:=VALUE``; a later item wins)."""
    args = [
        "-p",
        f"model_file:={model_file}",
        "-p",
        "torch_threads:=1",
        "-p",
        f"log_throttle_s:={log_throttle_s}",
    ]
    args += ["-p", f"tracking:={str(tracking).lower()}"]
    args += ["-p", f"lanes:={str(lanes).lower()}", "-p", f"drivable:={str(lanes).lower()}"]
    for c in ["default", *classes]:
        args += ["-p", f"score_threshold.{c}:=0.0"]
    for e in extra:
        args += ["-p", e]
    return args


class RosProcesses:
    """The node, a camera publisher and a map listener in one DDS environment, logs in ``workdir``."""

    def __init__(self, env: dict, workdir: Path):
        self.env, self.workdir = env, Path(workdir)
        self.procs: dict = {}

    def _start(self, name, argv):
        self.procs[name] = start_logged(argv, self.env, self.workdir / f"{name}.log", new_session=True)
        return self.procs[name]

    def start_node(self, *ros_args: str):
        """``ros2 run maptr_ros map_node --ros-args <ros_args>``."""
        return self._start("node", ros2_run_argv("maptr_ros", "map_node", "--ros-args", *ros_args))

    def start_helper(self, name: str, helper: str, log_flag: str, *args: str):
        """``python -m maptr_ros.testing.<helper> <log_flag> <workdir>/<name>.jsonl <args>`` as ``name``."""
        log = str(self.workdir / f"{name}.jsonl")
        return self._start(name, [sys.executable, "-m", f"{HELPERS}.{helper}", log_flag, log, *args])

    def start_listener(self, *args: str):
        """:mod:`maptr_ros.testing.map_listener`, records in ``listener.jsonl``."""
        return self.start_helper("listener", "map_listener", "--out", *args)

    def start_publisher(self, *args: str, helper: str = "camera_publisher"):
        """A publishing helper (``camera_publisher``, ``fault_publisher``, ``driver_camera``),
        frames logged in ``publisher.jsonl``."""
        return self.start_helper("publisher", helper, "--log", *args)

    def records(self, name: str) -> list:
        path = self.workdir / f"{name}.jsonl"
        if not path.exists():
            return []
        out = []
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a line being written
                pass
        return out

    def log(self, name: str) -> str:
        path = self.workdir / f"{name}.log"
        return path.read_text() if path.exists() else ""

    def wait_for(self, predicate, timeout: float, what: str) -> None:
        """Poll ``predicate()`` until true; fail with the node's log when a process died or time ran out."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            dead = [n for n, p in self.procs.items() if p.poll() not in (None, 0)]
            if dead:
                raise AssertionError(f"{dead} exited while waiting for {what}:\n{self.log(dead[0])}")
            time.sleep(0.2)
        raise AssertionError(
            f"timed out after {timeout} s waiting for {what}; node log:\n{self.log('node')[-3000:]}"
        )

    def stop(self, name: str, sig=signal.SIGTERM, timeout: float = 15.0) -> int:
        """Send ``sig`` and return the exit code (SIGTERM after ``timeout`` when ``sig`` is another,
        SIGKILL at last: :func:`~maptr_ros.ros_process.stop_process`)."""
        return stop_process(self.procs[name], sig, timeout)

    def close(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is None:
                self.stop(name, signal.SIGTERM, timeout=5.0)


def run_client(env: dict, helper: str, *args: str, timeout: float) -> list:
    """Run a service-client helper (``python -m maptr_ros.testing.<helper> <args>``) to its end and
    return its JSON records (AssertionError with its stderr when it fails or runs past ``timeout``)."""
    out = subprocess.run(
        [sys.executable, "-m", f"{HELPERS}.{helper}", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if out.returncode != 0:
        raise AssertionError(f"{helper} failed ({out.returncode}): {out.stderr[-2000:]}")
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def lifecycle(env: dict, *steps: str, node: str = "map_node", timeout: float = 60.0) -> list:
    """Run the lifecycle client (:mod:`maptr_ros.testing.lifecycle_client`) (``get`` / transition labels) and return its JSON records."""
    args = ["--node", node, "--timeout", str(timeout), *steps]
    return run_client(env, "lifecycle_client", *args, timeout=timeout * (len(steps) + 1) + 30)


def params(env: dict, node: str, command: str, *items: str, timeout: float = 90.0) -> list:
    """Run the parameter client (:mod:`maptr_ros.testing.param_client`): ``set NAME:=VALUE...`` or
    ``describe NAME...`` on ``node`` (fully qualified); its JSON records."""
    return run_client(env, "param_client", "--node", node, command, *items, timeout=timeout)
