"""MapPipeline: model file in, elements out; thresholds per class, NaN guard, input checks, timings."""

import numpy as np
import pytest
import torch

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.elements import MapElement, transform_elements
from maptr_ros.geometry import transform_points
from maptr_ros.model import build_model, decode, preprocess
from maptr_ros.pipeline import MapPipeline, NonFiniteOutputError, resolve_thresholds
from maptr_ros.testing.model_file import write_random_model


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    torch.set_num_threads(2)
    path = tmp_path_factory.mktemp("model") / "tiny_random.pt"
    model, cfg = write_random_model(path)
    rig = nuscenes_rig().scaled(0.2)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (rig.height, rig.width, 3), dtype=np.uint8) for _ in range(6)]
    return path, model, cfg, images, rig.calib()


def test_elements_equal_model_and_decode_with_per_class_thresholds(setup):
    path, model, cfg, images, calib = setup
    with torch.no_grad():
        out = model(**preprocess([images], [calib], cfg))
    pred = decode(out["cls"][-1], out["pts"][-1], cfg)[0]
    thr = {"divider": float(np.median(pred.scores)), "ped_crossing": 0.0, "boundary": 1.0}
    pipe = MapPipeline(path, score_threshold=thr)
    result = pipe.run(images, calib)
    keep = [
        i for i, (lab, s) in enumerate(zip(pred.labels, pred.scores)) if s >= [thr["divider"], 0.0, 1.0][lab]
    ]
    assert 0 < len(keep) < len(pred.labels)
    assert [e.class_id for e in result.elements] == [int(pred.labels[i]) for i in keep]
    for e, i in zip(result.elements, keep):
        assert e.class_name == cfg.class_names[e.class_id]
        assert e.closed == (e.class_name == "ped_crossing") and not e.directed
        assert e.points.shape == (cfg.num_pts, 3) and e.points.dtype == np.float64
        np.testing.assert_allclose(e.points[:, :2], pred.pts[i], atol=1e-4)
        assert np.all(e.points[:, 2] == 0) and e.score == pytest.approx(float(pred.scores[i]))
    assert not any(e.class_name == "boundary" for e in result.elements)
    assert set(result.timings) == {"preprocess", "model", "decode", "total"}
    assert all(v > 0 for v in result.timings.values())
    assert result.timings["total"] >= result.timings["model"]
    assert pipe.model_name == "tiny_random" and pipe.class_names == cfg.class_names


def test_nan_output_is_a_clear_error(setup):
    _, model, cfg, images, calib = setup
    state = {k: v.clone() for k, v in model.state_dict().items()}
    bias = [k for k in state if k.startswith("cls_branches.") and k.endswith(".bias")][-1]
    state[bias][0] = float("nan")  # the last layer's class logits
    broken = build_model(cfg)
    broken.load_state_dict(state)
    pipe = MapPipeline.from_model(broken, cfg, score_threshold=0.0, name="broken")
    with pytest.raises(NonFiniteOutputError, match=r"broken.*NaN/inf outputs \(40 class logits, 0 point"):
        pipe.run(images, calib)


def test_bad_inputs_and_arguments(setup, tmp_path):
    path, model, cfg, images, calib = setup
    pipe = MapPipeline.from_model(model, cfg)
    with pytest.raises(ValueError, match="expected 6 camera images, got 5"):
        pipe.run(images[:5], calib)
    with pytest.raises(ValueError, match="image 2 must be uint8 BGR"):
        pipe.run(images[:2] + [images[2][..., 0]] + images[3:], calib)
    bad = dict(calib, cam2ego=calib["cam2ego"].copy())
    bad["cam2ego"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="cam2ego.*NaN"):
        pipe.run(images, bad)
    with pytest.raises(ValueError, match="lacks 'lidar2ego'"):
        pipe.run(images, {k: v for k, v in calib.items() if k != "lidar2ego"})
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        MapPipeline(tmp_path / "nope.pt")
    with pytest.raises(ValueError, match="fp16 needs a CUDA"):
        MapPipeline.from_model(model, cfg, precision="fp16")
    with pytest.raises(ValueError, match="precision must be one of"):
        MapPipeline.from_model(model, cfg, precision="int4")
    with pytest.raises(ValueError, match="unknown class 'centerline'"):
        resolve_thresholds({"centerline": 0.5}, cfg.class_names)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        resolve_thresholds(1.5, cfg.class_names)
    np.testing.assert_allclose(
        resolve_thresholds({"default": 0.2, "boundary": 0.6}, cfg.class_names), [0.2, 0.2, 0.6]
    )


def test_transform_points_and_elements():
    t = np.eye(4)
    t[:3, :3] = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]  # lidar -> ego (yaw -90 deg)
    t[:3, 3] = [1.0, 0.0, 2.0]
    pts = np.array([[0.0, 10.0], [3.0, 0.0]])  # 10 m ahead, 3 m right (lidar)
    np.testing.assert_allclose(transform_points(t, pts), [[11, 0, 2], [1, -3, 2]])
    with pytest.raises(ValueError, match=r"\(P, 2\) or \(P, 3\)"):
        transform_points(t, np.zeros((4, 4)))
    (moved,) = transform_elements(t, [MapElement(0, "divider", 0.5, np.zeros((2, 3)), False, False)])
    np.testing.assert_allclose(moved.points, [[1, 0, 2], [1, 0, 2]])


@pytest.mark.parametrize("precision", ["bf16", "bf16all"])
def test_bf16_precisions_find_the_fp32_elements_with_the_shipped_weights(precision):
    from maptr_ros.data.synthetic.dataset import SyntheticDataset
    from maptr_ros.tracking.association import chamfer  # the metric's distance (m)

    ds = SyntheticDataset("val", num_scenes=1, frames_per_scene=1, image_scale=0.16, with_depth=False)
    sample = ds[0]
    calib = {k: sample[k] for k in ("intrinsics", "cam2ego", "lidar2ego")}
    ref = MapPipeline(None, score_threshold=0.4).run(sample["images"], calib).elements
    low = MapPipeline(None, precision=precision, score_threshold=0.3).run(sample["images"], calib)
    assert len(ref) >= 3

    # every confident fp32 element has a bf16 twin: the same element by the metric's distance (a
    # tenth of its tightest threshold); with the head in fp32 (bf16) also point by point within
    # 0.3 m (bf16all moves single points further: up to 0.72 m on this frame)
    for e in ref:
        twins = [f for f in low.elements if f.class_id == e.class_id]
        assert twins, (e.class_name, e.score)
        assert min(chamfer(e.points, f.points) for f in twins) < 0.15, (e.class_name, e.score)
        if precision == "bf16":
            dist = min(np.abs(f.points - e.points).max() for f in twins)
            assert dist < 0.3, (e.class_name, e.score, dist)


def test_calibration_is_checked_once_at_the_boundary(setup):
    from maptr_ros.calibration import Calibration

    path, model, cfg, images, calib = setup
    c = Calibration.of(calib, 6)
    assert c.num_cams == 6 and set(c) == {"intrinsics", "cam2ego", "lidar2ego"}
    assert isinstance(c.as_dict(), dict) and c.as_dict()["intrinsics"].flags.writeable
    with pytest.raises(ValueError):
        c.intrinsics[0, 0, 0] = 1.0  # read-only once checked
    pipe = MapPipeline.from_model(model, cfg, score_threshold=0.0)
    a = pipe.run(images, c).elements
    b = pipe.run(images, calib).elements
    assert [(e.class_id, e.score) for e in a] == [(e.class_id, e.score) for e in b]
    with pytest.raises(ValueError, match=r"calibration 'cam2ego' must be \(6, 4, 4\)"):
        Calibration(calib["intrinsics"], calib["cam2ego"][:5], calib["lidar2ego"])
    with pytest.raises(ValueError, match=r"calibration 'intrinsics' must be \(5, 3, 3\)"):
        Calibration.of(calib, 5)
    bad = np.array(calib["intrinsics"])
    bad[1, 0, 0] = -100.0
    with pytest.raises(ValueError, match="camera 1: K has a focal length <= 0"):
        Calibration(bad, calib["cam2ego"], calib["lidar2ego"])
    bad = np.array(calib["intrinsics"])
    bad[3, 2] = [0.0, 0.5, 1.0]
    with pytest.raises(ValueError, match="camera 3: K is not a camera matrix"):
        pipe.run(images, dict(calib, intrinsics=bad))
    bad = np.array(calib["intrinsics"])
    bad[4, 0, 2] = 5 * images[4].shape[1]  # finite, but the principal point is far outside
    with pytest.raises(ValueError, match="camera 4: principal point cx"):
        pipe.run(images, dict(calib, intrinsics=bad))
    bad = np.array(calib["lidar2ego"])
    bad[3, 0] = 1.0
    with pytest.raises(ValueError, match="'lidar2ego' is not a rigid transform"):
        Calibration(calib["intrinsics"], calib["cam2ego"], bad)
