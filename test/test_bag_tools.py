"""The installed bag tools (``ros2 run maptr_ros <tool>`` resolution) on bad input: one line naming
the file and the problem, exit code 1, never a traceback; recordings without outputs are refused."""

import json
import subprocess

import pytest

from maptr_ros.bag import topics as T
from maptr_ros.bag.demo_bag import write_demo_bag
from maptr_ros.bag.io import BagReader, BagWriter
from maptr_ros.bag.replay_options import INPUT_PROBLEMS_KEY, STATUS_KEY
from maptr_ros.bag.score import format_report, score_bag
from maptr_ros.bag.typestore import ELEMENT_ARRAY
from maptr_ros.ros_process import resolve_executable

pytestmark = pytest.mark.slow  # a few dozen tool processes

TOOLS = ("maptr-replay", "maptr-score-bag", "maptr-draw-bag")


def run_tool(name, *args, timeout=120):
    argv = [str(resolve_executable("maptr_ros", name)), *map(str, args)]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def assert_refused(run, tool, *words):
    """Exit 1 and exactly one line on stderr, ``<tool>: ...`` holding every word."""
    assert run.returncode == 1, (run.returncode, run.stdout[-2000:], run.stderr[-2000:])
    assert "Traceback" not in run.stderr, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith(f"{tool}: "), lines[0]
    for w in words:
        assert str(w) in lines[0], (w, lines[0])


def _bad_bag(root, kind):
    """(path, words the message must hold) of one kind of bad bag."""
    path = root / kind
    if kind == "missing":
        return path, ["no such bag"]
    if kind == "zero_byte_file":
        path = root / "zero.mcap"
        path.write_bytes(b"")
        return path, ["empty file"]
    path.mkdir()
    if kind == "empty_folder":
        return path, ["neither metadata.yaml nor .mcap"]
    if kind == "no_metadata":
        (path / "notes.txt").write_text("not a bag\n")
        return path, ["neither metadata.yaml nor .mcap"]
    meta = path / "metadata.yaml"
    if kind == "garbage_metadata":
        meta.write_bytes(bytes(range(256)) * 4)
    elif kind == "metadata_not_a_mapping":
        meta.write_text("rosbag2_bagfile_information: 5\n")
    elif kind == "metadata_without_files":
        meta.write_text(
            "rosbag2_bagfile_information:\n  storage_identifier: mcap\n  relative_file_paths: []\n"
        )
    return meta, ["metadata"]


BAD = (
    "missing",
    "zero_byte_file",
    "empty_folder",
    "no_metadata",
    "garbage_metadata",
    "metadata_not_a_mapping",
    "metadata_without_files",
)


@pytest.mark.parametrize("tool", TOOLS)
@pytest.mark.parametrize("kind", BAD)
def test_bad_bag_is_one_line_and_exit_1(tmp_path, tool, kind):
    named, words = _bad_bag(tmp_path, kind)
    bag = named.parent if named.name == "metadata.yaml" else named
    extra = ["--out", tmp_path / "out"] if tool == "maptr-replay" else []
    run = run_tool(tool, bag, *extra)
    assert_refused(run, tool, named, *words)
    assert not (tmp_path / "out").exists()  # nothing that looks like a recording


def test_offline_replay_of_a_missing_bag(tmp_path):
    run = run_tool("maptr-replay", tmp_path / "nope", "--offline", "--out", tmp_path / "out")
    assert_refused(run, "maptr-replay", tmp_path / "nope", "no such bag")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    path = tmp_path_factory.mktemp("demo") / "bag"
    write_demo_bag(path, frames=4, image_scale=0.1, kind="crossing", progress=False)
    return path


def _recording(src, dst, custom=None, outputs=True):
    """A recording whose /map/elements are the ground truth of ``src``."""
    with BagWriter(dst, custom) as w:
        for m in BagReader(src).messages([T.GT]):
            w.write_raw(T.GT, m.msgtype, m.log_time, m.data)
            if outputs:
                w.write_raw(T.ELEMENTS, ELEMENT_ARRAY, m.log_time, m.data)
    return dst


def test_score_refuses_a_recording_without_outputs(demo, tmp_path):
    """Ground truth but no /map/elements: no mAP 0 with exit 0, a refusal."""
    for bag in (demo, _recording(demo, tmp_path / "silent", outputs=False)):
        run = run_tool("maptr-score-bag", bag)
        assert_refused(run, "maptr-score-bag", bag, T.ELEMENTS, "nothing to score")
        assert "mAP" not in run.stdout


def test_score_refuses_a_failed_replay(demo, tmp_path):
    bag = _recording(demo, tmp_path / "failed", {STATUS_KEY: "failed: the node published no output"})
    assert_refused(run_tool("maptr-score-bag", bag), "maptr-score-bag", bag, "failed")


def test_score_lists_a_damaged_input_bag(demo, tmp_path):
    problem = "input/bag_0.mcap: truncated or corrupt (...); kept the 40 messages before the damage"
    bag = _recording(
        demo, tmp_path / "rec", {STATUS_KEY: "complete", INPUT_PROBLEMS_KEY: json.dumps([problem])}
    )
    report = score_bag(bag)
    assert report["input_problems"] == [problem]
    assert f"WARNING: damaged input bag: {problem}" in format_report(report)
    run = run_tool("maptr-score-bag", bag, "--json", tmp_path / "r.json")
    assert run.returncode == 0, run.stderr
    assert "damaged input bag" in run.stdout and "mAP" in run.stdout
    assert json.loads((tmp_path / "r.json").read_text())["input_problems"] == [problem]


def test_score_json_to_an_unwritable_place(demo, tmp_path):
    bag = _recording(demo, tmp_path / "rec")
    target = tmp_path / "no" / "such" / "dir" / "r.json"
    assert_refused(run_tool("maptr-score-bag", bag, "--json", target), "maptr-score-bag", target)


def test_make_demo_bag_refuses_an_existing_folder(demo):
    assert_refused(
        run_tool("maptr-make-demo-bag", demo, "--frames", "1"), "maptr-make-demo-bag", demo, "exists"
    )


def test_demo_help_and_usage_errors():
    run = run_tool("maptr-demo", "--help")
    assert run.returncode == 0 and "--offline" in run.stdout
    run = run_tool("maptr-demo", "--frames", "many")
    assert run.returncode == 2 and "Traceback" not in run.stderr
