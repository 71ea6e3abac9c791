"""Pre-processing (resize, normalise, pad, geometry) and decoding."""

import numpy as np
import pytest
import torch

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.model import decode, get_config, lidar2img, preprocess, preprocess_sample
from maptr_ros.model.decode import denormalize_points, normalize_points


def _images(n, w, h, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


def test_official_size_and_normalisation():
    cfg = get_config("r50_nusc")
    rig = nuscenes_rig()
    imgs = _images(6, 1600, 900)
    s = preprocess_sample(imgs, rig.calib(), cfg)
    assert s["img"].shape == (6, 3, 480, 800)
    assert np.all(s["img"][:, :, 450:] == 0)  # bottom padding after normalising
    # a flat BGR image: channel 0 of the output is R
    flat = np.zeros((900, 1600, 3), np.uint8)
    flat[..., 2] = 200
    out = preprocess_sample(
        [flat],
        {"intrinsics": rig.intrinsics[:1], "cam2ego": rig.cam2ego[:1], "lidar2ego": rig.lidar2ego},
        cfg,
    )["img"][0]
    np.testing.assert_allclose(out[0, :450], (200 - 123.675) / 58.395, rtol=1e-5)
    np.testing.assert_allclose(out[2, :450], (0 - 103.53) / 57.375, rtol=1e-5)
    # geometry exactly as the official pipeline: unscaled K, img_aug diag(0.5, 0.5, 1, 1)
    np.testing.assert_allclose(s["intrinsics"], rig.intrinsics, rtol=1e-6)
    np.testing.assert_allclose(s["img_aug"][0], np.diag([0.5, 0.5, 1, 1]))


def test_smaller_incoming_images_give_the_same_geometry():
    cfg = get_config("tiny")
    rig = nuscenes_rig()
    full = preprocess([_images(6, 1600, 900)], [rig.calib()], cfg)
    small_rig = rig.scaled(0.25)
    small = preprocess([_images(6, small_rig.width, small_rig.height)], [small_rig.calib()], cfg)
    assert full["img"].shape == small["img"].shape == (1, 6, 3, 160, 256)
    for key in ("intrinsics", "img_aug", "cam2ego", "lidar2ego"):
        torch.testing.assert_close(full[key], small[key], rtol=1e-5, atol=1e-4, msg=key)
    # lidar2img maps onto the 256x144 network image: the front camera's principal ray
    proj = lidar2img(full["intrinsics"], full["cam2ego"], full["lidar2ego"], full["img_aug"])[0, 0]
    expect = np.diag([0.16, 0.16, 1.0]) @ rig.intrinsics[0]
    np.testing.assert_allclose(
        proj[:3, :3].numpy() @ np.linalg.inv((np.linalg.inv(rig.cam2ego[0]) @ rig.lidar2ego)[:3, :3]),
        expect,
        rtol=1e-4,
        atol=1e-3,
    )
    # numpy (one sample) form gives the same matrices
    np_proj = lidar2img(*(full[k][0].numpy() for k in ("intrinsics", "cam2ego", "lidar2ego", "img_aug")))
    np.testing.assert_allclose(
        np_proj,
        lidar2img(full["intrinsics"], full["cam2ego"], full["lidar2ego"], full["img_aug"])[0].numpy(),
        rtol=1e-4,
        atol=1e-3,
    )


def test_bad_inputs_are_named():
    cfg = get_config("tiny")
    rig = nuscenes_rig()
    with pytest.raises(
        ValueError, match=r"sample 0: calib\['intrinsics'\] has shape \(6, 3, 3\), expected \(5, 3, 3\)"
    ):
        preprocess([_images(5, 320, 180)], [rig.calib()], cfg)
    with pytest.raises(ValueError, match="image 1 must be uint8"):
        imgs = _images(6, 320, 180)
        imgs[1] = imgs[1].astype(np.float32)
        preprocess([imgs], [rig.calib()], cfg)
    with pytest.raises(ValueError, match="2 image lists but 1"):
        preprocess([_images(6, 32, 32)] * 2, [rig.calib()], cfg)


def test_decode_topk_labels_and_metres():
    cfg = get_config("tiny")
    v, c, p = cfg.num_vec_one2one, cfg.num_classes, cfg.num_pts
    cls = torch.full((2, v, c), -10.0)
    cls[0, 7, 2] = 3.0  # query 7 boundary, best
    cls[0, 7, 0] = 2.0  # same query also divider, second
    cls[1, 3, 1] = 1.0
    pts = torch.rand(2, v, p, 2)
    pts[0, 7] = torch.tensor([0.0, 0.0])
    pts[0, 7, -1] = torch.tensor([1.0, 0.5])
    preds = decode(cls, pts, cfg, max_num=5)
    assert [len(x) for x in preds] == [5, 5]
    assert preds[0].labels[:2].tolist() == [2, 0]
    np.testing.assert_allclose(preds[0].scores[0], 1 / (1 + np.exp(-3.0)), rtol=1e-6)
    np.testing.assert_allclose(preds[0].pts[0, 0], [-15.0, -30.0])
    np.testing.assert_allclose(preds[0].pts[0, -1], [15.0, 0.0])
    assert preds[1].labels[0] == 1 and preds[0].pts.dtype == np.float32
    assert np.all(np.diff(preds[0].scores) <= 0)
    m = torch.rand(3, 20, 3)
    torch.testing.assert_close(normalize_points(denormalize_points(m, cfg.pc_range), cfg.pc_range), m)
    assert denormalize_points(torch.ones(3), cfg.pc_range).tolist() == [15.0, 30.0, 10.0]


def test_preprocess_leaves_opencv_its_thread_count():
    """The resizes run on one OpenCV thread; the process's own setting is back afterwards."""
    import cv2

    from maptr_ros.model.preprocess import opencv_single_threaded

    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(2)
        preprocess_sample(_images(6, 800, 450), nuscenes_rig().calib(), get_config("tiny"))
        assert cv2.getNumThreads() == 2
        with pytest.raises(RuntimeError, match="inside"), opencv_single_threaded():
            assert cv2.getNumThreads() == 1
            raise RuntimeError("inside")
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(before)


def _reference_image(im, cfg):
    """The official steps one by one: float32 copy, bilinear resize, (x - mean) / std in RGB,
    channels first, zero padding bottom/right."""
    import cv2

    wi, hi = cfg.input_size
    wp, hp = cfg.padded_size
    if cfg.pad_square:
        side = max(im.shape[:2])
        sq = np.zeros((side, side, 3), np.uint8)
        sq[: im.shape[0], : im.shape[1]] = im
        im = sq
    x = cv2.resize(im.astype(np.float32), (wi, hi), interpolation=cv2.INTER_LINEAR)[..., ::-1]
    x = (x - np.asarray(cfg.img_mean, np.float32)) / np.asarray(cfg.img_std, np.float32)
    out = np.zeros((3, hp, wp), np.float32)
    out[:, :hi, :wi] = x.transpose(2, 0, 1)
    return out


@pytest.mark.parametrize("name", ["tiny", "r50_av2_3d"])  # r50_av2_3d: square pad, 614 -> 640
def test_reused_buffers_give_each_frame_afresh(name):
    """With ``ImageBuffers`` (the pipeline's) every frame equals the step-by-step reference, also
    when the incoming size changes between frames, and the batch array is the one kept."""
    from maptr_ros.model.preprocess import ImageBuffers

    cfg = get_config(name)
    n = cfg.num_cams
    rig_calib = {"intrinsics": np.tile(np.eye(3), (n, 1, 1)), "cam2ego": np.tile(np.eye(4), (n, 1, 1))}
    rig_calib["lidar2ego"] = np.eye(4)
    buffers = ImageBuffers()
    kept = None
    for seed, (w, h) in enumerate([(800, 450), (400, 225), (800, 450)]):
        images = _images(n, w, h, seed)
        s = preprocess_sample(images, rig_calib, cfg, buffers=buffers)
        kept = s["img"] if kept is None else kept
        assert s["img"] is kept
        for i in range(n):
            np.testing.assert_allclose(s["img"][i], _reference_image(images[i], cfg), rtol=1e-5, atol=1e-5)
        fresh = preprocess_sample(images, rig_calib, cfg)["img"]
        np.testing.assert_array_equal(s["img"], fresh)
        assert fresh is not kept
