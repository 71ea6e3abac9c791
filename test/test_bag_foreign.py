"""Bags of other nuScenes converters (Foxglove protobuf MCAP, ROS 1 .bag, ros1msg MCAP) through the
offline replay, the live replay into map_node (real DDS) and the scoring against nuScenes ground
truth built from the dataroot: the same outputs as our own bag of the same frames."""

import subprocess
from pathlib import Path

import numpy as np
import pytest
from foreign_bags import (
    raw_copy,
    write_foxglove_mcap,
    write_ros1_mcap,
    write_rosbag1,
    write_schemaless_protobuf_mcap,
)
from nuscenes_fixture import make_nuscenes_fixture

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.inputs import load_transforms
from maptr_ros.bag.io import BagError, BagReader
from maptr_ros.bag.nuscenes_gt import nuscenes_gt_source
from maptr_ros.bag.offline import replay_offline
from maptr_ros.bag.remap import Adapter
from maptr_ros.bag.replay_options import ReplayOptions
from maptr_ros.bag.score import read_recording, score_bag
from maptr_ros.testing.replay_checks import (
    PER_FRAME_PARAMS,
    recorded_elements,
    replay_summary,
    run_live_replay,
    tool,
)
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, MAP_FRAME, ROS_CAMERA_NAMES

pytestmark = pytest.mark.slow

SCENE = "scene-0061"
WRITERS = {
    "foxglove": lambda src, d: write_foxglove_mcap(src, d / "foxglove.mcap"),
    "foxglove_raw": lambda src, d: write_foxglove_mcap(src, d / "foxglove_raw.mcap", raw=True),
    "protobuf_no_schema": lambda src, d: write_schemaless_protobuf_mcap(src, d / "no_schema.mcap"),
    "rosbag1": lambda src, d: write_rosbag1(src, d / "nuscenes.bag"),
    "ros1_mcap": lambda src, d: write_ros1_mcap(src, d / "ros1.mcap"),
}
RAW = {"foxglove_raw"}
RAW_PARAMS = ["compressed:=false"]
NUSCENES_PARAMS = ["fixed_frame:=map"]
"""nuScenes bags carry ``map -> base_link``: ego motion between the cameras is compensated through it."""


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """The nuScenes fixture, scene-0061 converted into our bag, and its raw-image copy."""
    from maptr_ros.bag.nuscenes_to_bag import convert

    root = tmp_path_factory.mktemp("foreign")
    info = make_nuscenes_fixture(root / "data")
    convert(info["dataroot"], info["version"], [SCENE], root / "ours", progress=False)
    ours = root / "ours" / SCENE
    raw_copy(ours, root / "ours_raw")
    return info, root, ours, root / "ours_raw"


@pytest.fixture(scope="module")
def flavours(dataset):
    _, root, ours, _ = dataset
    return {name: write(ours, root) for name, write in WRITERS.items()}


def _offline(bag, out, model_file, *extra):
    params = PER_FRAME_PARAMS + NUSCENES_PARAMS + list(extra)
    opt = ReplayOptions(model_file=str(model_file), node_params=params, progress=False)
    return replay_offline(bag, out, opt)


@pytest.fixture(scope="module")
def reference(dataset, model_file, tmp_path_factory):
    """Offline recordings of our own bag (JPEG and raw images): {"jpeg"|"raw": recording}."""
    _, _, ours, ours_raw = dataset
    out = tmp_path_factory.mktemp("reference")
    _offline(ours, out / "jpeg", model_file)
    _offline(ours_raw, out / "raw", model_file, *RAW_PARAMS)
    return {"jpeg": out / "jpeg", "raw": out / "raw"}


def _assert_same(got: dict, ref: dict):
    assert got and sorted(got) == sorted(ref)
    for stamp, (frame, elements) in got.items():
        assert frame == ref[stamp][0]
        assert [(e.class_id, round(e.score, 5)) for e in elements] == [
            (e.class_id, round(e.score, 5)) for e in ref[stamp][1]
        ]
        for a, b in zip(elements, ref[stamp][1]):
            np.testing.assert_allclose(a.points, b.points, atol=1e-4)


def test_foreign_messages_read_as_ours(dataset, flavours):
    """Images (original bytes), camera_info and transforms of each flavour read as the ROS 2
    messages of our bag."""
    _, _, ours, _ = dataset
    ref = BagReader(ours)
    jpeg = {
        M.stamp_ns(m.decode().header): bytes(m.decode().data)
        for m in ref.messages([T.image_topic("cam_front")])
    }
    k = M.intrinsics_of(next(ref.messages([T.info_topic("cam_front")])).decode())
    ref_tf = load_transforms(ref)
    for name, path in flavours.items():
        reader = BagReader(path, strict=True)
        assert not reader.skipped and not reader.problems
        images = [t for t, m in reader.topics.items() if m in (M.COMPRESSED_IMAGE, M.IMAGE)]
        assert len(images) == len(ROS_CAMERA_NAMES), (name, reader.topics)
        front = next(t for t in images if t.lower().startswith("/cam_front/"))
        msgs = [m.decode() for m in reader.messages([front])]
        assert {M.stamp_ns(m.header) for m in msgs} == set(jpeg)
        if name not in RAW:
            assert all(bytes(m.data) == jpeg[M.stamp_ns(m.header)] for m in msgs)
        info = next(
            t for t, m in reader.topics.items() if m == M.CAMERA_INFO and t.lower().startswith("/cam_front/")
        )
        np.testing.assert_allclose(M.intrinsics_of(next(reader.messages([info])).decode()), k)
        assert reader.topics[T.TF] == M.TF_MESSAGE and T.TF_STATIC not in reader.topics
        # after the layout's adaptation: the same ego poses at every image and the same mounts
        tf = load_transforms(reader, Adapter.for_bag(reader, params=T.node_params()))
        for stamp in jpeg:
            np.testing.assert_allclose(
                tf.lookup(MAP_FRAME, BASE_FRAME, stamp),
                ref_tf.lookup(MAP_FRAME, BASE_FRAME, stamp),
                atol=1e-9,
            )
            for cam in (*ROS_CAMERA_NAMES, LIDAR_FRAME):
                np.testing.assert_allclose(
                    tf.lookup(BASE_FRAME, cam, stamp), ref_tf.lookup(BASE_FRAME, cam, stamp), atol=1e-9
                )


@pytest.mark.parametrize("flavour", sorted(WRITERS))
def test_offline_replay_equals_our_bag(flavour, flavours, reference, model_file, tmp_path):
    """Without flags: the layout is found (camera names, /tf only) and the outputs equal ours."""
    extra = RAW_PARAMS if flavour in RAW else []
    summary = _offline(flavours[flavour], tmp_path / "rec", model_file, *extra)
    assert summary["outputs"] == summary["sets_complete"] == 3 and not summary["rig_stands_in"]
    _assert_same(
        recorded_elements(tmp_path / "rec"), recorded_elements(reference["raw" if flavour in RAW else "jpeg"])
    )


@pytest.mark.ros
@pytest.mark.parametrize("flavour", ["foxglove", "foxglove_raw", "rosbag1", "ros1_mcap"])
def test_live_replay_through_the_node_equals_our_bag(
    flavour, dataset, flavours, reference, model_file, tmp_path, ros_env
):
    """Played into map_node over DDS as ROS 2 CompressedImage / Image, CameraInfo and TFMessage
    (constant mounts on /tf_static): every set is answered with our bag's outputs."""
    params = NUSCENES_PARAMS + (RAW_PARAMS if flavour in RAW else [])
    extra = [x for p in params for x in ("--node-param", p)]
    out = tmp_path / "rec"
    run = run_live_replay(flavours[flavour], out, model_file, ros_env, "--drain", "2", *extra)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = replay_summary(run)
    assert summary["anchor_sets_published"] == 3 and summary["node_exit_code"] == 0
    _assert_same(recorded_elements(out), recorded_elements(reference["raw" if flavour in RAW else "jpeg"]))
    static = [m.decode() for m in BagReader(out).messages([T.TF_STATIC])]
    assert static and {ts.child_frame_id for ts in static[0].transforms} >= set(ROS_CAMERA_NAMES)
    source = nuscenes_gt_source(dataset[0]["dataroot"], dataset[0]["version"])
    timing = score_bag(out, gt_source=source)["timing"]
    assert timing["unaccounted_sets"] == 0 and timing["outputs_not_matching"] == 0


def test_score_against_nuscenes_ground_truth(dataset, flavours, reference, model_file, tmp_path):
    """A Foxglove recording (no /map/gt) scored against the GT built from the dataroot scores like
    our bag's recording against the /map/gt the converter wrote; the tool prints it."""
    info = dataset[0]
    rec = tmp_path / "rec"
    _offline(flavours["foxglove"], rec, model_file)
    assert T.GT not in BagReader(rec).topics
    source = nuscenes_gt_source(info["dataroot"], info["version"])
    got = score_bag(rec, gt_source=source)["accuracy"]
    ref = score_bag(reference["jpeg"])["accuracy"]
    # the same ground truth as the converter's /map/gt of those frames
    built = source(read_recording(rec))[0]
    written = read_recording(reference["jpeg"]).gt
    assert sorted(built) == sorted(written)
    for stamp, elements in built.items():
        assert [(e.class_id, e.instance_id) for e in elements] == [
            (e.class_id, e.instance_id) for e in written[stamp]
        ]
        for a, b in zip(elements, written[stamp]):
            np.testing.assert_allclose(a.points, b.points, atol=1e-9)
    assert got["frames"] == ref["frames"] == 3 and got["frames_with_output"] == 3
    assert got["all_frames"]["num_gts"] == ref["all_frames"]["num_gts"]
    assert sum(ref["all_frames"]["num_gts"].values()) > 0
    assert got["all_frames"]["mAP"] == pytest.approx(ref["all_frames"]["mAP"], abs=1e-9)
    run = subprocess.run(
        [tool("maptr-score-bag"), str(rec), "--nuscenes", info["dataroot"], "--version", info["version"]],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    assert "3 ground-truth frames, 3 with an output" in run.stdout


def test_recording_of_other_stamps_is_refused(dataset, model_file, tmp_path):
    """A recording whose stamps are no key frame of the tables: one line, exit 1."""
    from maptr_ros.bag.demo_bag import write_demo_bag

    info = dataset[0]
    write_demo_bag(tmp_path / "demo", frames=2, image_scale=0.1, progress=False)
    _offline(tmp_path / "demo", tmp_path / "rec", model_file)
    with pytest.raises(ValueError, match="no output stamp of the recording is a camera key frame"):
        score_bag(tmp_path / "rec", gt_source=nuscenes_gt_source(info["dataroot"], info["version"]))
    run = subprocess.run(
        [
            tool("maptr-score-bag"),
            str(tmp_path / "rec"),
            "--nuscenes",
            info["dataroot"],
            "--version",
            info["version"],
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.strip().splitlines()[-1].startswith("maptr-score-bag: ")
    assert info["dataroot"] in run.stderr and "key frame" in run.stderr


def test_bad_files_are_one_line_naming_what_is_missing(dataset, model_file, tmp_path):
    """An unknown schema on a camera, a camera without calibration, a file without transforms, a
    truncated ROS 1 bag: one error naming the file and what is missing, never a traceback."""
    _, _, ours, _ = dataset
    unknown = write_schemaless_protobuf_mcap(
        ours, tmp_path / "unknown.mcap", {"/cam_back/image_rect_compressed": "acme.Image"}
    )
    no_info = write_foxglove_mcap(ours, tmp_path / "no_info.mcap", drop_topics={"/cam_back/camera_info"})
    no_tf = write_foxglove_mcap(ours, tmp_path / "no_tf.mcap", drop_topics={T.TF})
    cases = {
        unknown: ["/cam_back/image_raw/compressed", "acme.Image"],
        no_info: ["['cam_back'] without calibration", "/cam_back/camera_info"],
        no_tf: ["no transforms"],
    }
    for path, words in cases.items():
        with pytest.raises(ValueError) as err:
            _offline(path, tmp_path / f"{path.stem}_rec", model_file)
        text = str(err.value)
        assert str(path) in text and "\n" not in text and all(w in text for w in words), text
    bag = write_rosbag1(ours, tmp_path / "whole.bag")
    cut = tmp_path / "cut.bag"
    cut.write_bytes(bag.read_bytes()[:4096])
    with pytest.raises(BagError, match=f"{cut}: unreadable ROS 1 bag"):
        BagReader(cut)
    # through the tool: exit 1, the last stderr line is the error, no traceback
    run = subprocess.run(
        [tool("maptr-replay"), str(no_info), "--offline", "--out", str(tmp_path / "cli"), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith("maptr-replay: ") and str(no_info) in last and "without calibration" in last


def test_clynamen_bag_without_camera_info_plays_with_the_rig(dataset, reference, model_file, tmp_path):
    """clynamen/nuscenes2bag: relative ``cam_front/raw`` topics, no camera_info, ``tf/tfMessage``:
    refused in one line without a rig; with ``rig_file`` (the fixture's rig is nuScenes') the
    outputs of our raw-image bag."""
    _, _, ours, _ = dataset
    bag = write_rosbag1(ours, tmp_path / "clynamen.bag", clynamen=True)
    assert "/cam_front/raw" in BagReader(bag).topics
    with pytest.raises(ValueError, match="without calibration"):
        _offline(bag, tmp_path / "plain", model_file, *RAW_PARAMS)
    rig = ["rig_file:=config/rig_nuscenes.yaml", "camera_info_wait_s:=0.0"]
    summary = _offline(bag, tmp_path / "rec", model_file, *RAW_PARAMS, *rig)
    assert summary["outputs"] == 3 and len(summary["rig_stands_in"]) == len(ROS_CAMERA_NAMES)
    _assert_same(recorded_elements(tmp_path / "rec"), recorded_elements(reference["raw"]))


def test_pictures_of_a_foxglove_recording(flavours, model_file, tmp_path):
    """maptr-draw-bag reads the Foxglove input the recording names: camera pictures of every frame."""
    from maptr_ros.bag.draw import draw_bag

    rec = tmp_path / "rec"
    _offline(flavours["foxglove"], rec, model_file)
    info = draw_bag(rec, tmp_path / "pictures", every=1, video=False, progress=False)
    names = sorted(Path(p).name for p in info["png"])
    assert names == [f"{kind}_{i:04d}.png" for kind in ("bev", "cameras") for i in range(3)]
