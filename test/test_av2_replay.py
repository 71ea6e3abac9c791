"""An AV2 log through the whole chain: ``maptr-convert-av2`` -> a 7-camera bag -> ``maptr-replay``
live over real DDS into ``map_node`` (started as ``ros2 run`` starts it) with a 7-camera 3-D
model file -> ``maptr-score-bag`` (3-D Chamfer AP, temporal figures on the GT instance ids).
The node's ``cameras`` are left at their default: they follow the model file. A few frames of
the fixture log, random weights, thresholds 0."""

import json
import subprocess

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from av2_fixture import build_av2_log

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.io import BagReader
from maptr_ros.bag.offline import replay_offline
from maptr_ros.bag.replay_options import ReplayOptions
from maptr_ros.testing.replay_checks import (
    PER_FRAME_PARAMS,
    recorded_elements,
    replay_summary,
    run_live_replay,
    tool,
)
from maptr_ros.vocabulary import AV2_CAM_NAMES, BASE_FRAME

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 4


@pytest.fixture(scope="module")
def av2_bag(tmp_path_factory):
    root = tmp_path_factory.mktemp("av2")
    build_av2_log(root / "val", "log0", frames=FRAMES)
    run = subprocess.run(
        [tool("maptr-convert-av2"), "--root", str(root / "val"), str(root / "bags")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return root / "bags" / "log0"


@pytest.fixture(scope="module")
def av2_model(tmp_path_factory):
    """tiny_3d (7 ring cameras, 3-D points) with seeded random weights; its frame is the ego
    frame (meta lidar2ego = identity, as for the AV2 models)."""
    import torch

    from maptr_ros.model import build_model, get_config, save_model_file

    cfg = get_config("tiny_3d")
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "tiny_3d.pt"
    save_model_file(path, build_model(cfg).eval(), cfg, meta={"lidar2ego": np.eye(4).tolist()})
    return path


def test_7_camera_bag_live_through_the_node_and_scored_in_3d(av2_bag, av2_model, tmp_path, ros_env):
    ref = tmp_path / "offline"
    summary = replay_offline(
        av2_bag, ref, ReplayOptions(model_file=str(av2_model), node_params=PER_FRAME_PARAMS, progress=False)
    )
    assert summary["sets_complete"] == summary["outputs"] == FRAMES and not summary["faults"]
    offline = recorded_elements(ref)

    rec = tmp_path / "rec"
    # the 20 Hz sets 1 s apart: a loaded CPU keeps up
    run = run_live_replay(av2_bag, rec, av2_model, ros_env, "--drain", "2", rate="0.05", timeout=240)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "WARNING" not in run.stderr, run.stderr  # every camera of the node is in the bag
    live = replay_summary(run)
    assert live["anchor_sets_published"] == FRAMES and live["node_exit_code"] == 0
    assert live["images_published"] == 7 * FRAMES and live["outputs"] >= 1
    custom = BagReader(rec).custom_data
    assert json.loads(custom["maptr.cameras"]) == list(AV2_CAM_NAMES)  # followed the model file
    assert custom["maptr.anchor_camera"] == AV2_CAM_NAMES[0]
    node_log = (rec / "node.log").read_text()
    assert "listening to 7 cameras" in node_log and "ring_front_center" in node_log

    outputs = recorded_elements(rec)
    gt_stamps = [M.stamp_ns(m.decode().header) for m in BagReader(av2_bag).messages([T.GT])]
    assert outputs and set(outputs) <= set(gt_stamps) and sorted(offline) == gt_stamps
    for stamp, (frame, elements) in outputs.items():
        assert frame == BASE_FRAME and elements
        assert all(e.points.shape == (20, 3) for e in elements)
        assert max(np.ptp(e.points[:, 2]) for e in elements) > 0.01  # heights, not the ground plane
        ref_frame, ref_elements = offline[stamp]  # the node computes what the offline pipeline does
        assert [(e.class_id, round(e.score, 5)) for e in elements] == [
            (e.class_id, round(e.score, 5)) for e in ref_elements
        ]
        for a, b in zip(elements, ref_elements):
            np.testing.assert_allclose(a.points, b.points, atol=1e-4)

    report_path = tmp_path / "score.json"
    scored = subprocess.run(
        [tool("maptr-score-bag"), str(rec), "--json", str(report_path)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert scored.returncode == 0, scored.stdout[-3000:] + scored.stderr[-3000:]
    assert "3-D Chamfer AP over all ground-truth frames" in scored.stdout
    report = json.loads(report_path.read_text())
    acc, tem, tim = report["accuracy"], report["temporal"], report["timing"]
    assert acc["code_size"] == 3 and acc["frames"] == FRAMES
    assert acc["frames_with_output"] == len(outputs) and 0.0 <= acc["all_frames"]["mAP"] <= 1.0
    assert tem["identity"]["gt_instances"] == 4  # divider, crossing, two road edges: ids across frames
    assert tim["live"] and tim["anchor_sets_sent"] == FRAMES and tim["unaccounted_sets"] == 0
    assert tim["outputs_not_matching"] == 0 and tim["latency_ms"]["count"] == len(outputs)
