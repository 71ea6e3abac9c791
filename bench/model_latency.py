"""Per-stage inference latency of MapTRv2 configs on this machine (6 cameras, batch 1).

    .venv/bin/python bench/model_latency.py [--configs tiny r18_realtime r50_nusc] [--runs 5]
        [--threads 2] [--precisions fp32 bf16 bf16all] [--backends torch onnxruntime openvino]

Stages: backbone+neck, PV-to-BEV (LSS), map decoder, decode (top-k + metres). Each number is the
median over ``--runs`` after one warm-up. The machine's measured matmul throughput (fp32 and bf16)
is printed in the same run so timings can be compared across machines. Models are prepared as
``MapPipeline`` prepares them (``prepare_for_inference``: BatchNorm folded, channels-last
convolutions, matrix weights stored in bf16 where autocast reaches) unless ``--no-prepare``.
Then every backend of ``--backends`` side by side on the same batch (``maptr_ros.engines``: the
exported ONNX graph in ONNX Runtime fp32 and OpenVINO fp32 / bf16 / bf16all): the whole network
per frame, its ratio to torch fp32 and to the matmul peak, and its outputs against torch fp32
(``maptr_ros.engines.check``: top-k ranking, score and point differences, within the fp32 or bf16
tolerance). Numbers are printed, not asserted.
Targets on 2 CPU cores: r18_realtime <= 50 ms, tiny <= 15 ms, r50_nusc <= 0.5 s per 6-camera frame.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import statistics
import tempfile
import time
from pathlib import Path

import torch
from machine import print_machine

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.model import build_model, decode, get_config
from maptr_ros.model.fuse import prepare_for_inference


@torch.no_grad()
def count_gflop(model, batch) -> float:
    """GFLOP of one inference (convolutions, matmuls, attention: what FlopCounterMode counts)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        model(**batch)
    return counter.get_total_flops() / 1e9


def example_batch(cfg, n_cams=6):
    """Random images at the config's padded size with the nuScenes rig geometry (nominal K)."""
    rig = nuscenes_rig()
    w, h = cfg.padded_size
    s = cfg.img_scale
    return {
        "img": torch.randn(1, n_cams, 3, h, w),
        "intrinsics": torch.tensor(rig.intrinsics[None, :n_cams], dtype=torch.float32),
        "cam2ego": torch.tensor(rig.cam2ego[None, :n_cams], dtype=torch.float32),
        "lidar2ego": torch.tensor(rig.lidar2ego[None], dtype=torch.float32),
        "img_aug": torch.diag(torch.tensor([s, s, 1.0, 1.0])).expand(1, n_cams, 4, 4).clone(),
    }


@torch.no_grad()
def time_stages(model, batch, precision: str):
    """One inference, split into stages; returns {stage: seconds}."""
    cfg = model.cfg
    low = precision in ("bf16", "bf16all")
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if low else contextlib.nullcontext()
    times = {}
    with ctx:
        t0 = time.perf_counter()
        feats = model.extract_img_feat(batch["img"])
        t1 = time.perf_counter()
        with model.head_precision():
            bev, _ = model.lss(
                feats,
                batch["img"].shape[-2:],
                batch["intrinsics"],
                batch["cam2ego"],
                batch["lidar2ego"],
                batch["img_aug"],
            )
            t2 = time.perf_counter()
            cls, pts = model.decode_queries(bev, cfg.num_vec_one2one, None)
        t3 = time.perf_counter()
    decode(cls[-1], pts[-1], cfg)
    t4 = time.perf_counter()
    times.update(
        {
            "backbone+neck": t1 - t0,
            "pv_to_bev": t2 - t1,
            "decoder": t3 - t2,
            "decode": t4 - t3,
            "total": t4 - t0,
        }
    )
    return times


def time_engine(engine, batch, runs: int) -> list[float]:
    """Seconds per call of ``engine(batch)`` after one warm-up."""
    engine(batch)
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        engine(batch)
        out.append(time.perf_counter() - t)
    return out


def engine_rows(name, base, cfg, batch, args, peak, gflop, tmp: Path) -> list[tuple]:
    """(backend, precision, median s, min s, comparison, within tolerance) per engine."""
    from maptr_ros.engines import EngineUnavailableError, build_engine
    from maptr_ros.engines.check import TOLERANCES, compare_outputs
    from maptr_ros.engines.export import export_onnx

    ref = build_engine("torch", copy.deepcopy(base), cfg, precision="fp32")(batch)
    onnx_path = None
    rows = []
    plan = [("torch", p) for p in args.precisions]
    plan += [("onnxruntime", "fp32")] if "onnxruntime" in args.backends else []
    plan += [("openvino", p) for p in args.openvino_precisions] if "openvino" in args.backends else []
    for backend, precision in plan:
        if backend == "torch" and "torch" not in args.backends:
            continue
        engine_file = None
        if backend != "torch":
            if onnx_path is None:
                t = time.perf_counter()
                onnx_path = export_onnx(base, cfg, tmp / f"{name}.onnx")
                print(f"{name}: exported to ONNX in {time.perf_counter() - t:.1f} s", flush=True)
            engine_file = onnx_path
        try:
            engine = build_engine(
                backend, copy.deepcopy(base), cfg, precision=precision, engine_file=engine_file
            )
        except EngineUnavailableError as e:
            print(f"{name} {backend} {precision}: unavailable: {e}")
            continue
        times = time_engine(engine, batch, args.runs)
        tol = TOLERANCES["fp32" if precision == "fp32" else "bf16"]
        comp = compare_outputs(ref, engine(batch), cfg, tie=tol.tie)
        rows.append((backend, precision, statistics.median(times), min(times), comp, comp.within(tol)))
        del engine
    return rows


def print_engine_rows(name, rows, peak, gflop) -> None:
    base = next((r[2] for r in rows if r[:2] == ("torch", "fp32")), None)
    print(
        f"\n{name}: all backends, whole network per frame (ms median [min]); x = speed-up over torch "
        "fp32; peak = counted GFLOP / time vs the matmul peak of its precision; accuracy vs torch fp32"
    )
    for backend, precision, med, low, comp, ok in rows:
        ref = peak["fp32" if precision == "fp32" else "bf16"]
        speed = f"{base / med:5.2f}x" if base else "   - "
        print(
            f"  {backend:12s} {precision:8s} {med * 1e3:8.1f} [{low * 1e3:7.1f}]  {speed}  "
            f"{gflop / med / ref:4.0%} of peak   {'ok ' if ok else 'OUT'} {comp.summary()}",
            flush=True,
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", nargs="+", default=["tiny", "r18_realtime", "r50_nusc"])
    ap.add_argument(
        "--precisions",
        nargs="+",
        default=["fp32", "bf16", "bf16all"],
        help="fp32; bf16 = autocast on backbone+neck, head in float32 (the official "
        "mixed-precision policy); bf16all = autocast everywhere",
    )
    ap.add_argument(
        "--backends",
        nargs="+",
        default=["torch", "onnxruntime", "openvino"],
        choices=["torch", "onnxruntime", "openvino"],
        help="engines compared side by side (torch at --precisions, onnxruntime fp32, openvino at "
        "--openvino-precisions)",
    )
    ap.add_argument("--openvino-precisions", nargs="+", default=["fp32", "bf16", "bf16all"])
    ap.add_argument("--no-stages", action="store_true", help="skip the per-stage torch table")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--no-prepare",
        action="store_true",
        help="time the plain model (default: BN folded, channels-last convs, "
        "matrix weights stored in bf16 where autocast reaches)",
    )
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(
        f"torch {torch.__version__}, {args.threads} threads, "
        f"{'plain model' if args.no_prepare else 'prepare_for_inference'}; "
        "bf16: backbone+neck only (official force_fp32 head), bf16all: whole model"
    )
    peak = print_machine()
    stages = ("backbone+neck", "pv_to_bev", "decoder", "decode", "total")
    print(
        f"\n{'config':14s} {'prec':8s} "
        + " ".join(f"{s:>14s}" for s in stages)
        + "   effective   (ms: median of runs, then [min] - the min shows the idle-machine "
        "speed when other processes share the cores; effective = counted GFLOP / total time, "
        "and its ratio to the matmul throughput above: fp32 matmul for fp32, bf16 otherwise)"
    )
    for name in args.configs:
        cfg = get_config(name)
        base = build_model(cfg).eval()
        batch = example_batch(cfg)
        gflop = count_gflop(base, batch)
        print(f"{name}: {gflop:.1f} GFLOP per 6-camera frame (convolutions, matmuls, attention)")
        for precision in [] if args.no_stages else args.precisions:
            model = copy.deepcopy(base)
            model.head_autocast = precision == "bf16all"
            if not args.no_prepare:
                low = torch.bfloat16 if precision in ("bf16", "bf16all") else None
                prepare_for_inference(model, autocast_dtype=low)
            time_stages(model, batch, precision)  # warm-up
            runs = [time_stages(model, batch, precision) for _ in range(args.runs)]
            med = {s: statistics.median(r[s] for r in runs) * 1e3 for s in stages}
            low = {s: min(r[s] for r in runs) * 1e3 for s in stages}
            rate = gflop / (med["total"] / 1e3)
            ref = peak["fp32" if precision == "fp32" else "bf16"]
            print(
                f"{name:14s} {precision:8s} "
                + " ".join(f"{med[s]:14.1f}" for s in stages)
                + f"   {rate:6.0f} GFLOP/s = {rate / ref:4.0%}"
            )
            print(f"{'':14s} {'[min]':8s} " + " ".join(f"{low[s]:14.1f}" for s in stages), flush=True)
        with tempfile.TemporaryDirectory(prefix="maptr_bench_") as tmp:
            rows = engine_rows(name, base, cfg, batch, args, peak, gflop, Path(tmp))
        print_engine_rows(name, rows, peak, gflop)


if __name__ == "__main__":
    main()
