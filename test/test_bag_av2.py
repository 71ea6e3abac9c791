"""maptr-convert-av2 on the AV2-format fixture: one MCAP bag per log with 7 ring cameras,
calibration, tf and 3-D /map/gt with GT instance ids; maptr-score-bag scores such bags with the
3-D Chamfer AP and the temporal figures; the node's cameras follow a 7-camera model file; errors
in one line."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from av2_fixture import SLOPE, build_av2_log

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.inputs import load_transforms
from maptr_ros.bag.io import BagReader, BagWriter
from maptr_ros.bag.score import score_bag
from maptr_ros.bag.typestore import ELEMENT_ARRAY
from maptr_ros.data.av2 import AV2Log
from maptr_ros.tools.convert_av2 import main
from maptr_ros.vocabulary import AV2_CAM_NAMES, BASE_FRAME, CAM_NAMES, LIDAR_FRAME, MAP_FRAME


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    root = tmp_path_factory.mktemp("av2")
    build_av2_log(root / "val", "log0", frames=3)
    build_av2_log(root / "val", "log1", frames=2)
    out = root / "bags"
    assert main(["--root", str(root / "val"), "--logs", "log0", str(out)]) == 0
    return root, out


@pytest.fixture(scope="module")
def av2_model_file(tmp_path_factory):
    """A 7-camera 3-D model file (tiny_3d, seeded random weights) whose frame is the ego frame."""
    import torch

    from maptr_ros.model import build_model, get_config, save_model_file

    cfg = get_config("tiny_3d")
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "tiny_3d.pt"
    return save_model_file(path, build_model(cfg), cfg, meta={"lidar2ego": np.eye(4).tolist()}), cfg


def test_bag_has_every_stream(converted):
    root, out = converted
    log = AV2Log(root / "val" / "log0")
    reader = BagReader(out / "log0", strict=True)
    msgs = reader.read()
    assert not (out / "log1").exists()  # only the log asked for
    assert sum(m.topic == T.GT for m in msgs) == 3
    for c, cam in enumerate(AV2_CAM_NAMES):
        images = [m for m in msgs if m.topic == T.image_topic(cam)]
        infos = [m.decode() for m in msgs if m.topic == T.info_topic(cam)]
        assert len(images) == len(infos) == 3
        for i, img in enumerate(images):
            d = img.decode()
            assert bytes(d.data) == open(log.ground_truth(i)["image_paths"][c], "rb").read()
            assert M.stamp_ns(d.header) == log.frames[i][c] == img.log_time and d.header.frame_id == cam
        np.testing.assert_allclose(M.intrinsics_of(infos[0]), log.intrinsics[c])
        assert (infos[0].width, infos[0].height) == log.sizes[c]
    static = [m.decode() for m in msgs if m.topic == T.TF_STATIC]
    assert {t.child_frame_id for t in static[0].transforms} == set(AV2_CAM_NAMES) | {LIDAR_FRAME}
    tf = load_transforms(reader)
    got = tf.lookup(MAP_FRAME, BASE_FRAME, log.frames[2][0])
    np.testing.assert_allclose(got[:3, 3], [4.0, 0.0, 4.0 * SLOPE], atol=1e-9)
    np.testing.assert_allclose(
        tf.lookup(BASE_FRAME, AV2_CAM_NAMES[3], log.frames[0][0]), log.cam2ego[3], atol=1e-9
    )


def test_ground_truth_is_3d_and_stamped_like_the_front_image(converted):
    root, out = converted
    log = AV2Log(root / "val" / "log0", load_images=False)
    gts = [m.decode() for m in BagReader(out / "log0").messages([T.GT])]
    for i, gt in enumerate(gts):
        assert M.stamp_ns(gt.header) == log.frames[i][0] and gt.header.frame_id == BASE_FRAME
        expected = log.ground_truth(i)["vectors"]
        got = M.elements_of(gt)
        assert [e.class_id for e in got] == [v["cls"] for v in expected]
        for e, v in zip(got, expected):
            np.testing.assert_allclose(e.points, v["pts"], atol=1e-5)  # heights kept, no ground drop
            assert np.ptp(e.points[:, 2]) > 0.1


def test_unknown_log_and_broken_map_are_one_line(converted, tmp_path, capsys):
    root, _ = converted
    assert main(["--root", str(root / "val"), "--logs", "nope", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown log(s) ['nope']" in err[0] and err[0].startswith("maptr-convert-av2:")
    log = build_av2_log(tmp_path / "bad", "logx", frames=1)
    (log / "city_SE3_egovehicle.feather").unlink()
    assert main(["--root", str(log), str(tmp_path / "o2")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "city_SE3_egovehicle.feather: missing" in err[0]


def test_a_7_camera_3d_model_file_runs_on_the_bag(converted, av2_model_file):
    """The node's pipeline with a 7-camera 3-D model file on one frame set read back from the
    bag (JPEGs, camera_info and tf_static as the node receives them): 3-D elements come out."""
    import cv2

    from maptr_ros.pipeline import MapPipeline

    _, out = converted
    model_file, cfg = av2_model_file
    reader = BagReader(out / "log0")
    msgs = reader.read()
    tf = load_transforms(reader)
    t0 = min(m.log_time for m in msgs)
    images, ks = [], []
    for cam in AV2_CAM_NAMES:
        img = next(m.decode() for m in msgs if m.topic == T.image_topic(cam))
        images.append(cv2.imdecode(np.frombuffer(bytes(img.data), np.uint8), cv2.IMREAD_COLOR))
        ks.append(M.intrinsics_of(next(m.decode() for m in msgs if m.topic == T.info_topic(cam))))
    calib = {
        "intrinsics": np.stack(ks),
        "cam2ego": np.stack([tf.lookup(BASE_FRAME, c, t0) for c in AV2_CAM_NAMES]),
        "lidar2ego": tf.lookup(BASE_FRAME, LIDAR_FRAME, t0),
    }
    result = MapPipeline(model_file, score_threshold=0.0).run(images, calib)
    assert len(result.elements) == cfg.max_num
    assert all(e.points.shape == (cfg.num_pts, 3) for e in result.elements)


def test_ground_truth_instance_ids_follow_the_map_elements(converted):
    _, out = converted
    gts = [m.decode() for m in BagReader(out / "log0").messages([T.GT])]
    assert all(gt.model_name == T.GT_3D_MODEL_NAME for gt in gts)
    frames = [[(e.class_id, e.instance_id) for e in M.elements_of(gt)] for gt in gts]
    assert len(frames) == 3 and all(f == frames[0] for f in frames)  # the same elements in every frame
    ids = [i for _, i in frames[0]]
    assert len(ids) == 4 and len(set(ids)) == 4 and min(ids) >= 1  # divider, crossing, two road edges


def _recording(src, dst, dz=0.0):
    """A recording of a perfect node: /map/gt (and tf) of ``src``, and as /map/elements the same
    elements (score 0.9, track id = GT id) raised by ``dz`` metres."""
    with BagWriter(dst) as w:
        for m in BagReader(src).messages([T.GT, T.TF, T.TF_STATIC]):
            w.write_raw(m.topic, m.msgtype, m.log_time, m.data)
            if m.topic == T.GT:
                gt = m.decode()
                els = [
                    dataclasses.replace(e, points=e.points + [0.0, 0.0, dz], score=0.9)
                    for e in M.elements_of(gt)
                ]
                msg = M.element_array(
                    M.stamp_ns(gt.header), gt.header.frame_id, els, list(gt.class_names)[:3], "perfect"
                )
                w.write(T.ELEMENTS, ELEMENT_ARRAY, m.log_time, msg)


def test_score_bag_uses_the_3d_chamfer_ap_and_the_gt_ids(converted, tmp_path):
    _, out = converted
    _recording(out / "log0", tmp_path / "perfect")
    report = score_bag(tmp_path / "perfect")
    acc, tem = report["accuracy"], report["temporal"]
    assert acc["code_size"] == 3 and acc["frames"] == acc["frames_with_output"] == 3
    assert acc["all_frames"]["mAP"] == pytest.approx(1.0)
    assert tem["identity"]["gt_instances"] == 4 and tem["identity"]["matches"] == 12
    assert tem["identity"]["id_switches"] == tem["identity"]["fragmentations"] == 0
    assert tem["consistency_mAP"]["mAP"] == pytest.approx(1.0)
    assert tem["jitter"]["mean_jitter_m"] == pytest.approx(0.0, abs=1e-3) and tem["jitter"]["ego_motion"]
    # 2 m too high: a planar score would not see it, the 3-D one does
    _recording(out / "log0", tmp_path / "high", dz=2.0)
    assert score_bag(tmp_path / "high")["accuracy"]["all_frames"]["mAP"] == 0.0


def test_node_cameras_follow_a_7_camera_model_file(av2_model_file, tmp_path):
    from maptr_ros.ros.model_cameras import follow_model_cameras, with_model_cameras
    from maptr_ros.ros.node_params import NodeParams

    p = NodeParams()
    q = follow_model_cameras(p, AV2_CAM_NAMES)
    assert q.cameras == list(AV2_CAM_NAMES) and q.anchor_camera == AV2_CAM_NAMES[0]
    assert follow_model_cameras(p, CAM_NAMES) is p  # a nuScenes model: the defaults are its cameras
    explicit = p.with_values({"cameras": ["a", "b"], "anchor_camera": "b"})
    assert follow_model_cameras(explicit, AV2_CAM_NAMES) is explicit  # set explicitly: kept
    model_file = str(av2_model_file[0])
    assert with_model_cameras(dataclasses.replace(p, model_file=model_file)).cameras == list(AV2_CAM_NAMES)
    missing = dataclasses.replace(p, model_file=str(tmp_path / "missing.pt"))
    assert with_model_cameras(missing) is missing  # the pipeline reports the file
