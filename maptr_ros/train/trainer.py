"""The MapTRv2 training loop: one process, or several under ``torchrun`` (DistributedDataParallel).

AdamW with a backbone learning-rate multiplier, linear warm-up then cosine decay (per iteration),
L2 gradient clipping, optional bf16 autocast, checkpoints with resume (``last.pt``, written
atomically every few minutes and at each epoch end; its format: ``train/checkpoint.py``),
periodic evaluation with the official metric, a JSONL log, and a PNG of the loss and mAP curves.
Only rank 0 writes files.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import random
import time
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from ..model.config import ModelConfig
from ..portable_path import portable_path
from .checkpoint import read_checkpoint, restore_checkpoint, write_checkpoint
from .datasets import ConcatFrames, FrameDataset, TrainCollate, build_cache, photometric_jitter, targets_to
from .evaluation import evaluate_model, format_table
from .losses import LossConfig, total_loss
from .sources import DataConfig, cache_dir_for, fixed_share, open_split


@dataclass
class OptimConfig:
    """Optimiser and schedule (defaults: the official R50 24-epoch config)."""

    lr: float = 6e-4
    weight_decay: float = 0.01
    backbone_lr_mult: float = 0.1
    warmup_iters: int = 500
    warmup_ratio: float = 1.0 / 3
    min_lr_ratio: float = 1e-3
    grad_clip: float = 35.0


def init_from_model_file(model, path: str) -> None:
    """Load a model file's weights into ``model`` (strict: a missing, unexpected or mis-shaped
    tensor is a ``ModelFileError`` naming the file and the keys)."""
    from ..model.checkpoint import load_state_strict, read_model_file

    load_state_strict(model, read_model_file(path, map_location="cpu")["state_dict"], path)


@dataclass
class TrainConfig:
    """Everything one training run needs (saved with every checkpoint)."""

    out_dir: str = "runs/train"
    model: str = "tiny"
    model_overrides: dict = field(default_factory=dict)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    perm_mode: str = "v2"  # "v2" permutation-equivalent | "fixed" (ablation)
    epochs: int = 24
    max_iters: int = 0  # stop after this many iterations (0 = all epochs)
    batch_size: int = 4  # per process
    augment: bool = True  # photometric jitter on the training images
    bf16: bool = False
    device: str = "cpu"
    threads: int = 0  # torch intra-op threads (0 = torch default)
    seed: int = 0
    eval_every: float = 1.0  # epochs between quick evaluations (0 = never)
    eval_frames: int = 50  # frames of the quick evaluation (0 = whole val split)
    final_eval: bool = True  # evaluate on the whole val split at the end
    ckpt_minutes: float = 5.0
    log_every: int = 10
    export: str = ""  # model file written at the end (save_model_file format)
    init: str = ""  # model file whose weights start a fresh run (fine-tuning an
    # imported official checkpoint or the shipped weights)
    progress: bool = True

    def model_config(self) -> ModelConfig:
        from ..model import get_config

        return get_config(self.model, **self.model_overrides)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        d["data"] = DataConfig(**d.get("data", {}))
        d["optim"] = OptimConfig(**d.get("optim", {}))
        d["loss"] = LossConfig(**d.get("loss", {}))
        return cls(**d)


# ----------------------------------------------------------------------------------------------
def lr_factor(it: int, total: int, o: OptimConfig) -> float:
    """Multiplier of the base lr at iteration ``it``: cosine to ``min_lr_ratio`` over ``total``
    iterations, times a linear warm-up from ``warmup_ratio`` over the first ``warmup_iters``."""
    t = min(it / max(total, 1), 1.0)
    f = o.min_lr_ratio + (1 - o.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * t))
    if it < o.warmup_iters:
        f *= 1 - (1 - it / o.warmup_iters) * (1 - o.warmup_ratio)
    return f


def param_groups(model: torch.nn.Module, o: OptimConfig) -> list:
    """Backbone parameters (``img_backbone.*``) at ``lr * backbone_lr_mult``, the rest at ``lr``."""
    backbone, rest = [], []
    for name, p in model.named_parameters():
        if p.requires_grad:
            (backbone if name.startswith("img_backbone.") else rest).append(p)
    return [
        {"params": rest, "lr": o.lr, "base_lr": o.lr},
        {"params": backbone, "lr": o.lr * o.backbone_lr_mult, "base_lr": o.lr * o.backbone_lr_mult},
    ]


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def epoch_indices(n: int, epoch: int, seed: int, rank: int, world: int) -> list:
    """This process's shuffled frame order for one epoch (equal length on every rank)."""
    perm = np.random.default_rng(seed * 1000003 + epoch).permutation(n)
    per_rank = -(-n // world)
    perm = np.concatenate([perm, perm[: per_rank * world - n]])
    return perm[rank::world].tolist()


class Distributed:
    """Rank / world size from torchrun's environment; initialises the process group when > 1."""

    def __init__(self, device: str):
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        if self.world > 1 and not dist.is_initialized():
            backend = "nccl" if device.startswith("cuda") else "gloo"
            dist.init_process_group(backend)
        self.main = self.rank == 0

    def barrier(self):
        if self.world > 1:
            dist.barrier()

    def close(self):
        if self.world > 1 and dist.is_initialized():
            dist.destroy_process_group()


# ----------------------------------------------------------------------------------------------
class Trainer:
    def __init__(self, tc: TrainConfig):
        self.tc = tc
        self.cfg = tc.model_config()
        self.dist = Distributed(tc.device)
        device = tc.device
        if device.startswith("cuda") and self.dist.world > 1:
            device = f"cuda:{self.dist.local_rank}"
            torch.cuda.set_device(device)
        self.device = torch.device(device)
        if tc.threads > 0:
            torch.set_num_threads(tc.threads)
        seed_everything(tc.seed + self.dist.rank)
        os.makedirs(tc.out_dir, exist_ok=True)
        self.log_path = os.path.join(tc.out_dir, "log.jsonl")
        self.ckpt_path = os.path.join(tc.out_dir, "last.pt")

    # -- data --------------------------------------------------------------------------------
    def prepare_split(self, split: str) -> FrameDataset | ConcatFrames:
        """The cached frames of a split; a randomised training split with ``mix_fixed_scenes`` is
        the randomised cache followed by the fixed-world one."""
        frames = self.prepare_cache(self.tc.data, split)
        share = fixed_share(self.tc.data) if split == "train" else None
        return frames if share is None else ConcatFrames([frames, self.prepare_cache(share, split)])

    def prepare_cache(self, data: DataConfig, split: str) -> FrameDataset:
        cache = cache_dir_for(data, split, self.cfg)
        if self.dist.main:
            samples, source = open_split(data, split, self.cfg)
            build_cache(
                samples,
                self.cfg,
                cache,
                source,
                desc=f"caching {split} frames"
                + (f" ({data.world} world)" if data.source == "synthetic" else ""),
                workers=data.cache_workers,
            )
        self.dist.barrier()
        return FrameDataset(cache)

    # -- checkpoints ---------------------------------------------------------------------------
    def save_checkpoint(self, model, opt, state: dict) -> None:
        """``last.pt`` of this run (rank 0 only), see :func:`~maptr_ros.train.checkpoint.write_checkpoint`."""
        if self.dist.main:
            write_checkpoint(self.ckpt_path, model, opt, state, self.tc.to_dict(), self.cfg.to_dict())

    def read_checkpoint(self, path: str) -> dict:
        """:func:`~maptr_ros.train.checkpoint.read_checkpoint`, refused unless it was trained
        with this run's model config."""
        ckpt = read_checkpoint(path, self.device)
        if ckpt["model_config"] != self.cfg.to_dict():
            raise ValueError(
                f"{path}: checkpoint was trained with another model config; "
                f"resume with the same --model and overrides"
            )
        return ckpt

    # -- logging -------------------------------------------------------------------------------
    def log(self, record: dict) -> None:
        if self.dist.main:
            with open(self.log_path, "a") as f:
                f.write(json.dumps(record) + "\n")

    def evaluate(self, model, val: FrameDataset, limit: int | None, state: dict) -> dict | None:
        """Score the model on ``limit`` val frames (all when None); a failing evaluation is logged
        and returns None, so that it never ends a long run."""
        try:
            metrics = evaluate_model(
                model,
                val,
                self.cfg,
                batch_size=self.tc.batch_size,
                device=self.device,
                bf16=self.tc.bf16,
                progress=self.tc.progress,
                limit=limit,
            )
        except Exception as e:
            import traceback

            traceback.print_exc()
            self.log({"type": "eval_error", "iter": state["iter"], "error": f"{type(e).__name__}: {e}"})
            return None
        self.log(
            {
                "type": "eval",
                "iter": state["iter"],
                "epoch": state["epoch"],
                "mAP": metrics["mAP"],
                "AP_class": metrics["AP_class"],
                "AP": metrics["AP"],
                "num_frames": metrics["num_frames"],
                "time": time.time(),
            }
        )
        from .plots import plot_log

        plot_log(self.log_path, os.path.join(self.tc.out_dir, "curves.png"))
        return metrics

    # -- the loop ------------------------------------------------------------------------------
    def run(self, resume: str | None = None) -> dict:
        """Train to ``epochs`` (or ``max_iters``), resuming from ``resume`` ("auto": ``last.pt``
        when present, or a path), then the final evaluation and export. -> ``{"state",
        "metrics", "model"}``."""
        loop = self.start(resume)
        while loop.state["iter"] < loop.total and loop.state["epoch"] < self.tc.epochs:
            if not self.run_epoch(loop):
                break  # the iteration budget ran out inside the epoch
            self.end_epoch(loop)
        return self.finish(loop)

    def start(self, resume: str | None) -> Loop:
        """Everything the loop needs: the checkpoint (read first, so a bad one is refused before
        any data is prepared), the cached splits, the model, optimizer and schedule length."""
        from ..model import build_model

        tc, cfg = self.tc, self.cfg
        ckpt, path = None, None
        if resume:
            path = self.ckpt_path if resume == "auto" else resume
            if os.path.exists(path):
                ckpt = self.read_checkpoint(path)
            elif resume != "auto":
                raise FileNotFoundError(f"{path}: no checkpoint to resume from")
        train = self.prepare_split("train").with_gt(cfg.num_classes)
        if len(train) == 0:
            raise ValueError(f"{train.cache_dir}: no training frame has a map element of {cfg.class_names}")
        val = self.prepare_split("val") if (tc.eval_every > 0 or tc.final_eval) else None
        model = build_model(cfg).to(self.device)
        model.train()
        opt = torch.optim.AdamW(
            param_groups(model, tc.optim), lr=tc.optim.lr, weight_decay=tc.optim.weight_decay
        )
        state = {"iter": 0, "epoch": 0, "iter_in_epoch": 0, "wall": 0.0}
        if ckpt is not None:
            state = restore_checkpoint(model, opt, ckpt)
            del ckpt
            if self.dist.main:
                print(f"resumed from {path} at iteration {state['iter']} (epoch {state['epoch']})")
        if tc.init and state["iter"] == 0:  # a resumed run keeps its own weights
            init_from_model_file(model, tc.init)
            if self.dist.main:
                print(f"weights from {tc.init}")
        if self.dist.world > 1:
            ddp = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
        else:
            ddp = model
        if self.dist.main:
            record = tc.to_dict()  # the record names paths without the machine's absolute ones
            for d, key in (
                (record, "out_dir"),
                (record, "export"),
                (record, "init"),
                (record["data"], "cache_root"),
                (record["data"], "dataroot"),
            ):
                d[key] = portable_path(d[key]) if d[key] else d[key]
            with open(os.path.join(tc.out_dir, "train_config.json"), "w") as f:
                json.dump({"train": record, "model": cfg.to_dict()}, f, indent=1)

        iters_per_epoch = -(
            -len(epoch_indices(len(train), 0, tc.seed, self.dist.rank, self.dist.world)) // tc.batch_size
        )
        total = iters_per_epoch * tc.epochs
        if tc.max_iters:
            total = min(total, tc.max_iters)
        collate = TrainCollate(
            cfg,
            tc.perm_mode,
            seed=tc.seed * 7919 + self.dist.rank + state["iter"],
            augment=photometric_jitter if tc.augment else None,
        )
        bar = tqdm(
            total=total,
            initial=state["iter"],
            desc="training",
            unit="it",
            dynamic_ncols=True,
            disable=not (tc.progress and self.dist.main),
        )
        now = time.time()
        return Loop(model, ddp, opt, train, val, collate, total, state, bar, now, now - state["wall"], now)

    def run_epoch(self, loop: Loop) -> bool:
        """The rest of the current epoch's batches (from ``iter_in_epoch``); False when the
        iteration budget ran out before the epoch's last batch."""
        tc, state = self.tc, loop.state
        order = epoch_indices(len(loop.train), state["epoch"], tc.seed, self.dist.rank, self.dist.world)
        batches = [order[i : i + tc.batch_size] for i in range(0, len(order), tc.batch_size)]
        for bi in range(state["iter_in_epoch"], len(batches)):
            if state["iter"] >= loop.total:
                return False
            self.step(loop, batches[bi])
            state["iter_in_epoch"] = bi + 1
            self.after_step(loop)
        return True

    def step(self, loop: Loop, indices: list) -> None:
        """One optimisation step on the training frames ``indices``: the scheduled lr, forward
        (bf16 autocast when configured), losses, backward, gradient clipping, AdamW; the losses
        and the gradient norm are added to the log accumulator."""
        tc, state, opt = self.tc, loop.state, loop.opt
        for g in opt.param_groups:
            g["lr"] = g["base_lr"] * lr_factor(state["iter"], loop.total, tc.optim)
        inputs, targets = loop.collate([loop.train[i] for i in indices])
        inputs = {k: v.to(self.device) for k, v in inputs.items()}
        targets = targets_to(targets, self.device)
        with torch.autocast(device_type=self.device.type, dtype=torch.bfloat16, enabled=tc.bf16):
            out = loop.ddp(**inputs)
        out = {k: v.float() for k, v in out.items()}
        loss, parts = total_loss(out, targets, tc.loss, self.cfg.pc_range, self.cfg.dbound)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(loop.model.parameters(), tc.optim.grad_clip)
        opt.step()
        state["iter"] += 1
        for k, v in parts.items():
            loop.acc[k] = loop.acc.get(k, 0.0) + float(v.detach())
        loop.acc["loss"] = loop.acc.get("loss", 0.0) + float(loss.detach())
        loop.acc["grad_norm"] = loop.acc.get("grad_norm", 0.0) + float(grad_norm)
        loop.acc_n += 1
        loop.bar.update(1)

    def after_step(self, loop: Loop) -> None:
        """Every ``log_every`` iterations (and at the last) a ``train`` log record of the
        accumulated means; every ``ckpt_minutes`` a checkpoint."""
        tc, state = self.tc, loop.state
        if state["iter"] % tc.log_every == 0 or state["iter"] == loop.total:
            rec = {k: v / loop.acc_n for k, v in loop.acc.items()}
            now = time.time()
            lr = loop.opt.param_groups[0]["lr"]
            self.log(
                {
                    "type": "train",
                    "iter": state["iter"],
                    "epoch": state["epoch"],
                    "lr": lr,
                    "sec_per_iter": (now - loop.t_log) / loop.acc_n,
                    "time": now,
                    **rec,
                }
            )
            loop.bar.set_postfix(loss=f"{rec['loss']:.3f}", lr=f"{lr:.2e}")
            loop.acc, loop.acc_n, loop.t_log = {}, 0, now
        if time.time() - loop.last_ckpt > tc.ckpt_minutes * 60:
            state["wall"] = time.time() - loop.t_start
            self.save_checkpoint(loop.model, loop.opt, state)
            loop.last_ckpt = time.time()

    def end_epoch(self, loop: Loop) -> None:
        """After an epoch's last batch: next epoch, a checkpoint, and the quick evaluation every
        ``eval_every`` epochs (not after the last epoch: the final evaluation follows)."""
        tc, state = self.tc, loop.state
        state["epoch"] += 1
        state["iter_in_epoch"] = 0
        state["wall"] = time.time() - loop.t_start
        self.save_checkpoint(loop.model, loop.opt, state)
        loop.last_ckpt = time.time()
        ep, every = state["epoch"], tc.eval_every
        if loop.val is None or every <= 0 or ep >= tc.epochs or int(ep / every) == int((ep - 1) / every):
            return
        if self.dist.main:
            m = self.evaluate(loop.model, loop.val, tc.eval_frames or None, state)
            if m is not None:
                tqdm.write(f"epoch {ep}: quick val mAP {100 * m['mAP']:.1f} on {m['num_frames']} frames")
        self.dist.barrier()

    def finish(self, loop: Loop) -> dict:
        """The last checkpoint, the final evaluation on the whole val split
        (``final_metrics.json``), the model file export, and the process group closed."""
        tc, state, model = self.tc, loop.state, loop.model
        loop.bar.close()
        state["wall"] = time.time() - loop.t_start
        self.save_checkpoint(model, loop.opt, state)
        metrics = None
        if self.dist.main:
            if loop.val is not None and tc.final_eval:
                metrics = self.evaluate(model, loop.val, None, state)
                if metrics is not None:
                    with open(os.path.join(tc.out_dir, "final_metrics.json"), "w") as f:
                        json.dump(metrics, f, indent=1)
                    print(format_table(metrics))
            if tc.export:
                self.export(model, state, metrics)
        self.dist.barrier()
        self.dist.close()
        return {"state": state, "metrics": metrics, "model": model}

    def export(self, model, state: dict, metrics: dict | None) -> None:
        """The trained model as a model file at ``tc.export``, its meta holding the training
        config, iterations, epochs, wall time and (when evaluated) the val metrics."""
        from ..model import save_model_file

        tc = self.tc
        meta = {
            "train_config": tc.to_dict(),
            "iterations": state["iter"],
            "epochs": state["epoch"],
            "wall_seconds": state["wall"],
        }
        if metrics is not None:
            meta["val_mAP"] = metrics["mAP"]
            meta["val_AP_class"] = metrics["AP_class"]
            meta["val_frames"] = metrics["num_frames"]
        os.makedirs(os.path.dirname(os.path.abspath(tc.export)), exist_ok=True)
        save_model_file(tc.export, model, self.cfg, meta=meta)
        print(f"model file written: {tc.export}")


@dataclass
class Loop:
    """What one :meth:`Trainer.run` works on: the model (and its DDP wrapper), optimizer, data,
    schedule length, the checkpointed loop ``state`` and the progress / log bookkeeping."""

    model: torch.nn.Module
    ddp: torch.nn.Module
    opt: torch.optim.Optimizer
    train: FrameDataset | ConcatFrames
    val: FrameDataset | ConcatFrames | None
    collate: TrainCollate
    total: int  # iterations of the whole run
    state: dict  # iter, epoch, iter_in_epoch, wall: what a checkpoint carries
    bar: tqdm
    last_ckpt: float  # time of the last checkpoint
    t_start: float  # start time, less the wall time of earlier (resumed) runs
    t_log: float  # time of the last train log record
    acc: dict = field(default_factory=dict)  # loss sums since the last log record
    acc_n: int = 0
