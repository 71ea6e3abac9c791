"""Accuracy of the fast routes: mAP on frames of the synthetic val split, each route against torch
fp32, with the shipped ``tiny`` weights (or another model file).

    .venv/bin/python bench/route_accuracy.py [--routes torch:bf16mixed openvino:int8 ...]
        [--scenes 50] [--frames-per-scene 2] [--threads 2] [--max-drop 1.0]

Every route (``backend:precision``, :mod:`maptr_ros.engines.names`) runs the same frames one at
a time through its engine (what the node runs), the official Chamfer AP scores it, and the route
passes when its mAP lies within ``--max-drop`` mAP points (percent) of torch fp32's. The default
set: 50 scenes x 2 frames = 100 frames of the world the shipped weights were trained on
(``randomised``), seed 0. Exits 1 when a route misses. Printed, not a test: it takes minutes.
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
import time

import torch
from machine import print_machine

DEFAULT_ROUTES = (
    "torch:bf16",
    "torch:bf16all",
    "torch:bf16mixed",
    "torch_compile:fp32",
    "torch_compile:bf16mixed",
    "onnxruntime:fp32",
    "openvino:fp32",
    "openvino:bf16all",
    "openvino:int8",
)


def parse_route(text: str) -> tuple[str, str]:
    """``backend:precision`` -> (backend, precision), checked against the route names."""
    from maptr_ros.engines.names import check_route

    backend, _, precision = text.partition(":")
    precision = precision or "fp32"
    try:
        check_route(backend, precision)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return backend, precision


def val_frames(cfg, args):
    """The val split's frames as the trainer caches them -> FrameDataset."""
    from maptr_ros.train.datasets import FrameDataset, build_cache
    from maptr_ros.train.sources import DataConfig, cache_dir_for, open_split

    data = DataConfig(
        val_scenes=args.scenes,
        val_frames_per_scene=args.frames_per_scene,
        seed=args.seed,
        world=args.world,
        cache_root=args.cache_root,
    )
    samples, source = open_split(data, "val", cfg)
    return FrameDataset(build_cache(samples, cfg, cache_dir_for(data, "val", cfg), source, desc="val frames"))


def route_map(engine, dataset, cfg) -> float:
    """mAP (percent) of ``engine`` on ``dataset``."""
    from maptr_ros.train.eval_model import predict_frames_engine
    from maptr_ros.train.evaluation import score

    preds, gts = predict_frames_engine(engine, dataset, cfg, progress=False)
    return 100 * score(preds, gts, cfg)["mAP"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model-file", default="", help="default: the shipped tiny weights")
    ap.add_argument("--routes", nargs="+", type=parse_route, default=[parse_route(r) for r in DEFAULT_ROUTES])
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--frames-per-scene", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--world", default="randomised", choices=("fixed", "randomised"))
    ap.add_argument("--cache-root", default="runs/cache")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-drop", type=float, default=1.0, help="mAP points (percent) a route may differ by")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print_machine(n=1024, trials=3)

    from maptr_ros.engines import EngineUnavailableError, build_engine
    from maptr_ros.model import DEFAULT_MODEL_FILE, load_model_file

    path = args.model_file or str(DEFAULT_MODEL_FILE)
    model, cfg, _ = load_model_file(path)
    dataset = val_frames(cfg, args)
    print(
        f"{cfg.name} ({path.rsplit('/', 1)[-1]}): {len(dataset)} val frames ({args.world} world, seed {args.seed})"
    )
    failed = 0
    with tempfile.TemporaryDirectory(prefix="maptr_routes_") as tmp:
        import os

        os.environ["MAPTR_ENGINE_CACHE"] = tmp  # exports and int8 files of this run only
        t = time.perf_counter()
        fp32 = build_engine("torch", copy.deepcopy(model), cfg, precision="fp32", model_file=path)
        ref = route_map(fp32, dataset, cfg)
        print(
            f"  {'torch':14s} {'fp32':10s} mAP {ref:5.2f}  (reference, {time.perf_counter() - t:.0f} s)",
            flush=True,
        )
        for backend, precision in args.routes:
            t = time.perf_counter()
            try:
                engine = build_engine(  # the torch engines prepare their model in place: a copy each
                    backend, copy.deepcopy(model), cfg, precision=precision, model_file=path, log=print
                )
            except EngineUnavailableError as e:
                print(f"  {backend:14s} {precision:10s} unavailable: {e}")
                continue
            value = route_map(engine, dataset, cfg)
            ok = abs(value - ref) <= args.max_drop
            failed += not ok
            print(
                f"  {backend:14s} {precision:10s} mAP {value:5.2f}  {value - ref:+5.2f} vs torch fp32  "
                f"{'ok ' if ok else 'OUT'} (within {args.max_drop:g}; {time.perf_counter() - t:.0f} s)",
                flush=True,
            )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
