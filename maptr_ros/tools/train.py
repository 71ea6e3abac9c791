"""``maptr-train``: train MapTRv2 on the synthetic world or nuScenes.

Single process: ``maptr-train --out runs/x ...``; several processes / GPUs:
``torchrun --nproc_per_node 2 -m maptr_ros.tools.train --out runs/x ...`` (gloo on CPU, nccl on
CUDA). Re-running the same command with the same ``--out`` resumes from ``<out>/last.pt``
(``--resume never`` starts over, ``--resume PATH`` resumes from a given checkpoint).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import os
import sys

from maptr_ros.cli_errors import ToolError, cli_main
from maptr_ros.model.checkpoint import read_model_file
from maptr_ros.model.config import ModelConfig
from maptr_ros.train.losses import LossConfig
from maptr_ros.train.sources import SOURCES, WORLDS, DataConfig
from maptr_ros.train.trainer import OptimConfig, TrainConfig, Trainer

MODEL_FIELDS = tuple(f.name for f in dataclasses.fields(ModelConfig))


def _value(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def build_parser() -> argparse.ArgumentParser:
    d, o, t = DataConfig(), OptimConfig(), TrainConfig()
    p = argparse.ArgumentParser(
        prog="maptr-train", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", default=t.out_dir, help="run directory (log, checkpoints, curves)")
    p.add_argument("--model", default=t.model, help="model config name (tiny, r18_realtime, r50_nusc, ...)")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a model config field, e.g. --set num_layers=2 (repeatable)",
    )
    g = p.add_argument_group("ablations")
    g.add_argument(
        "--perm", choices=("v2", "fixed"), default="v2", help="permutation-equivalent GT (v2) or fixed order"
    )
    g.add_argument(
        "--self-attn", choices=("decoupled", "inter", "vanilla"), help="decoder self-attention mode"
    )
    g.add_argument("--no-one2many", action="store_true", help="drop the one-to-many query group")
    g.add_argument("--k-one2many", type=int, help="GT repeats K of the one-to-many group")
    g.add_argument("--num-one2many", type=int, help="one-to-many queries T")
    g.add_argument("--no-depth-loss", action="store_true")
    g.add_argument("--no-bev-seg", action="store_true", help="no BEV segmentation head / loss")
    g.add_argument("--no-pv-seg", action="store_true", help="no PV segmentation head / loss")
    g.add_argument("--last-layer-loss-only", action="store_true", help="no auxiliary decoder-layer losses")
    g = p.add_argument_group("data")
    g.add_argument("--dataset", choices=SOURCES, default=d.source)
    g.add_argument("--train-scenes", type=int, default=d.train_scenes)
    g.add_argument("--train-frames-per-scene", type=int, default=d.train_frames_per_scene)
    g.add_argument("--val-scenes", type=int, default=d.val_scenes)
    g.add_argument("--val-frames-per-scene", type=int, default=d.val_frames_per_scene)
    g.add_argument("--data-seed", type=int, default=d.seed)
    g.add_argument(
        "--world",
        choices=WORLDS,
        default=d.world,
        help="synthetic world: fixed (one rig and paint) or randomised (per scene appearance, rig, "
        "camera effects)",
    )
    g.add_argument(
        "--mix-fixed-scenes",
        type=int,
        default=d.mix_fixed_scenes,
        metavar="N",
        help="with --world randomised: N scenes of the fixed world join the training split",
    )
    g.add_argument("--dataroot", default=d.dataroot, help="nuScenes directory")
    g.add_argument("--version", default=d.version, help="nuScenes version")
    g.add_argument("--cache-root", default=d.cache_root, help="where prepared frames are cached")
    g.add_argument("--cache-workers", type=int, default=d.cache_workers, help="processes preparing the cache")
    g.add_argument("--no-augment", action="store_true", help="no photometric jitter")
    g = p.add_argument_group("optimisation")
    g.add_argument("--epochs", type=int, default=t.epochs)
    g.add_argument(
        "--max-iters", type=int, default=t.max_iters, help="stop after N iterations (0: all epochs)"
    )
    g.add_argument("--batch-size", type=int, default=t.batch_size, help="per process")
    g.add_argument("--lr", type=float, default=o.lr)
    g.add_argument("--weight-decay", type=float, default=o.weight_decay)
    g.add_argument("--backbone-lr-mult", type=float, default=o.backbone_lr_mult)
    g.add_argument("--warmup-iters", type=int, default=o.warmup_iters)
    g.add_argument("--warmup-ratio", type=float, default=o.warmup_ratio)
    g.add_argument("--min-lr-ratio", type=float, default=o.min_lr_ratio)
    g.add_argument("--grad-clip", type=float, default=o.grad_clip)
    g.add_argument("--bf16", action="store_true", help="bf16 autocast for the forward pass")
    g.add_argument("--device", default=t.device)
    g.add_argument("--threads", type=int, default=t.threads, help="torch threads (0: default)")
    g.add_argument("--seed", type=int, default=t.seed)
    g = p.add_argument_group("evaluation, checkpoints, output")
    g.add_argument("--eval-every", type=float, default=t.eval_every, help="epochs between quick evaluations")
    g.add_argument("--eval-frames", type=int, default=t.eval_frames, help="frames of a quick evaluation")
    g.add_argument("--no-final-eval", action="store_true")
    g.add_argument("--ckpt-minutes", type=float, default=t.ckpt_minutes)
    g.add_argument("--log-every", type=int, default=t.log_every)
    g.add_argument("--export", default="", help="write the final model file here")
    g.add_argument(
        "--init",
        default="",
        metavar="MODEL_FILE",
        help="start from this model file's weights (fine-tuning, e.g. an imported "
        "official checkpoint); the optimizer and schedule start fresh",
    )
    g.add_argument(
        "--resume", default="auto", help="auto (default: <out>/last.pt if present), never, or PATH"
    )
    g.add_argument("--no-progress", action="store_true")
    return p


def config_from_args(a: argparse.Namespace) -> TrainConfig:
    overrides = {}
    for item in a.set:
        if "=" not in item:
            raise ToolError(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        if k.strip() not in MODEL_FIELDS:
            raise ToolError(
                f"--set {k.strip()}: no such model config field (fields: {', '.join(MODEL_FIELDS)})"
            )
        overrides[k.strip()] = _value(v.strip())
    if a.self_attn:
        overrides["self_attn_mode"] = a.self_attn
    if a.no_one2many:
        overrides["one2many"] = False
    if a.k_one2many is not None:
        overrides["k_one2many"] = a.k_one2many
    if a.num_one2many is not None:
        overrides["num_vec_one2many"] = a.num_one2many
    if a.no_bev_seg:
        overrides["bev_seg"] = False
    if a.no_pv_seg:
        overrides["pv_seg"] = False
    data = DataConfig(
        source=a.dataset,
        train_scenes=a.train_scenes,
        train_frames_per_scene=a.train_frames_per_scene,
        val_scenes=a.val_scenes,
        val_frames_per_scene=a.val_frames_per_scene,
        seed=a.data_seed,
        world=a.world,
        mix_fixed_scenes=a.mix_fixed_scenes,
        dataroot=a.dataroot,
        version=a.version,
        cache_root=a.cache_root,
        cache_workers=a.cache_workers,
    )
    optim = OptimConfig(
        lr=a.lr,
        weight_decay=a.weight_decay,
        backbone_lr_mult=a.backbone_lr_mult,
        warmup_iters=a.warmup_iters,
        warmup_ratio=a.warmup_ratio,
        min_lr_ratio=a.min_lr_ratio,
        grad_clip=a.grad_clip,
    )
    loss = LossConfig(
        depth=not a.no_depth_loss,
        bev_seg=not a.no_bev_seg,
        pv_seg=not a.no_pv_seg,
        aux_layers=not a.last_layer_loss_only,
    )
    return TrainConfig(
        out_dir=a.out,
        model=a.model,
        model_overrides=overrides,
        data=data,
        optim=optim,
        loss=loss,
        perm_mode=a.perm,
        epochs=a.epochs,
        max_iters=a.max_iters,
        batch_size=a.batch_size,
        augment=not a.no_augment,
        bf16=a.bf16,
        device=a.device,
        threads=a.threads,
        seed=a.seed,
        eval_every=a.eval_every,
        eval_frames=a.eval_frames,
        final_eval=not a.no_final_eval,
        ckpt_minutes=a.ckpt_minutes,
        log_every=a.log_every,
        export=a.export,
        init=a.init,
        progress=not a.no_progress,
    )


@cli_main("maptr-train")
def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    if a.world != "fixed" and a.dataset != "synthetic":
        raise ToolError(f"--world {a.world} is a synthetic world; --dataset {a.dataset} has none")
    if a.mix_fixed_scenes and a.world == "fixed":
        raise ToolError(
            "--mix-fixed-scenes mixes fixed-world scenes into --world randomised; the world is fixed"
        )
    if a.mix_fixed_scenes < 0:
        raise ToolError(f"--mix-fixed-scenes {a.mix_fixed_scenes}: expected a count >= 0")
    tc = config_from_args(a)
    try:
        tc.model_config()
    except (KeyError, ValueError, TypeError) as e:
        raise ToolError(f"bad model configuration: {e.args[0] if isinstance(e, KeyError) else e}") from None
    print("maptr-train " + " ".join(sys.argv[1:] if argv is None else argv), flush=True)
    if a.init:
        if not os.path.isfile(a.init):
            raise ToolError(f"--init {a.init}: no such model file")
        read_model_file(a.init)  # refuse a bad file now, not after the data is prepared
    resume = None if a.resume == "never" else a.resume
    if resume not in (None, "auto") and not os.path.exists(resume):
        raise ToolError(f"{resume}: no such checkpoint")
    Trainer(tc).run(resume=resume)
    return 0


if __name__ == "__main__":
    sys.exit(main())
