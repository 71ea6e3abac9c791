"""The synthetic world's 7-camera ring rig with body pitch / roll (3-D GT), and the paper's new
kinds trained end to end on it: overfitting one frame scores with the official (3-D) metric."""

import json
import os

import numpy as np
import pytest
import torch

from maptr_ros.data.synthetic import SyntheticDataset
from maptr_ros.data.synthetic.ring_rig import ring_rig
from maptr_ros.geometry import transform_points
from maptr_ros.model import build_model, get_config
from maptr_ros.train.evaluation import predict_frames
from maptr_ros.train.sources import DataConfig
from maptr_ros.train.trainer import OptimConfig, TrainConfig, Trainer
from maptr_ros.vocabulary import AV2_CAM_NAMES


@pytest.fixture(scope="module")
def tilted():
    ds = SyntheticDataset("train", 1, 8, seed=3, image_scale=0.1, rig=ring_rig(), body_tilt_deg=2.0)
    return ds, ds[5]


def test_ring_rig_and_flat_world_unchanged():
    rig = ring_rig()
    assert rig.cam_names == AV2_CAM_NAMES and rig.intrinsics.shape == (7, 3, 3)
    flat = SyntheticDataset("train", 1, 2, seed=3, image_scale=0.1).ground_truth(1)
    assert all(v["pts"].shape[1] == 2 for v in flat["vectors"])  # the 2-D world is as it was
    assert flat["cam_names"] == [n.upper() for n in flat["cam_names"]]


def _depth_error(s, vectors):
    """Median relative difference between the rendered depth at the projected GT points (nearest
    pixel) and the points' own depth, over all cameras."""
    errs = []
    for c in range(7):
        cam_from_lidar = np.linalg.inv(s["cam2ego"][c]) @ s["lidar2ego"]
        for v in vectors:
            p = transform_points(cam_from_lidar, v["pts"])
            p = p[p[:, 2] > 2.0]
            uv = p @ s["intrinsics"][c].T
            u = np.round(uv[:, 0] / uv[:, 2]).astype(int)
            w = np.round(uv[:, 1] / uv[:, 2]).astype(int)
            h, wd = s["depth"][c].shape
            ok = (u >= 0) & (u < wd) & (w >= 0) & (w < h)
            d = s["depth"][c][w[ok], u[ok]]
            seen = d > 0
            errs.extend(np.abs(d[seen] - p[ok, 2][seen]) / p[ok, 2][seen])
    assert len(errs) > 50
    return float(np.median(errs))


def test_tilted_ground_truth_has_height_and_matches_the_images(tilted):
    ds, s = tilted
    assert len(s["images"]) == 7 and s["images"][0].shape == (155, 205, 3)
    z = np.concatenate([v["pts"][:, 2] for v in s["vectors"]])
    assert z.max() - z.min() > 0.3  # the tilted ground: not the plane z = -1.84
    # rendered ground depth at the projected GT points equals their depth: images and 3-D GT agree
    assert _depth_error(s, s["vectors"]) < 0.025
    # ... and the flat-ground guess (z = -lidar height everywhere) does not fit these images
    flat_z = [
        {**v, "pts": np.c_[v["pts"][:, :2], np.full(len(v["pts"]), -s["lidar2ego"][2, 3])]}
        for v in s["vectors"]
    ]
    assert _depth_error(s, flat_z) > 2 * _depth_error(s, s["vectors"])
    flat = SyntheticDataset("train", 1, 8, seed=3, image_scale=0.1, rig=ring_rig())
    assert not np.array_equal(flat[5]["images"][0], s["images"][0])  # the horizon moved


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-point distance [m] of point sets (P,D) and (Q,D)."""
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    return 0.5 * (d.min(1).mean() + d.min(0).mean())


NO_PREDICTION_M = 20.0  # the error of a GT element without a prediction of its class


def _median_gt_error(model, dataset, cfg) -> float:
    """Median over the GT elements of the frames of the Chamfer distance [m] (3-D for 3-D maps) to the nearest
    prediction of the same class among the 2 x (number of GT elements) best-scored ones
    (``NO_PREDICTION_M`` where there is none)."""
    preds, gts = predict_frames(model, dataset, cfg, progress=False)
    errs = []
    for tok, gt in gts.items():
        best = sorted(preds[tok], key=lambda p: -p[1])[: 2 * len(gt)]
        for c, pts in gt:
            same = [_chamfer(p, pts) for pc, _, p in best if pc == c]
            errs.append(min(min(same), NO_PREDICTION_M) if same else NO_PREDICTION_M)
    return float(np.median(errs))


SMALL = dict(
    num_vec_one2one=12,
    num_vec_one2many=24,
    k_one2many=2,
    max_num=12,
    num_layers=2,
    embed_dims=32,
    ffn_dims=64,
    num_heads=2,
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, sizes",
    [
        ("tiny_bevfree", dict(input_size=(128, 72), img_scale=0.08)),
        ("tiny_3d_hybrid", dict(input_size=(128, 97), img_scale=0.0625)),
    ],
)
def test_new_kinds_overfit_one_frame(tmp_path, name, sizes):
    """The new model kinds learn from the 3-D synthetic data end to end: 120 iterations on one
    frame at least halve the loss and bring the predictions to the frame's elements (3-D Chamfer,
    heights included): the median GT element's nearest prediction is at most 0.4 of the distance
    from an untrained model's (10 to 20 m). Measured for tiny_3d_hybrid over data seeds 1, 2, 3, 7
    (and 7 with torch's SIMD kernels off): 0.03 to 0.16 of it, 0.55 to 1.95 m; tiny_bevfree 0.10.
    mAP after 120 iterations is too noisy to assert (0.07 to 0.27 for one seed on two CPUs)."""
    torch.set_num_threads(1)
    data = DataConfig(
        train_scenes=1,
        train_frames_per_scene=1,
        val_scenes=1,
        val_frames_per_scene=1,
        seed=7,
        cache_root=str(tmp_path / "cache"),
    )
    tc = TrainConfig(
        out_dir=str(tmp_path / "run"),
        model=name,
        model_overrides={**SMALL, **sizes},
        data=data,
        optim=OptimConfig(lr=5e-3, warmup_iters=10, backbone_lr_mult=1.0),
        epochs=1000,
        max_iters=120,
        batch_size=1,
        augment=False,
        eval_every=0,
        final_eval=False,
        threads=1,
        log_every=5,
        progress=False,
        ckpt_minutes=60,
    )
    tr = Trainer(tc)
    result = tr.run()
    cfg = get_config(name, **SMALL, **sizes)
    log = [json.loads(x) for x in open(os.path.join(tc.out_dir, "log.jsonl"))]
    losses = [r["loss"] for r in log if r["type"] == "train"]
    assert losses[-1] < 0.5 * losses[0]
    record = json.load(open(os.path.join(tc.out_dir, "train_config.json")))["train"]
    assert (record["out_dir"], record["data"]["cache_root"]) == ("run", "cache")  # no machine paths
    frame = tr.prepare_split("train")
    trained = _median_gt_error(result["model"], frame, cfg)
    torch.manual_seed(0)
    untrained = _median_gt_error(build_model(cfg), frame, cfg)
    assert trained <= 0.4 * untrained, (trained, untrained)
