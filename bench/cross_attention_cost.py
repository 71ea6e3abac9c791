"""Time and memory per frame of the four cross-attention kinds, side by side in one run.

    .venv/bin/python bench/cross_attention_cost.py [--family tiny r50_nusc] [--threads 2]
        [--repeats 5] [--train]

For each config family the BEV (``<family>``), PV (``<family>_pv``), hybrid (``<family>_hybrid``)
and BEV-free (``<family>_bevfree``) models run on the nuScenes rig (six random images at the
config's input size, batch 1, fp32, eval mode): the whole network, then the part after the
image neck (PV-to-BEV + decoder + heads, the part the kinds change). Each model runs in a forked
process; memory is the growth of the process's peak resident set over the first frame
(``ru_maxrss``, weights excluded), GFLOP counted by ``torch.utils.flop_counter`` (matmuls and
convolutions; the deformable sampling's ``grid_sample`` is memory-bound and not counted), time
the median of the next ``--repeats`` frames. ``--train``
measures a training step (forward + backward, one-to-one queries) instead. Numbers are printed,
not asserted.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import numpy as np
import torch
from machine import print_machine

from maptr_ros.testing.forked import run_forked

KINDS = (("BEV", ""), ("PV", "_pv"), ("hybrid", "_hybrid"), ("BEV-free", "_bevfree"))


def _inputs(cfg):
    from maptr_ros.data.rig import nuscenes_rig
    from maptr_ros.model.preprocess import collate, preprocess_sample

    rig = nuscenes_rig()
    g = np.random.default_rng(0)
    w, h = cfg.input_size
    images = [g.integers(0, 255, (h, w, 3), dtype=np.uint8) for _ in rig.cam_names]
    calib = rig.scaled(w / rig.width).calib()
    return collate([preprocess_sample(images, calib, cfg)])


def _measure(name, threads, repeats, train, queue):
    torch.set_num_threads(threads)
    from maptr_ros.model import build_model, get_config

    cfg = get_config(name, one2many=False) if train else get_config(name)
    model = build_model(cfg).train(train)
    batch = _inputs(cfg)
    n_params = sum(p.numel() for p in model.parameters())
    neck_time = []

    def frame():
        t0 = time.perf_counter()
        if train:
            out = model(**batch)
            (out["cls"].sum() + out["pts"].sum()).backward()
            model.zero_grad(set_to_none=True)
            return time.perf_counter() - t0, None
        with torch.inference_mode():
            feats = model.extract_img_feat(batch["img"])
            t1 = time.perf_counter()
            bev = depth = cams = None
            args = (batch["intrinsics"], batch["cam2ego"], batch["lidar2ego"], batch["img_aug"])
            hw = batch["img"].shape[-2:]
            if model.lss is not None:
                bev, depth = model.lss(feats, hw, *args)
            if cfg.cross_attn != "bev":
                cams = model.camera_context(feats, hw, *args)
            model._decode_all(feats, bev, depth, False, cams)
        t2 = time.perf_counter()
        return t2 - t0, t2 - t1

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    frame()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - base
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        frame()
    gflop = counter.get_total_flops() / 1e9
    times = []
    for _ in range(repeats):
        total, head = frame()
        times.append(total)
        neck_time.append(head)
    head = statistics.median(neck_time) if not train else None
    queue.put((n_params / 1e6, peak / 1024.0, gflop, statistics.median(times), head))


def measure(name, threads, repeats, train):
    """(M params, peak MB, GFLOP, seconds per frame, seconds after the neck) in a fresh forked process."""
    return run_forked(_measure, name, threads, repeats, train)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", nargs="+", default=["tiny", "r50_nusc"])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--train", action="store_true", help="a training step instead of inference")
    args = ap.parse_args(argv)
    print_machine()
    what = "training step" if args.train else "inference frame"
    print(f"per {what}, batch 1, 6 cameras, fp32, {args.threads} threads, median of {args.repeats}")
    head = "" if args.train else " after the neck |"
    print(f"| config | kind | params (M) | peak memory (MB) | GFLOP | time per frame |{head}")
    print("|---|---|---|---|---|---|" + ("" if args.train else "---|"))
    for family in args.family:
        for kind, suffix in KINDS:
            name = family + suffix
            params, mem, gflop, total, after = measure(name, args.threads, args.repeats, args.train)
            tail = "" if args.train else f" {after * 1000:.0f} ms |"
            row = f"| `{name}` | {kind} | {params:.1f} | {mem:.0f} | {gflop:.1f} | {total * 1000:.0f} ms |{tail}"
            print(row, flush=True)


if __name__ == "__main__":
    main()
