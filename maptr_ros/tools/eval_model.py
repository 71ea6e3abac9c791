"""``maptr-eval-model MODEL_FILE``: run a model file over a dataset split, write the official
results JSON (and the matching GT JSON, so ``maptr-eval --gt --pred`` can score it), the metrics,
a per-class x threshold table, and BEV pictures of a few samples.

Synthetic data: ``--world fixed`` (the original world) or ``randomised``, ``--split``
train, val or holdout (in the randomised world the style holdout: appearances and a rig never
trained on). ``--backend``: ``torch`` (default) runs the model file in PyTorch exactly as the
trainer's evaluation does (batched; the same mAP as the training log); ``onnxruntime``,
``openvino`` and ``tensorrt`` run the engine the node builds for that backend (``MapPipeline``,
one frame at a time, its exported graph cached per model file)."""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch

from maptr_ros.cli_errors import ToolError, cli_main
from maptr_ros.engines.names import BACKENDS, PRECISIONS
from maptr_ros.portable_path import portable_path
from maptr_ros.train.datasets import FrameDataset, build_cache
from maptr_ros.train.eval_model import SPLITS, predict_frames_engine, save_pictures
from maptr_ros.train.evaluation import format_table, predict_frames, score
from maptr_ros.train.sources import SOURCES, WORLDS, DataConfig, cache_dir_for, open_split
from maptr_ros.vocabulary import DEFAULT_SCORE_THRESHOLD


def build_parser() -> argparse.ArgumentParser:
    d = DataConfig()
    p = argparse.ArgumentParser(prog="maptr-eval-model", description=__doc__)
    p.add_argument("model_file", help="model file (save_model_file format); 'default' = the shipped weights")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--dataset", choices=SOURCES, default="synthetic")
    p.add_argument(
        "--split",
        default="val",
        help=f"synthetic: one of {', '.join(SPLITS)} (holdout: the style holdout of --world randomised); "
        "nuScenes: its split names",
    )
    p.add_argument(
        "--world", choices=WORLDS, default=d.world, help="synthetic world: fixed (original) or randomised"
    )
    p.add_argument("--scenes", type=int, default=d.val_scenes, help="synthetic: number of scenes")
    p.add_argument("--frames-per-scene", type=int, default=d.val_frames_per_scene, help="synthetic")
    p.add_argument("--data-seed", type=int, default=d.seed)
    p.add_argument("--dataroot", default="", help="nuScenes directory")
    p.add_argument("--version", default=d.version, help="nuScenes version")
    p.add_argument("--cache-root", default=d.cache_root)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--device", default="cpu")
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="torch",
        help="what runs the network: torch (the model file in PyTorch, batched) or the node's engine",
    )
    p.add_argument("--precision", choices=PRECISIONS, default="fp32", help="as the node's parameter")
    p.add_argument("--bf16", action="store_true", help="short for --precision bf16all (bf16 autocast)")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--pictures", type=int, default=4, help="BEV PNGs of this many samples")
    p.add_argument(
        "--score-threshold", type=float, default=DEFAULT_SCORE_THRESHOLD, help="for the pictures only"
    )
    return p


@cli_main("maptr-eval-model")
def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    if a.dataset == "synthetic" and a.split not in SPLITS:
        raise ToolError(f"--split {a.split}: the synthetic world has the splits {', '.join(SPLITS)}")
    if a.world != "fixed" and a.dataset != "synthetic":
        raise ToolError(f"--world {a.world} is a synthetic world; --dataset {a.dataset} has none")
    precision = "bf16all" if a.bf16 else a.precision
    from maptr_ros.eval.formats import write_gt_json, write_results_json
    from maptr_ros.model import DEFAULT_MODEL_FILE, load_model_file

    if a.threads > 0:
        torch.set_num_threads(a.threads)
    path = str(DEFAULT_MODEL_FILE) if a.model_file == "default" else a.model_file
    if not os.path.exists(path):
        raise ToolError(f"{path}: no such model file")
    model, cfg, meta = load_model_file(path, map_location=a.device)
    model.to(a.device).eval()
    engine = None
    if a.backend != "torch" or precision not in ("fp32", "bf16all"):
        from maptr_ros.engines import EngineUnavailableError
        from maptr_ros.pipeline import MapPipeline

        try:
            engine = MapPipeline(path, device=a.device, precision=precision, backend=a.backend).engine
        except (EngineUnavailableError, ValueError, RuntimeError) as e:
            raise ToolError(f"--backend {a.backend} --precision {precision}: {e}") from None
    data = DataConfig(
        source=a.dataset,
        val_scenes=a.scenes,
        val_frames_per_scene=a.frames_per_scene,
        train_scenes=a.scenes,
        train_frames_per_scene=a.frames_per_scene,
        seed=a.data_seed,
        world=a.world,
        dataroot=a.dataroot,
        version=a.version,
        cache_root=a.cache_root,
    )
    samples, source = open_split(data, a.split, cfg)
    cache = build_cache(
        samples, cfg, cache_dir_for(data, a.split, cfg), source, desc=f"caching {a.split} frames"
    )
    ds = FrameDataset(cache)
    if engine is None:  # torch fp32 / bf16 autocast: the trainer's own evaluation
        preds, gts = predict_frames(model, ds, cfg, a.batch_size, a.device, precision == "bf16all")
    else:
        preds, gts = predict_frames_engine(engine, ds, cfg, a.device)
    os.makedirs(a.out, exist_ok=True)
    names = list(cfg.class_names)
    write_results_json(
        os.path.join(a.out, "results.json"),
        preds,
        names,
        meta={
            "use_camera": True,
            "use_lidar": False,
            "use_radar": False,
            "use_map": False,
            "use_external": False,
            "model_file": portable_path(path),
            "model": cfg.name,
            "backend": a.backend,
            "precision": precision,
        },
    )
    write_gt_json(os.path.join(a.out, "gt.json"), [(t, g) for t, g in gts.items()], names)
    metrics = score(preds, gts, cfg)
    metrics["num_frames"] = len(ds)
    metrics["model_file"] = portable_path(path)
    metrics["backend"], metrics["precision"] = a.backend, precision
    metrics["data"] = {**source, "world": a.world} if a.dataset == "synthetic" else source
    with open(os.path.join(a.out, "metrics.json"), "w") as f:
        json.dump(metrics, f, indent=1)
    table = format_table(metrics)
    with open(os.path.join(a.out, "metrics.md"), "w") as f:
        f.write(table + "\n")
    print(table)
    pics = save_pictures(a.out, preds, gts, cfg, a.pictures, a.score_threshold)
    print(f"{len(ds)} frames; results: {os.path.join(a.out, 'results.json')}; {len(pics)} pictures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
