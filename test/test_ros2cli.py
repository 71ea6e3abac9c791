"""The node through the real ROS 2 command-line tools: ``ros2 launch`` with each argument of the
launch file, ``ros2 run``, ``ros2 node / param / lifecycle / topic / interface``, and the README's
node and launch commands as written.

The tools are the upstream Jazzy sources (``../shared/ros2cli``, installed into the venv by
``scripts/setup.sh``; a Jazzy install has them anyway); without them these tests skip. Everything
runs on the shared-memory-only DDS profile with a domain of its own and the ros2 daemon of that
domain, stopped at the end. ``ros2 param set`` and ``ros2 lifecycle set`` exit 0 also when the
node refuses, so their output is read; ``ros2 launch`` is stopped by SIGINT to its process group.
"""

from __future__ import annotations

import importlib.util
import itertools
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from maptr_ros.ros.node_params import NodeParams, ros_defaults
from maptr_ros.ros_process import claim_domain, local_dds_env, release_domain
from maptr_ros.testing.launch import TINY_CLASSES

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.prefix) / "bin"
ROS2 = str(BIN / "ros2") if (BIN / "ros2").is_file() else shutil.which("ros2")
HAVE_TOOLS = ROS2 is not None and all(
    importlib.util.find_spec(m) is not None
    for m in ("ros2launch", "ros2param", "ros2lifecycle", "launch_ros")
)

pytestmark = [
    pytest.mark.ros,
    pytest.mark.slow,
    pytest.mark.skipif(
        not HAVE_TOOLS,
        reason="the ros2 command-line tools are not installed (a Jazzy install has them; here "
        "scripts/setup.sh installs them from ../shared/ros2cli when that folder exists)",
    ),
]

NS, NAME = "/cli", "mapper"
NODE = f"{NS}/{NAME}"
CAMERAS = NodeParams().cameras


class Cli:
    """ros2 commands and long-running processes in one DDS environment (logs in ``workdir``)."""

    def __init__(self, env: dict, workdir: Path):
        self.env, self.workdir = env, workdir
        self.procs: list = []

    def run(self, *args: str, timeout: float = 60.0, check: bool = True) -> subprocess.CompletedProcess:
        """``ros2 <args>`` to its end (stdout and stderr together in ``.stdout``)."""
        out = subprocess.run(
            [ROS2, *args],
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            timeout=timeout,
            cwd=self.workdir,
        )
        if check and out.returncode != 0:
            raise AssertionError(f"ros2 {shlex.join(args)} exited {out.returncode}:\n{out.stdout}")
        return out

    def until(self, predicate, timeout: float, what: str, proc=None):
        """Poll ``predicate()`` until it returns something true (returned); fail after ``timeout``
        or when ``proc`` ended."""
        end = time.monotonic() + timeout
        last = None
        while time.monotonic() < end:
            last = predicate()
            if last:
                return last
            if proc is not None and proc.poll() is not None:
                raise AssertionError(
                    f"process ended ({proc.returncode}) waiting for {what}:\n{self.log(proc)}"
                )
            time.sleep(0.3)
        raise AssertionError(
            f"timed out after {timeout} s waiting for {what}" + (f":\n{self.log(proc)}" if proc else "")
        )

    def start(self, name: str, argv: list, cwd: Path | None = None) -> subprocess.Popen:
        log = open(self.workdir / f"{name}.log", "w")
        p = subprocess.Popen(
            argv,
            env=self.env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            cwd=cwd or self.workdir,
        )
        p.log_path = self.workdir / f"{name}.log"
        self.procs.append(p)
        return p

    def start_ros2(self, name: str, *args: str) -> subprocess.Popen:
        return self.start(name, [ROS2, *args])

    @staticmethod
    def log(proc) -> str:
        return proc.log_path.read_text() if proc is not None and proc.log_path.exists() else ""

    @staticmethod
    def stop(proc, sig=signal.SIGINT, timeout: float = 30.0) -> int:
        """Send ``sig`` to the process group; its exit code (killed after ``timeout``: -9)."""
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return -9

    def state(self, node: str) -> str:
        """``ros2 lifecycle get`` -> the state label ('' while the node is not found)."""
        out = self.run("lifecycle", "get", node, check=False, timeout=30).stdout.strip()
        m = re.fullmatch(r"(\w+) \[\d+\]", out.splitlines()[-1] if out else "")
        return m[1] if m else ""

    def wait_state(self, node: str, state: str, timeout: float = 90.0, proc=None) -> None:
        self.until(lambda: self.state(node) == state, timeout, f"{node} {state}", proc)

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                self.stop(p, signal.SIGTERM, timeout=10)
        self.run("daemon", "stop", check=False, timeout=30)


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    work = tmp_path_factory.mktemp("ros2cli")
    domain = claim_domain()  # a domain of its own (the ros2 daemon is per domain)
    env = local_dds_env(domain)
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    env["ROS_HOME"] = env["ROS_LOG_DIR"] = str(work / "ros_home")
    c = Cli(env, work)
    yield c
    c.close()
    release_domain(domain)


@pytest.fixture(scope="module")
def params_file(cli, model_file):
    """A params file for a fast test node: the test model, 1 torch thread, thresholds 0."""
    path = cli.workdir / "test_params.yaml"
    values = {"torch_threads": 1, "tracking": False, "model_file": str(model_file)}
    values["score_threshold"] = dict.fromkeys(("default", *TINY_CLASSES), 0.0)
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))
    return path


def launch_args(**kw) -> list:
    return ["launch", "maptr_ros", "map_node.launch.py", *(f"{k}:={v}" for k, v in kw.items())]


REMAPS = ";".join(
    f"{cam}/{topic}:=/{cam}/{topic}" for cam in CAMERAS for topic in ("image_raw/compressed", "camera_info")
)
"""The namespaced node's camera topics remapped to the root namespace (where the publisher is)."""


@pytest.fixture(scope="module")
def launched(cli, params_file, model_file):
    """One node for the param / topic / lifecycle checks, launched with namespace, node_name,
    params_file, model_file and remaps (autostart from the params file: the default true), fed by
    a camera publisher in the root namespace through the remaps."""
    proc = cli.start_ros2(
        "launch",
        *launch_args(
            namespace=NS, node_name=NAME, params_file=params_file, model_file=model_file, remaps=REMAPS
        ),
    )
    cli.wait_state(NODE, "active", proc=proc)
    pub = cli.start(
        "publisher", [sys.executable, "-m", "maptr_ros.testing.camera_publisher", "--scale", "0.2"]
    )
    yield proc
    cli.stop(pub, signal.SIGTERM)
    cli.stop(proc)


def test_interface_show_of_both_messages(cli):
    arr = cli.run("interface", "show", "maptr_msgs/msg/MapElementArray").stdout
    for line in ("std_msgs/Header header", "string[] class_names", "MapElement[] elements"):
        assert line in arr, arr
    assert "geometry_msgs/Polygon observed_area" in arr
    el = cli.run("interface", "show", "maptr_msgs/msg/MapElement").stdout
    for line in ("uint8 class_id", "float32 score", "geometry_msgs/Point[] points", "uint32 instance_id"):
        assert line in el, el


def test_launch_arguments_namespace_name_params_model_and_remaps(cli, launched, model_file):
    nodes = cli.run("node", "list").stdout.split()
    assert NODE in nodes
    info = cli.run("node", "info", NODE).stdout
    assert f"{NS}/map/elements: maptr_msgs/msg/MapElementArray" in info  # namespace moved the outputs
    assert "/cam_front/image_raw/compressed: sensor_msgs/msg/CompressedImage" in info  # remapped
    assert f"{NS}/cam_front/image_raw/compressed" not in info
    assert cli.run("param", "get", NODE, "model_file").stdout.strip() == f"String value is: {model_file}"
    assert cli.run("param", "get", NODE, "torch_threads").stdout.strip() == "Integer value is: 1"  # the file


def test_param_list_describe_get_dump(cli, launched, model_file):
    listed = {line.strip() for line in cli.run("param", "list", NODE).stdout.splitlines()}
    assert set(ros_defaults()) <= listed
    described = cli.run("param", "describe", NODE, "tf_cache_s").stdout
    assert "Type: double" in described and "history of timed transforms kept" in described
    assert "Min value: 0.0" in described and "read at configure" in described
    pose = cli.run("param", "get", NODE, "lidar_pose").stdout.strip()
    assert pose == "Double values are: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"  # a value, not "not set"

    dumped = yaml.safe_load(cli.run("param", "dump", NODE).stdout)[NODE]["ros__parameters"]
    flat = {}
    for key, value in dumped.items():
        flat.update({f"{key}.{k}": v for k, v in value.items()} if isinstance(value, dict) else {key: value})
    expected = NodeParams.from_yaml(cli.workdir / "test_params.yaml").ros_values()
    expected["model_file"] = str(model_file)
    for name, value in expected.items():
        assert name in flat, f"param dump lacks {name}"
        assert flat[name] == pytest.approx(value) if isinstance(value, float) else flat[name] == value, name
    # the dump is a params file: it loads again (rclpy's own parameters ignored)
    path = cli.workdir / "dumped.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": dumped}}))
    assert NodeParams.from_yaml(path).ros_values() == expected


def test_param_set_live_refused_and_out_of_range(cli, launched):
    out = cli.run("param", "set", NODE, "score_threshold.divider", "0.5").stdout
    assert out.strip() == "Set parameter successful"
    assert cli.run("param", "get", NODE, "score_threshold.divider").stdout.strip() == "Double value is: 0.5"
    refused = cli.run("param", "set", NODE, "cameras", "[a, b]").stdout  # exit 0: read the output
    assert "Setting parameter failed" in refused
    assert "parameter 'cameras' is read at configure and the node is active" in refused
    out = cli.run("param", "set", NODE, "score_threshold.divider", "1.5").stdout
    assert "Setting parameter failed" in out, out


def test_topic_hz_and_echo_on_the_outputs(cli, launched):
    echo = cli.run("topic", "echo", "--once", f"{NS}/map/elements", timeout=120).stdout
    assert "frame_id: base_link" in echo and "class_names:" in echo and "- divider" in echo, echo
    hz = cli.start_ros2("hz", "topic", "hz", "--window", "5", f"{NS}/map/markers")
    rate = cli.until(lambda: re.search(r"average rate: ([\d.]+)", Cli.log(hz)), 60, "topic hz", hz)
    cli.stop(hz)
    assert float(rate[1]) > 0.1
    diag = cli.run("topic", "echo", "--once", "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray").stdout
    assert f"name: '{NAME}: inference'" in diag and "key: published" in diag, diag


def test_lifecycle_every_transition_invalid_ones_and_shutdown_exits(cli, launched):
    """The last check on the launched node: every transition, refusals, then shutdown ends the
    node (code 0) and with it the launch."""
    assert "deactivate [4]" in cli.run("lifecycle", "list", NODE).stdout
    steps = [  # (transition, valid in the state it meets, the state then: checked where given)
        ("deactivate", True, None),
        ("deactivate", False, "inactive"),  # twice
        ("cleanup", True, None),
        ("activate", False, "unconfigured"),  # before configure
        ("configure", True, None),
        ("activate", True, "active"),
        ("configure", False, None),  # while active
    ]
    for transition, ok, state in steps:
        out = cli.run("lifecycle", "set", NODE, transition, check=False, timeout=60)
        if ok:
            assert out.returncode == 0 and "Transitioning successful" in out.stdout, (transition, out.stdout)
        else:
            assert out.returncode != 0 and "Unknown transition requested" in out.stdout, (
                transition,
                out.stdout,
            )
        if state:
            assert cli.state(NODE) == state, transition
    assert "Transitioning successful" in cli.run("lifecycle", "set", NODE, "shutdown").stdout
    assert launched.wait(timeout=60) == 0, Cli.log(launched)  # the node exited 0, the launch ended
    log = Cli.log(launched)
    assert "finalized, exiting" in log and "process has finished cleanly" in log, log


def test_launch_autostart_from_the_params_file_and_the_argument(cli, params_file):
    """autostart is passed to the node only when given: ``autostart: false`` in a params file
    holds; ``autostart:=true`` overrides it; ``autostart:=false`` alone holds too."""
    off = cli.workdir / "autostart_off.yaml"
    values = yaml.safe_load(params_file.read_text())
    values["/**"]["ros__parameters"]["autostart"] = False
    off.write_text(yaml.safe_dump(values))
    cases = [
        ({"params_file": off}, "unconfigured"),
        ({"params_file": off, "autostart": "true"}, "active"),
        ({"params_file": params_file, "autostart": "false"}, "unconfigured"),
    ]
    procs = [
        cli.start_ros2(f"as{k}", *launch_args(node_name=f"as{k}", **kw)) for k, (kw, _) in enumerate(cases)
    ]
    try:
        for k, (proc, (_, state)) in enumerate(zip(procs, cases)):
            cli.wait_state(f"/as{k}", state, proc=proc)
        for k, (proc, (_, state)) in enumerate(zip(procs, cases)):
            if state == "unconfigured":  # still there, nothing loaded (the autostarted one is active)
                assert cli.state(f"/as{k}") == "unconfigured" and "model '" not in Cli.log(proc)
    finally:
        codes = [cli.stop(p) for p in procs]
    assert codes == [0, 0, 0], [Cli.log(p) for p in procs]


def test_launch_refuses_a_missing_params_file(cli):
    out = cli.run(*launch_args(params_file="/nonexistent/map_node.yaml"), check=False, timeout=60)
    assert out.returncode != 0, out.stdout
    assert "params_file '/nonexistent/map_node.yaml' is not a file" in out.stdout
    assert "process started" not in out.stdout  # no node on built-in defaults


def test_ros2_run_failed_start_is_one_line(cli):
    """A failed start: the node's one line (then ros2run's own), exit code 1. The old template
    typed on a command line (rcl would die parsing it): one line saying what to write."""
    run = ("run", "maptr_ros", "map_node", "--ros-args", "-p")
    missing = cli.start_ros2("missing", *run, "model_file:=/nonexistent/m.pt")
    template = cli.start_ros2("template", *run, "image_topic:={camera}/image_rect/compressed")
    assert missing.wait(timeout=120) == 1
    lines = [line for line in Cli.log(missing).splitlines() if not line.startswith("[ros2run]")]
    assert len(lines) == 1 and "model file not found: /nonexistent/m.pt; autostart: exiting" in lines[0], (
        lines
    )
    assert template.wait(timeout=120) == 1
    lines = [line for line in Cli.log(template).splitlines() if not line.startswith("[ros2run]")]
    assert lines == [
        "map_node: -p image_topic:={camera}/image_rect/compressed: {camera} templates are gone: "
        "write -p image_topic:=image_rect/compressed"
    ], lines


def test_ros2_run_configure_by_hand_and_shutdown_exits(cli, model_file):
    """``ros2 run`` with autostart false, a renamed node and a relative topic name: a topic
    parameter set wrong is refused at once with the reason; configure, then shutdown from
    inactive ends the process with 0."""
    args = ["-r", "__node:=runner", "-p", "autostart:=false", "-p", f"model_file:={model_file}"]
    proc = cli.start_ros2(
        "run", "run", "maptr_ros", "map_node", "--ros-args", *args, "-p", "image_topic:=image_rect/compressed"
    )
    cli.wait_state("/runner", "unconfigured", proc=proc)
    out = cli.run("param", "set", "/runner", "image_topic", "/abs/topic").stdout
    assert "Setting parameter failed" in out and "must be a relative topic name" in out, out
    assert "Transitioning successful" in cli.run("lifecycle", "set", "/runner", "configure").stdout
    assert "Transitioning successful" in cli.run("lifecycle", "set", "/runner", "shutdown").stdout
    assert proc.wait(timeout=60) == 0, Cli.log(proc)
    assert "shutdown from 'inactive': finalized, exiting" in Cli.log(proc)


README_SECTIONS = ("On a normal ROS 2 Jazzy install", "The node: ")


def readme_commands() -> list[str]:
    """The ``ros2 run maptr_ros map_node`` / ``ros2 launch maptr_ros`` lines of the code blocks in
    the README's Jazzy and node sections and of docs/node.md (comments and a trailing ``&`` cut), and the venv route's
    direct executable."""
    text = (ROOT / "README.md").read_text()
    sections = [s for s in re.split(r"\n## ", text) if s.startswith(README_SECTIONS)]
    assert len(sections) == len(README_SECTIONS), "README sections renamed"
    sections.append((ROOT / "docs" / "node.md").read_text())  # the node's own page
    out = []
    for block in re.findall(r"```bash\n(.*?)```", "\n".join(sections), re.S):
        for line in block.splitlines():
            for part in re.split(r"#\s*(?:or:|venv route[^:]*:)\s*", line):
                cmd = part.split(" #")[0].strip().removesuffix("&").strip()
                if re.match(
                    r"(ros2 (run maptr_ros map_node|launch maptr_ros)|\.venv/lib/maptr_ros/map_node)\b", cmd
                ):
                    out.append(cmd)
    return list(dict.fromkeys(out))


def test_readme_node_and_launch_commands_as_written(cli):
    """Each node / launch command of the README, run as typed from the repository root (the
    shipped weights): the node comes up active, then Ctrl-C ends it with 0. A launch (its own
    namespace) runs beside a ``ros2 run`` (root namespace) to save time."""
    cmds = readme_commands()
    launches = [c for c in cmds if c.startswith("ros2 launch")]
    runs = [c for c in cmds if not c.startswith("ros2 launch")]
    assert launches and runs, cmds
    rounds = [[c for c in pair if c] for pair in itertools.zip_longest(launches, runs)]
    for k, commands in enumerate(rounds):
        started = []
        try:
            for j, cmd in enumerate(commands):
                argv = shlex.split(cmd)
                ns = next((a.split(":=", 1)[1] for a in argv if a.startswith("namespace:=")), "")
                argv = [ROS2, *argv[1:]] if argv[0] == "ros2" else [str(ROOT / argv[0]), *argv[1:]]
                started.append((cmd, ns, cli.start(f"readme{k}_{j}", argv, cwd=ROOT)))  # as typed at the root
            for _cmd, ns, proc in started:
                cli.wait_state(f"{ns}/map_node", "active", timeout=120, proc=proc)
        finally:
            codes = [(cmd, cli.stop(proc), Cli.log(proc)) for cmd, _, proc in started]
        assert all(rc == 0 for _, rc, _ in codes), codes
