"""maptr-convert-nuscenes on the generated nuScenes-format fixture."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from nuscenes_fixture import make_nuscenes_fixture

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.inputs import load_transforms
from maptr_ros.bag.io import BagReader
from maptr_ros.geometry import transform_points
from maptr_ros.ros_process import resolve_executable
from maptr_ros.vocabulary import BASE_FRAME, LIDAR_FRAME, MAP_FRAME, ROS_CAMERA_NAMES

pytestmark = pytest.mark.slow


def _convert(*args, timeout=300):
    """The installed ``maptr-convert-nuscenes`` (ament index, like ``ros2 run``)."""
    argv = [str(resolve_executable("maptr_ros", "maptr-convert-nuscenes")), *map(str, args)]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    root = tmp_path_factory.mktemp("nuscenes")
    info = make_nuscenes_fixture(root / "data")
    out = root / "bags"
    run = _convert(
        *[
            "--dataroot",
            info["dataroot"],
            "--version",
            info["version"],
            "--scenes",
            "scene-0061",
            "scene-0103",
            str(out),
        ]
    )
    assert run.returncode == 0, run.stderr
    return info, out


def test_one_bag_per_scene_with_every_stream(converted):
    info, out = converted
    from nuscenes.nuscenes import NuScenes

    nusc = NuScenes(version=info["version"], dataroot=info["dataroot"], verbose=False)
    for scene in ("scene-0061", "scene-0103"):
        bag = out / scene
        assert (bag / "metadata.yaml").is_file()
        reader = BagReader(bag, strict=True)
        n = len(info["sample_tokens"][scene])
        msgs = reader.read()
        assert sum(m.topic == T.GT for m in msgs) == n
        for cam in ROS_CAMERA_NAMES:
            images = [m for m in msgs if m.topic == T.image_topic(cam)]
            infos = [m.decode() for m in msgs if m.topic == T.info_topic(cam)]
            assert len(images) == len(infos) == n
            for tok, img in zip(info["sample_tokens"][scene], images):
                sd = nusc.get("sample_data", nusc.get("sample", tok)["data"][cam.upper()])
                decoded = img.decode()
                # original JPEG bytes, stamped with the sample_data's own timestamp
                assert bytes(decoded.data) == (Path(info["dataroot"]) / sd["filename"]).read_bytes()
                assert M.stamp_ns(decoded.header) == sd["timestamp"] * 1000 == img.log_time
                assert decoded.header.frame_id == cam
                cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
                k = M.intrinsics_of(infos[0])
                np.testing.assert_allclose(k, np.asarray(cs["camera_intrinsic"]))
                assert (infos[0].width, infos[0].height) == tuple(info["image_size"])
        # every camera / lidar sample_data has its own ego pose on /tf, base_link -> sensors static
        tf = load_transforms(reader)
        for tok in info["sample_tokens"][scene]:
            for ch in list(info["cam_names"]) + ["LIDAR_TOP"]:
                sd = nusc.get("sample_data", nusc.get("sample", tok)["data"][ch])
                pose = nusc.get("ego_pose", sd["ego_pose_token"])
                got = tf.lookup(MAP_FRAME, BASE_FRAME, sd["timestamp"] * 1000)
                np.testing.assert_allclose(got[:3, 3], pose["translation"], atol=1e-9)
        static = [m.decode() for m in msgs if m.topic == T.TF_STATIC]
        assert len(static) == 1
        assert {t.child_frame_id for t in static[0].transforms} == set(ROS_CAMERA_NAMES) | {LIDAR_FRAME}


def test_ground_truth_at_key_frames(converted):
    """/map/gt is stamped like the key frame's CAM_FRONT image and, moved back through the bag's
    own transforms into the LiDAR frame at the LiDAR's time, equals the extractor's vectors."""
    from maptr_ros.data.nuscenes import NuScenesSamples

    info, out = converted
    samples = NuScenesSamples(info["dataroot"], info["version"], scenes=["scene-0061"], load_images=False)
    reader = BagReader(out / "scene-0061")
    tf = load_transforms(reader)
    gts = [m.decode() for m in reader.messages([T.GT])]
    assert len(gts) == len(samples)
    for tok, gt in zip(samples.tokens, gts):
        calib = samples.calibration(tok)
        expected = samples.vectors(tok)
        assert M.stamp_ns(gt.header) == calib["cam_timestamps"][0] * 1000  # CAM_FRONT
        assert gt.header.frame_id == BASE_FRAME
        lidar_sd = samples.nusc.get("sample_data", samples.nusc.get("sample", tok)["data"]["LIDAR_TOP"])
        t_lidar = lidar_sd["timestamp"] * 1000
        lidar_from_base = np.linalg.inv(tf.lookup(MAP_FRAME, LIDAR_FRAME, t_lidar)) @ tf.lookup(
            MAP_FRAME, BASE_FRAME, M.stamp_ns(gt.header)
        )
        got = M.elements_of(gt)
        assert [e.class_id for e in got] == [v["cls"] for v in expected]
        for e, v in zip(got, expected):
            assert e.score == 1.0
            np.testing.assert_allclose(
                transform_points(lidar_from_base, e.points)[:, :2], v["pts"], atol=1e-6
            )
    # sample 0 is the hand-computed one of the fixture
    assert len(gts[0].elements) == len(info["expected_sample0"])


def test_unknown_scene_is_a_clear_error(converted, tmp_path):
    info, _ = converted
    run = _convert(
        "--dataroot", info["dataroot"], "--version", info["version"], "--scenes", "scene-9999", tmp_path / "x"
    )
    assert run.returncode == 1 and "Traceback" not in run.stderr
    assert run.stderr.startswith("maptr-convert-nuscenes: ") and "scene-9999" in run.stderr
    with pytest.raises(ValueError, match="scene-9999"):
        from maptr_ros.bag.nuscenes_to_bag import convert

        convert(info["dataroot"], info["version"], ["scene-9999"], tmp_path / "y", progress=False)


@pytest.mark.parametrize("damage", ["truncated", "empty"])
def test_broken_table_names_the_file(converted, tmp_path, damage):
    """A truncated or empty table (JSON) is one line naming that file, exit 1, no traceback."""
    info, _ = converted
    root = tmp_path / "data"
    shutil.copytree(Path(info["dataroot"]) / info["version"], root / info["version"])
    table = root / info["version"] / "sample_data.json"
    text = table.read_text()
    table.write_text(text[: len(text) // 2] if damage == "truncated" else "")
    run = _convert(
        "--dataroot", root, "--version", info["version"], "--scenes", "scene-0061", tmp_path / "out"
    )
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert str(table) in run.stderr
    assert ("empty" if damage == "empty" else "truncated") in run.stderr
    assert not (tmp_path / "out").exists()
