"""Start the map node (resolved like ``ros2 run``) and the helper processes, read their records."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from maptr_ros.ros_process import ros2_run_argv

HELPERS = "maptr_ros.testing"


class RosProcesses:
    """The node, a camera publisher and a map listener in one DDS environment, logs in ``workdir``."""

    def __init__(self, env: dict, workdir: Path):
        self.env, self.workdir = env, Path(workdir)
        self.procs: dict = {}
        self._logs: dict = {}

    def _start(self, name, argv):
        self._logs[name] = log = open(self.workdir / f"{name}.log", "w")
        self.procs[name] = subprocess.Popen(
            argv, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        return self.procs[name]

    def start_node(self, *ros_args: str):
        """``ros2 run maptr_ros map_node --ros-args <ros_args>``."""
        return self._start("node", ros2_run_argv("maptr_ros", "map_node", "--ros-args", *ros_args))

    def start_listener(self, *args: str):
        return self._start(
            "listener",
            [
                sys.executable,
                "-m",
                f"{HELPERS}.map_listener",
                "--out",
                str(self.workdir / "listener.jsonl"),
                *args,
            ],
        )

    def start_publisher(self, *args: str):
        return self._start(
            "publisher",
            [
                sys.executable,
                "-m",
                f"{HELPERS}.camera_publisher",
                "--log",
                str(self.workdir / "publisher.jsonl"),
                *args,
            ],
        )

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
        """Send ``sig`` and return the exit code (the process is killed after ``timeout``)."""
        p = self.procs[name]
        if p.poll() is None:
            os.kill(p.pid, sig)
        try:
            return p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            return -9

    def close(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is None:
                self.stop(name, signal.SIGTERM, timeout=5.0)
        for log in self._logs.values():
            log.close()


def lifecycle(env: dict, *steps: str, node: str = "map_node", timeout: float = 60.0) -> list:
    """Run the lifecycle client (:mod:`maptr_ros.testing.lifecycle_client`) (``get`` / transition labels) and return its JSON records."""
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            f"{HELPERS}.lifecycle_client",
            "--node",
            node,
            "--timeout",
            str(timeout),
            *steps,
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout * (len(steps) + 1) + 30,
    )
    if out.returncode != 0:
        raise AssertionError(f"lifecycle client failed ({out.returncode}): {out.stderr[-2000:]}")
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
