"""``maptr-eval-model MODEL_FILE``: run a model file over a dataset split, write the official
results JSON (and the matching GT JSON, so ``maptr-eval --gt --pred`` can score it), the metrics,
a per-class x threshold table, and BEV pictures of a few samples."""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import torch

from ..cli_errors import ToolError, cli_main
from ..vocabulary import DEFAULT_SCORE_THRESHOLD
from .datasets import FrameDataset, build_cache
from .evaluation import format_table, predict_frames, score
from .sources import SOURCES, DataConfig, cache_dir_for, open_split


def build_parser() -> argparse.ArgumentParser:
    d = DataConfig()
    p = argparse.ArgumentParser(prog="maptr-eval-model", description=__doc__)
    p.add_argument("model_file", help="model file (save_model_file format); 'default' = the shipped weights")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--dataset", choices=SOURCES, default="synthetic")
    p.add_argument("--split", default="val")
    p.add_argument("--scenes", type=int, default=d.val_scenes, help="synthetic: number of scenes")
    p.add_argument("--frames-per-scene", type=int, default=d.val_frames_per_scene, help="synthetic")
    p.add_argument("--data-seed", type=int, default=d.seed)
    p.add_argument("--dataroot", default="", help="nuScenes directory")
    p.add_argument("--version", default=d.version, help="nuScenes version")
    p.add_argument("--cache-root", default=d.cache_root)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--device", default="cpu")
    p.add_argument("--bf16", action="store_true")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--pictures", type=int, default=4, help="BEV PNGs of this many samples")
    p.add_argument(
        "--score-threshold", type=float, default=DEFAULT_SCORE_THRESHOLD, help="for the pictures only"
    )
    return p


def save_pictures(out_dir: str, preds: dict, gts: dict, cfg, count: int, thr: float) -> list:
    """BEV pictures (GT vs predictions) of ``count`` evenly spread samples, if the viz module exists."""
    from ..elements import MapElement

    try:
        from ..viz import bev as viz_bev
    except ImportError:
        return []
    tokens = list(gts)
    if not tokens or count <= 0:
        return []
    paths = []
    for k in np.linspace(0, len(tokens) - 1, min(count, len(tokens))).round().astype(int):
        tok = tokens[k]
        path = os.path.join(out_dir, f"bev_{k:04d}.png")
        names = list(cfg.class_names)  # the pictures take MapElements (metric tuples -> elements)
        viz_bev.save_bev_png(
            path,
            [MapElement.make(c, p, 1.0, names) for c, p in gts[tok]],
            [MapElement.make(c, p, s, names) for c, s, p in preds[tok]],
            class_names=list(cfg.class_names),
            title=tok,
            score_threshold=thr,
            pc_range=cfg.pc_range,
        )
        paths.append(path)
    return paths


@cli_main("maptr-eval-model")
def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    from ..eval.formats import write_gt_json, write_results_json
    from ..model import DEFAULT_MODEL_FILE, load_model_file

    if a.threads > 0:
        torch.set_num_threads(a.threads)
    path = str(DEFAULT_MODEL_FILE) if a.model_file == "default" else a.model_file
    if not os.path.exists(path):
        raise ToolError(f"{path}: no such model file")
    model, cfg, meta = load_model_file(path, map_location=a.device)
    model.to(a.device).eval()
    data = DataConfig(
        source=a.dataset,
        val_scenes=a.scenes,
        val_frames_per_scene=a.frames_per_scene,
        train_scenes=a.scenes,
        train_frames_per_scene=a.frames_per_scene,
        seed=a.data_seed,
        dataroot=a.dataroot,
        version=a.version,
        cache_root=a.cache_root,
    )
    samples, source = open_split(data, a.split, cfg)
    cache = build_cache(
        samples, cfg, cache_dir_for(data, a.split, cfg), source, desc=f"caching {a.split} frames"
    )
    ds = FrameDataset(cache)
    preds, gts = predict_frames(model, ds, cfg, a.batch_size, a.device, a.bf16)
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
            "model_file": os.path.abspath(path),
            "model": cfg.name,
        },
    )
    write_gt_json(os.path.join(a.out, "gt.json"), [(t, g) for t, g in gts.items()], names)
    metrics = score(preds, gts, cfg)
    metrics["num_frames"] = len(ds)
    metrics["model_file"] = os.path.abspath(path)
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
