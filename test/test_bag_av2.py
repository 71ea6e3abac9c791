"""maptr-convert-av2 on the AV2-format fixture: one MCAP bag per log with 7 ring cameras,
calibration, tf and 3-D /map/gt; errors in one line."""

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from av2_fixture import SLOPE, build_av2_log

from maptr_ros.bag import messages as M
from maptr_ros.bag import topics as T
from maptr_ros.bag.inputs import load_transforms
from maptr_ros.bag.io import BagReader
from maptr_ros.data.av2 import AV2Log
from maptr_ros.tools.convert_av2 import main
from maptr_ros.vocabulary import AV2_CAM_NAMES, BASE_FRAME, LIDAR_FRAME, MAP_FRAME


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    root = tmp_path_factory.mktemp("av2")
    build_av2_log(root / "val", "log0", frames=3)
    build_av2_log(root / "val", "log1", frames=2)
    out = root / "bags"
    assert main(["--root", str(root / "val"), "--logs", "log0", str(out)]) == 0
    return root, out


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


def test_a_7_camera_3d_model_file_runs_on_the_bag(converted, tmp_path):
    """The node's pipeline with a 7-camera 3-D model file on one frame set read back from the
    bag (JPEGs, camera_info and tf_static as the node receives them): 3-D elements come out."""
    import cv2
    import torch

    from maptr_ros.model import build_model, get_config, save_model_file
    from maptr_ros.pipeline import MapPipeline

    _, out = converted
    cfg = get_config("tiny_3d")
    torch.manual_seed(0)
    model_file = save_model_file(tmp_path / "tiny_3d.pt", build_model(cfg), cfg)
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
