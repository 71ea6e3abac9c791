"""Replays through real DDS into map_node (started via the ament index), offline replays, scoring
and pictures of the recordings. A random-weight tiny model keeps inference cheap; thresholds 0
make it publish elements."""

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.demo_bag import write_demo_bag
from maptr_ros.bag.io import BagReader, BagWriter
from maptr_ros.bag.offline import replay_offline
from maptr_ros.bag.replay_options import ReplayOptions
from maptr_ros.bag.score import score_bag
from maptr_ros.geometry import transform_from_quat_xyzw
from maptr_ros.testing.replay_checks import (
    LIVE_PARAMS,
    PER_FRAME_PARAMS,
    recorded_elements,
    replay_summary,
    run_live_replay,
    tool,
)
from maptr_ros.vocabulary import BASE_FRAME, ROS_CAMERA_NAMES

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 12
SCALE = 0.1


@pytest.fixture(scope="module")
def demo_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "demo"
    write_demo_bag(path, frames=FRAMES, image_scale=SCALE, kind="crossing", progress=False)
    return path


@pytest.fixture(scope="module")
def offline(demo_bag, model_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("offline") / "rec"
    opt = ReplayOptions(model_file=str(model_file), node_params=PER_FRAME_PARAMS, progress=False)
    return out, replay_offline(demo_bag, out, opt)


def _same_elements(a, b):
    assert a[0] == b[0]
    assert [(e.class_id, round(e.score, 5)) for e in a[1]] == [(e.class_id, round(e.score, 5)) for e in b[1]]
    for ea, eb in zip(a[1], b[1]):
        np.testing.assert_allclose(ea.points, eb.points, atol=1e-4)


def test_offline_replay_processes_every_frame_deterministically(demo_bag, model_file, offline, tmp_path):
    out, summary = offline
    assert summary["sets_complete"] == summary["outputs"] == FRAMES
    assert summary["sets_incomplete"] == 0 and not summary["faults"]
    outputs = recorded_elements(out)
    gt_stamps = [M.stamp_ns(m.decode().header) for m in BagReader(demo_bag).messages([T.GT])]
    assert sorted(outputs) == gt_stamps
    assert all(frame == BASE_FRAME and len(els) > 0 for frame, els in outputs.values())
    reader = BagReader(out)
    markers = [m.decode() for m in reader.messages([T.MARKERS])]
    assert len(markers) == FRAMES and all(mk.markers[0].action == 3 for mk in markers)  # DELETEALL
    diag = [m.decode() for m in reader.messages([T.DIAGNOSTICS])]
    assert len(diag) == 1
    report = score_bag(out)
    assert report["mode"] == "offline" and report["accuracy"]["frames_with_output"] == FRAMES
    assert 0.0 <= report["accuracy"]["all_frames"]["mAP"] <= 1.0
    # a second run gives byte-identical outputs
    again = tmp_path / "again"
    replay_offline(
        demo_bag,
        again,
        ReplayOptions(model_file=str(model_file), node_params=PER_FRAME_PARAMS, progress=False),
    )
    # a second run gives the same outputs (compared decoded: CDR padding bytes are arbitrary)
    first, second = recorded_elements(out), recorded_elements(again)
    assert sorted(first) == sorted(second)
    for stamp, (frame, elements) in first.items():
        assert frame == second[stamp][0]
        assert [(e.class_id, e.score) for e in elements] == [(e.class_id, e.score) for e in second[stamp][1]]
        for a, b in zip(elements, second[stamp][1]):
            assert np.array_equal(a.points, b.points)


def test_demo_command_end_to_end_through_the_node(demo_bag, model_file, offline, tmp_path, ros_env):
    """maptr-demo: bag -> map_node (ament index) over DDS -> recording -> score -> pictures."""
    out_dir = tmp_path / "demo"
    argv = [
        tool("maptr-demo"),
        "--out-dir",
        str(out_dir),
        "--frames",
        str(FRAMES),
        "--image-scale",
        str(SCALE),
        "--rate",
        "0.5",
        "--model-file",
        str(model_file),
        "--domain-id",
        ros_env["ROS_DOMAIN_ID"],
    ] + [x for p in LIVE_PARAMS for x in ("--node-param", p)]
    run = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert str(out_dir) in run.stdout
    rec = out_dir / "recording"
    assert "map_node exited with code 0" in run.stderr
    # same synthetic drive as the module's bag
    assert [m.data for m in BagReader(out_dir / "demo_bag").messages([T.GT])] == [
        m.data for m in BagReader(demo_bag).messages([T.GT])
    ]
    report = json.loads((out_dir / "score.json").read_text())
    tim = report["timing"]
    assert tim["live"] and tim["anchor_sets_sent"] == FRAMES
    assert tim["outputs"] >= 1
    assert tim["outputs_not_matching"] == 0 and tim["duplicate_outputs"] == 0  # stamps match
    assert tim["unaccounted_sets"] == 0  # every set processed or counted as dropped
    assert tim["node"]["published"] == tim["outputs"]
    assert tim["latency_ms"]["count"] == tim["outputs"] and tim["latency_ms"]["mean"] > 0
    # the node computes what the offline pipeline computes
    live, ref = recorded_elements(rec), recorded_elements(offline[0])
    for stamp, value in live.items():
        _same_elements(value, ref[stamp])
    assert len(list(BagReader(rec).messages([T.MARKERS]))) == len(live)
    # pictures: PNGs and a video of every frame
    pics = out_dir / "pictures"
    bev = sorted(pics.glob("bev_*.png"))
    cams = sorted(pics.glob("cameras_*.png"))
    assert len(bev) >= 2 and len(cams) == len(bev)
    import cv2

    img = cv2.imread(str(cams[0]))
    assert img is not None and img.std() > 5
    video = next(pics.glob("replay.*"))
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == FRAMES


def _upper_case_copy(src, dst):
    """The bag as other nuScenes converters write it: /CAM_FRONT/image_rect_compressed,
    upper-case sensor frames, every transform on /tf at every frame (no /tf_static)."""
    static = []
    with BagWriter(dst) as w:
        for m in BagReader(src).messages():
            msg = m.decode()
            if m.topic == T.TF_STATIC:
                static = list(msg.transforms)
                continue
            if m.topic == T.TF:
                stamp = M.stamp_ns(msg.transforms[0].header)
                tfs = list(msg.transforms) + [
                    M.transform_stamped(stamp, ts.header.frame_id, ts.child_frame_id.upper(), _matrix(ts))
                    for ts in static
                ]
                w.write(T.TF, M.TF_MESSAGE, m.log_time, M.tf_message(tfs))
            elif m.msgtype in (M.COMPRESSED_IMAGE, M.CAMERA_INFO):
                cam = m.topic.strip("/").split("/")[0]
                msg.header.frame_id = cam.upper()
                topic = f"/{cam.upper()}/" + (
                    "image_rect_compressed" if m.msgtype == M.COMPRESSED_IMAGE else "camera_info"
                )
                w.write(topic, m.msgtype, m.log_time, msg)
            else:
                w.write_raw(m.topic, m.msgtype, m.log_time, m.data)


def _matrix(ts):
    t, r = ts.transform.translation, ts.transform.rotation
    return transform_from_quat_xyzw((t.x, t.y, t.z), (r.x, r.y, r.z, r.w))


def test_upper_case_tf_only_bag_via_remapping(demo_bag, model_file, offline, tmp_path, ros_env):
    upper = tmp_path / "upper"
    _upper_case_copy(demo_bag, upper)
    assert "/CAM_FRONT/image_rect_compressed" in BagReader(upper).topics
    assert T.TF_STATIC not in BagReader(upper).topics
    # the layout is found without flags (maptr_ros.bag.layout): the outputs of the bag itself
    plain = tmp_path / "plain"
    opt = ReplayOptions(model_file=str(model_file), node_params=PER_FRAME_PARAMS, progress=False)
    replay_offline(upper, plain, opt)
    auto, ref = recorded_elements(plain), recorded_elements(offline[0])
    assert sorted(auto) == sorted(ref)
    for stamp, value in auto.items():
        _same_elements(value, ref[stamp])
    out = tmp_path / "rec"
    run = run_live_replay(upper, out, model_file, ros_env, "--conventional-names", "--static-from-tf")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = replay_summary(run)
    assert summary["anchor_sets_published"] == FRAMES and summary["node_exit_code"] == 0
    live, ref = recorded_elements(out), recorded_elements(offline[0])
    assert live and set(live) <= set(ref)
    for stamp, value in live.items():
        _same_elements(value, ref[stamp])
    tim = score_bag(out)["timing"]
    assert tim["unaccounted_sets"] == 0 and tim["outputs_not_matching"] == 0
    # the recording holds the adapted transforms: static mounts on /tf_static, lower case
    static = [m.decode() for m in BagReader(out).messages([T.TF_STATIC])]
    assert static and {ts.child_frame_id for ts in static[0].transforms} >= set(ROS_CAMERA_NAMES)


def test_offline_start_stop_window(demo_bag, model_file, offline, tmp_path):
    out = tmp_path / "window"
    opt = ReplayOptions(
        model_file=str(model_file), node_params=PER_FRAME_PARAMS, progress=False, start_s=0.2, stop_s=0.5
    )
    summary = replay_offline(demo_bag, out, opt)
    gt = sorted(M.stamp_ns(m.decode().header) for m in BagReader(demo_bag).messages([T.GT]))
    inside = [s for s in gt if gt[0] + 0.2e9 <= s < gt[0] + 0.5e9]
    assert summary["outputs"] == len(inside) == 3  # frames 3, 4, 5 (12 Hz) in [0.2 s, 0.5 s)
    window = recorded_elements(out)
    assert sorted(window) == inside
    ref = recorded_elements(offline[0])
    for stamp, value in window.items():
        _same_elements(value, ref[stamp])
    with pytest.raises(ValueError, match="--stop"):
        replay_offline(demo_bag, tmp_path / "bad", ReplayOptions(start_s=1.0, stop_s=0.5))


def _live_replay(bag, out, model_file, ros_env, *extra, timeout=180):
    return run_live_replay(bag, out, model_file, ros_env, "--drain", "1", *extra, timeout=timeout)


def _damaged_copy_with_unknown_type(src, tmp_path):
    """The demo bag with a topic of a type no installed package has (``this/msg/Foo``: the old
    replay ran ``import this``), as one .mcap file cut off at 3/4 of its length."""
    from maptr_ros.bag.typestore import register_msgdef, typestore

    register_msgdef(typestore(), "this/msg/Foo", "int32 x\n")
    whole = tmp_path / "whole"
    with BagWriter(whole) as w:
        first = True
        for m in BagReader(src).messages():
            if first:
                w.write("/foo", "this/msg/Foo", m.log_time, typestore().types["this/msg/Foo"](x=1))
                first = False
            w.write_raw(m.topic, m.msgtype, m.log_time, m.data)
    data = next(whole.glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: len(data) * 3 // 4])
    return cut


def test_live_replay_of_a_damaged_bag_with_an_unknown_type(demo_bag, model_file, tmp_path, ros_env):
    """An unknown message type is skipped with a warning (never imported); the salvaged input is
    marked in the recording's metadata and listed by the score report."""
    bag = _damaged_copy_with_unknown_type(demo_bag, tmp_path)
    reader = BagReader(bag)
    assert reader.topics["/foo"] == "this/msg/Foo" and reader.problems
    out = tmp_path / "rec"
    run = _live_replay(bag, out, model_file, ros_env)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "/foo (this/msg/Foo)" in run.stderr and "not played" in run.stderr
    assert "Beautiful is better than ugly" not in run.stdout + run.stderr  # no `import this`
    summary = replay_summary(run)
    assert summary["outputs"] >= 1 and summary["input_problems"]
    custom = BagReader(out).custom_data
    assert custom["maptr.status"] == "complete"
    problems = json.loads(custom["maptr.input_problems"])
    assert len(problems) == 1 and "cut.mcap" in problems[0] and "truncated" in problems[0]
    scored = subprocess.run(
        [tool("maptr-score-bag"), str(out)], env=ros_env, capture_output=True, text=True, timeout=120
    )
    assert scored.returncode == 0, scored.stderr
    assert "WARNING: damaged input bag:" in scored.stdout and "cut.mcap" in scored.stdout


def test_live_replay_with_a_camera_missing_fails_and_says_which(demo_bag, model_file, tmp_path, ros_env):
    five = tmp_path / "five_cameras"
    with BagWriter(five) as w:
        for m in BagReader(demo_bag).messages():
            if not m.topic.startswith("/cam_back_right/"):
                w.write_raw(m.topic, m.msgtype, m.log_time, m.data)
    out = tmp_path / "rec"
    run = _live_replay(five, out, model_file, ros_env)
    assert run.returncode == 1, run.stdout[-3000:] + run.stderr[-3000:]
    assert "Traceback" not in run.stderr
    warning = [line for line in run.stderr.splitlines() if line.startswith("WARNING")]
    assert any("cam_back_right" in line for line in warning), run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("maptr-replay: ") and "no output" in last and "cam_back_right" in last
    assert BagReader(out).custom_data["maptr.status"].startswith("failed")
    scored = subprocess.run(
        [tool("maptr-score-bag"), str(out)], env=ros_env, capture_output=True, text=True, timeout=120
    )
    assert scored.returncode == 1 and "failed" in scored.stderr and "Traceback" not in scored.stderr


def test_live_replay_when_the_node_cannot_start(demo_bag, tmp_path, ros_env):
    """The node exits at start-up (a missing model file): the end of its log, then one line naming
    the log, exit 1; the recording is marked failed and not scored."""
    out = tmp_path / "rec"
    run = _live_replay(demo_bag, out, tmp_path / "no_such_model.pt", ros_env, "--wait", "60")
    assert run.returncode == 1, run.stdout[-3000:] + run.stderr[-3000:]
    assert "Traceback" not in run.stderr and "end of the node's log" in run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("maptr-replay: map_node exited with code") and str(out / "node.log") in last
    log = (out / "node.log").read_text().splitlines()
    assert any("no_such_model.pt" in line for line in log if not line.startswith("$ "))  # the reason
    assert BagReader(out).custom_data["maptr.status"].startswith("failed: map_node exited")
    scored = subprocess.run(
        [tool("maptr-score-bag"), str(out)], env=ros_env, capture_output=True, text=True, timeout=120
    )
    assert scored.returncode == 1 and "failed" in scored.stderr


def _zombie_segments(env) -> set:
    """Start a DDS participant, SIGKILL it once it is up: the shared-memory segments it leaves in
    /dev/shm (its own segments and their lock files; not its ports)."""
    import os
    import signal
    import sys
    import time

    shm = Path("/dev/shm")
    code = (
        "import rclpy, time; from std_msgs.msg import String; rclpy.init(); "
        "n = rclpy.create_node('hard_killed'); n.create_publisher(String, '/x', 10); "
        "print('ready', flush=True); time.sleep(60)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    # Its segments are the ones it maps (its domain is its own, so it maps no other participant's).
    # Killed only when they have stopped appearing: killed while it still makes one, it can leave
    # a segment without the lock file by which a cleaner tells a dead owner. Other processes on
    # the machine (a concurrent test worker) make and drop segments meanwhile: none of theirs count.
    deadline, last, since = time.monotonic() + 30, None, time.monotonic()
    while time.monotonic() < deadline:
        now = _mapped_shm_segments(proc.pid)
        if now != last or not now:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= 1.0:
            break
        time.sleep(0.1)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    own = {n for n in last or () if n.startswith("fastrtps_") and "port" not in n}
    return {f for n in own for f in (n, f"{n}_el") if (shm / f).exists()}


def _mapped_shm_segments(pid: int) -> set:
    """Names of the /dev/shm files that process ``pid`` has mapped (from /proc/PID/maps)."""
    try:
        text = Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return set()
    names = set()
    for line in text.splitlines():
        at = line.find("/dev/shm/")
        if at >= 0:
            names.add(line[at + len("/dev/shm/") :].split(" ")[0])
    return names


def test_replay_start_cleans_segments_of_hard_killed_processes(demo_bag, tmp_path, ros_env):
    zombies = _zombie_segments(ros_env)
    assert zombies and all((Path("/dev/shm") / f).exists() for f in zombies)
    # no node runs: the replay cleans, waits 1 s for a node, gives up with one line
    argv = [
        tool("maptr-replay"),
        str(demo_bag),
        "--out",
        str(tmp_path / "rec"),
        "--wait",
        "1",
        "--no-progress",
    ]
    run = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "did not come up" in run.stderr.strip().splitlines()[-1], run.stderr
    left = sorted(f for f in zombies if (Path("/dev/shm") / f).exists())
    assert not left, f"left in /dev/shm: {left}"


def test_live_replay_into_a_namespaced_node(demo_bag, model_file, offline, tmp_path, ros_env):
    """The launch-file way: the node in /perception; the replay plays and records under it (tf and
    diagnostics global) and the recording keeps the bag's names, so scoring is unchanged."""
    out = tmp_path / "rec"
    run = run_live_replay(demo_bag, out, model_file, ros_env, "--namespace", "/perception")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = replay_summary(run)
    assert summary["anchor_sets_published"] == FRAMES and summary["node_exit_code"] == 0
    reader = BagReader(out)
    assert reader.custom_data.get("maptr.namespace") == "/perception"
    assert T.DIAGNOSTICS in reader.topics  # global: recorded from /diagnostics
    live, ref = recorded_elements(out), recorded_elements(offline[0])
    assert live and set(live) <= set(ref)
    for stamp, value in live.items():
        _same_elements(value, ref[stamp])
    log = Path(re.search(r"\(log: (\S+)\)", run.stderr).group(1)).read_text()
    assert "-r __ns:=/perception" in log.splitlines()[0]  # the command line the replay ran
    assert "publishing /perception/map/elements" in log  # the node's own resolved name
