"""The training loop for real on tiny synthetic frames: gradient flow, overfitting one frame,
checkpoint resume, 2-process DistributedDataParallel (gloo), and maptr-eval-model."""

import json
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from maptr_ros.model import build_model, get_config
from maptr_ros.train.datasets import FrameDataset, TrainCollate
from maptr_ros.train.evaluation import evaluate_model
from maptr_ros.train.losses import LossConfig, total_loss
from maptr_ros.train.sources import DataConfig
from maptr_ros.train.trainer import OptimConfig, TrainConfig, Trainer

SMALL = dict(
    input_size=(128, 72),
    img_scale=0.08,
    num_vec_one2one=12,
    num_vec_one2many=24,
    k_one2many=2,
    max_num=12,
    num_layers=2,
    embed_dims=32,
    ffn_dims=64,
    num_heads=2,
)


def small_config(**kw):
    return get_config("tiny", **{**SMALL, **kw})


def train_config(tmp_path, frames=1, **kw):
    data = DataConfig(
        train_scenes=1,
        train_frames_per_scene=frames,
        val_scenes=1,
        val_frames_per_scene=1,
        seed=7,
        cache_root=str(tmp_path / "cache"),
    )
    base = dict(
        out_dir=str(tmp_path / "run"),
        model="tiny",
        model_overrides=dict(SMALL),
        data=data,
        optim=OptimConfig(lr=5e-3, warmup_iters=10, backbone_lr_mult=1.0),
        epochs=1000,
        batch_size=1,
        augment=False,
        eval_every=0,
        final_eval=False,
        threads=1,
        log_every=5,
        progress=False,
        ckpt_minutes=60,
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture(scope="module")
def one_frame(tmp_path_factory):
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("one")
    tr = Trainer(train_config(tmp))
    return tr, tr.prepare_split("train")


def test_cache_contents(one_frame):
    tr, ds = one_frame
    item = ds[0]
    cfg = tr.cfg
    fw, fh = cfg.feat_size
    assert item["images"].shape == (6, 72, 128, 3) and item["images"].dtype == np.uint8
    assert item["min_depth"].shape == (6, fh, fw) and item["min_depth"].max() > 1.0
    assert item["bev_mask"].shape == (1, cfg.bev_h, cfg.bev_w) and item["bev_mask"].any()
    assert item["pv_mask"].shape == (6, 1, fh, fw)
    assert any(v["cls"] < 3 for v in item["vectors"])


def test_gradients_reach_every_parameter(one_frame):
    tr, ds = one_frame
    cfg = tr.cfg
    torch.manual_seed(0)
    model = build_model(cfg).train()
    inputs, targets = TrainCollate(cfg)([ds[0]])
    loss, parts = total_loss(model(**inputs), targets, LossConfig(), cfg.pc_range, cfg.dbound)
    assert {
        "loss_cls",
        "loss_pts",
        "loss_dir",
        "d0.loss_cls",
        "loss_cls_one2many",
        "loss_depth",
        "loss_bev_seg",
        "loss_pv_seg",
    } <= set(parts)
    loss.backward()
    dead = [
        n
        for n, p in model.named_parameters()
        if p.requires_grad and (p.grad is None or not torch.isfinite(p.grad).all() or p.grad.abs().sum() == 0)
    ]
    assert dead == []


def test_overfit_one_frame(one_frame, tmp_path):
    tr, ds = one_frame
    tc = train_config(tmp_path, max_iters=100)
    tc.data = tr.tc.data
    result = Trainer(tc).run()
    log = [json.loads(x) for x in open(os.path.join(tc.out_dir, "log.jsonl"))]
    losses = [r["loss"] for r in log if r["type"] == "train"]
    assert losses[-1] < 0.5 * losses[0]
    metrics = evaluate_model(result["model"], ds, tr.cfg, progress=False)
    assert metrics["mAP"] > 0.6, metrics["AP_class"]
    assert os.path.exists(os.path.join(tc.out_dir, "last.pt"))


def test_resume_continues_from_checkpoint(one_frame, tmp_path):
    tr, _ = one_frame
    tc = train_config(tmp_path, max_iters=3, log_every=1)
    tc.data = tr.tc.data
    Trainer(tc).run()
    tc.max_iters = 5
    out = Trainer(tc).run(resume="auto")
    assert out["state"]["iter"] == 5
    iters = [json.loads(x)["iter"] for x in open(os.path.join(tc.out_dir, "log.jsonl"))]
    assert iters == [1, 2, 3, 4, 5]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank, world, port, tc_dict, result_dir):
    os.environ.update(
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
        RANK=str(rank),
        WORLD_SIZE=str(world),
        LOCAL_RANK=str(rank),
    )
    torch.set_num_threads(1)
    out = Trainer(TrainConfig.from_dict(tc_dict)).run()
    vec = torch.cat([p.detach().flatten() for p in out["model"].parameters()])
    torch.save(vec, os.path.join(result_dir, f"params_{rank}.pt"))


def test_two_process_ddp_gloo(one_frame, tmp_path):
    tr, _ = one_frame
    tc = train_config(tmp_path, max_iters=2, log_every=1)
    tc.data = DataConfig(**{**tr.tc.data.__dict__, "train_frames_per_scene": 2})
    Trainer(tc).prepare_split("train")  # cache once, outside the workers
    mp.spawn(_ddp_worker, args=(2, _free_port(), tc.to_dict(), str(tmp_path)), nprocs=2, join=True)
    p0, p1 = (torch.load(tmp_path / f"params_{r}.pt") for r in (0, 1))
    assert torch.equal(p0, p1)  # DDP kept the replicas identical
    fresh = torch.cat([p.detach().flatten() for p in build_model(small_config()).parameters()])
    assert p0.shape == fresh.shape
    log = [json.loads(x) for x in open(os.path.join(tc.out_dir, "log.jsonl"))]
    assert [r["iter"] for r in log] == [1, 2]  # only rank 0 writes


def test_parallel_cache_equals_serial(tmp_path):
    from maptr_ros.data.synthetic import SyntheticDataset
    from maptr_ros.train.datasets import build_cache

    cfg = small_config()
    samples = SyntheticDataset("val", num_scenes=1, frames_per_scene=2, seed=11, image_scale=cfg.img_scale)
    a = FrameDataset(build_cache(samples, cfg, str(tmp_path / "a"), {"t": 1}, workers=1))
    b = FrameDataset(build_cache(samples, cfg, str(tmp_path / "b"), {"t": 1}, workers=2))
    for i in range(2):
        x, y = a[i], b[i]
        assert x["token"] == y["token"]
        for k in ("images", "min_depth", "bev_mask", "pv_mask", "intrinsics"):
            assert np.array_equal(x[k], y[k]), k
    # a complete cache with the same identity is reused, another identity rebuilds it
    mtime = os.path.getmtime(tmp_path / "a" / "info.json")
    build_cache(samples, cfg, str(tmp_path / "a"), {"t": 1})
    assert os.path.getmtime(tmp_path / "a" / "info.json") == mtime
    with pytest.raises(FileNotFoundError):
        FrameDataset(str(tmp_path / "missing"))
