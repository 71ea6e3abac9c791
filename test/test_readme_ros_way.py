"""The README's "same drive the ROS way" block: it is the demo's drive, node and replay speed, and
it runs as typed (``ros2 launch`` in the background, ``maptr-replay`` into it, score, pictures,
``kill %1``) through the real ROS 2 command-line tools."""

import os
import shlex
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCK_TITLE = "The same drive the ROS way"


def ros_way_block() -> list[str]:
    """The block's command lines, comments left out."""
    text = (ROOT / "README.md").read_text()
    block = text[text.index(BLOCK_TITLE) :].split("```bash\n", 1)[1].split("```", 1)[0]
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


def _args(prog: str) -> list[str]:
    line = next(c for c in ros_way_block() if c.startswith(prog + " "))
    return shlex.split(line.split("&&")[0])[1:]


def test_ros_way_block_is_the_demos_drive():
    """The bag, the node and the rate of the block are the demo's (issue: 1600x900 images, another
    layout and rate 1.0 gave 33 of 48 outputs and another mAP)."""
    import inspect

    from maptr_ros.bag.demo_bag import write_demo_bag
    from maptr_ros.tools import demo, make_demo_bag, replay

    ref = demo.build_parser().parse_args([])
    bag = make_demo_bag.build_parser().parse_args(_args("maptr-make-demo-bag"))
    assert (bag.frames, bag.image_scale, bag.seed, bag.kind) == (
        ref.frames,
        ref.image_scale,
        ref.seed,
        ref.kind,
    )
    defaults = {k: p.default for k, p in inspect.signature(write_demo_bag).parameters.items()}
    assert (bag.split, bag.output_frame, bag.jpeg_quality) == (
        defaults["split"],
        defaults["output_frame"],
        defaults["jpeg_quality"],
    )  # what maptr-demo's write_demo_bag call leaves at the defaults
    rep = replay.build_parser().parse_args(_args("maptr-replay"))
    assert rep.rate == ref.rate and rep.bag == "demo_bag"
    assert not rep.node_params and rep.model_file is None and not rep.start_node
    launch = _args("ros2")
    assert launch[:3] == ["launch", "maptr_ros", "map_node.launch.py"]
    assert launch[3:] == [
        f"namespace:={rep.namespace}",
        "&",
    ]  # in the background; the installed params, shipped weights
    assert ros_way_block()[-1] == "kill %1"


def _has_ros2_launch(env) -> bool:
    try:
        run = subprocess.run(["ros2", "launch", "--help"], env=env, capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return run.returncode == 0


def _session_pids(sid: int) -> list[int]:
    """Processes of the session ``sid`` (the block's shell and what it started)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                out.append(int(entry.name))
    return out


@pytest.mark.ros
@pytest.mark.slow
def test_ros_way_block_runs_as_typed(tmp_path, ros_env):
    """The block in an interactive-like shell (job control on, as when typed), after
    ``source scripts/env.sh``; only the drive is made short (``--frames 6``) and small."""
    env = dict(ros_env, PATH=f"{ROOT / '.venv' / 'bin'}:{ros_env['PATH']}")
    env.pop("AMENT_PREFIX_PATH", None)  # scripts/env.sh sets it
    if not _has_ros2_launch(dict(env, AMENT_PREFIX_PATH=str(ROOT / ".venv"))):
        pytest.skip("the ros2 command-line tools (ros2 launch) are not installed in this environment")
    lines = [
        c + " --frames 6 --image-scale 0.2" if c.startswith("maptr-make-demo-bag ") else c
        for c in ros_way_block()
    ]
    script = "\n".join(["set -m", f"source {shlex.quote(str(ROOT / 'scripts' / 'env.sh'))}", *lines])
    proc = subprocess.Popen(
        ["bash", "-e", "-c", script],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        out, _ = proc.communicate(timeout=420)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        raise AssertionError(f"the block ran past 420 s:\n{out[-4000:]}") from None
    left = _session_pids(proc.pid)
    deadline = time.monotonic() + 30
    while left and time.monotonic() < deadline:  # kill %1: the launch stops the node
        time.sleep(0.5)
        left = _session_pids(proc.pid)
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 0, out[-4000:]
    assert not left, f"processes left after kill %1: {left}\n{out[-3000:]}"
    assert "frame sets: 6 sent" in out, out[-4000:]
    assert "publishing /perception/map/elements" in out  # the launched node, namespaced
    assert "motion compensation" not in out  # the demo bag's odom frame is the node's fixed frame
    assert sorted((tmp_path / "pictures").glob("bev_*.png")), out[-2000:]
    from maptr_ros.bag.io import BagReader

    custom = BagReader(tmp_path / "recording").custom_data
    assert custom["maptr.status"] == "complete" and custom["maptr.namespace"] == "/perception"
