"""The training loop for real on tiny synthetic frames: gradient flow, overfitting one frame,
checkpoint resume, 2-process DistributedDataParallel (gloo), and maptr-eval-model."""

import json
import os
import pickle
import random
import shutil
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from maptr_ros.model import build_model, get_config
from maptr_ros.model.checkpoint import ModelFileError
from maptr_ros.train.checkpoint import CHECKPOINT_VERSION, read_checkpoint, rng_state, set_rng_state
from maptr_ros.train.datasets import FrameDataset, TrainCollate, build_cache
from maptr_ros.train.evaluation import evaluate_model
from maptr_ros.train.losses import LossConfig, total_loss
from maptr_ros.train.sources import DataConfig, cache_dir_for, open_split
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
    last = os.path.join(tc.out_dir, "last.pt")
    ckpt = torch.load(last, weights_only=True)  # no pickled Python objects in a checkpoint
    assert ckpt["version"] == CHECKPOINT_VERSION and ckpt["state"]["iter"] == 3
    tc.max_iters = 5
    out = Trainer(tc).run(resume="auto")
    assert out["state"]["iter"] == 5
    iters = [json.loads(x)["iter"] for x in open(os.path.join(tc.out_dir, "log.jsonl"))]
    assert iters == [1, 2, 3, 4, 5]
    # --resume PATH: a copy elsewhere resumes the same way
    shutil.copy(last, tmp_path / "copy.pt")
    tc.max_iters = 6
    assert Trainer(tc).run(resume=str(tmp_path / "copy.pt"))["state"]["iter"] == 6


def test_rng_states_round_trip_through_a_weights_only_file(tmp_path):
    random.seed(3)
    np.random.seed(4)
    torch.manual_seed(5)
    np.random.standard_normal()  # numpy keeps a cached Gaussian
    torch.save(rng_state(), tmp_path / "rng.pt")
    expect = (random.random(), np.random.standard_normal(3), torch.rand(3))
    random.seed(0)
    np.random.seed(0)
    torch.manual_seed(0)
    set_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True))
    got = (random.random(), np.random.standard_normal(3), torch.rand(3))
    assert got[0] == expect[0] and np.array_equal(got[1], expect[1]) and torch.equal(got[2], expect[2])


class _Planted:
    """Unpickling this runs code: it creates ``marker`` (what a planted file could do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _planted_bytes(marker) -> bytes:
    data = pickle.dumps({"state": _Planted(marker)})
    pickle.loads(data)  # the plant is real: a plain unpickling runs it
    assert os.path.exists(marker)
    os.remove(marker)
    return data


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_planted_checkpoint_is_refused_not_run(one_frame, tmp_path):
    tr, _ = one_frame
    marker = tmp_path / "pwned"
    tc = train_config(tmp_path, max_iters=1)
    tc.data = tr.tc.data
    os.makedirs(tc.out_dir)
    last = os.path.join(tc.out_dir, "last.pt")  # what the automatic resume reads
    torch.save({"state": _Planted(marker)}, last)
    torch.load(last, weights_only=False)  # the plant is real: a full unpickling runs it
    assert marker.exists()
    marker.unlink()
    with pytest.raises(
        ModelFileError, match=r"last\.pt: refusing a training checkpoint that holds the Python object"
    ):
        Trainer(tc).run(resume="auto")
    assert not marker.exists()
    raw = tmp_path / "raw.pkl"  # a bare pickle, not a torch.save file
    raw.write_bytes(_planted_bytes(marker))
    with pytest.raises(ModelFileError, match=r"raw\.pkl: not a readable training checkpoint"):
        read_checkpoint(str(raw))
    assert not marker.exists()
    # a checkpoint of the previous format (numpy RNG state pickled as numpy objects) is refused too
    old = tmp_path / "old.pt"
    torch.save({"model": {}, "numpy_rng": np.random.get_state()}, old)
    with pytest.raises(ModelFileError, match=r"old\.pt: .*numpy.*start over with --resume never"):
        read_checkpoint(str(old))


def test_planted_cache_metadata_is_refused_not_run(one_frame, tmp_path):
    tr, ds = one_frame
    marker = tmp_path / "pwned"
    cache = tmp_path / "cache_copy"
    shutil.copytree(ds.cache_dir, cache)
    os.remove(cache / "meta.json")
    (cache / "meta.pkl").write_bytes(_planted_bytes(marker))  # what a version-1 cache held
    with pytest.raises(
        ValueError, match=r"cache_copy: frame cache of an older maptr_ros \(meta\.pkl\).*rebuild"
    ):
        FrameDataset(str(cache))
    assert not marker.exists()
    # building over it (same identity, no meta.json) rebuilds the cache and drops the pickle
    samples, source = open_split(tr.tc.data, "train", tr.cfg)
    assert str(cache_dir_for(tr.tc.data, "train", tr.cfg)) == str(ds.cache_dir)
    rebuilt = FrameDataset(build_cache(samples, tr.cfg, str(cache), source))
    assert not (cache / "meta.pkl").exists() and not marker.exists()
    a, b = rebuilt[0], ds[0]
    assert a["token"] == b["token"] and np.array_equal(a["intrinsics"], b["intrinsics"])
    assert (
        np.array_equal(a["vectors"][0]["pts"], b["vectors"][0]["pts"]) and a["intrinsics"].dtype == np.float64
    )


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
