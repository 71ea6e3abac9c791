"""Whole-frame latency of MapTRv2 configs on this machine, per route, against the machine's own
limit (6 cameras, batch 1).

    .venv/bin/python bench/model_latency.py [--configs tiny r18_realtime r50_nusc] [--runs 9]
        [--threads 2] [--backends torch torch_compile onnxruntime openvino]
        [--precisions fp32 bf16 bf16all bf16mixed] [--openvino-precisions fp32 bf16 bf16all int8]
        [--stages]

First the machine (``machine.describe_machine``: CPU, matrix extensions, load average) and its
matmul peaks, measured on large products (``--peak-size``, default 4096^3), the best of
``--peak-trials``: torch's fp32 / bf16 and OpenVINO's own fp32 / bf16 / int8
(``engine_peaks.py``); torch's bf16 peak again after each config's routes (the best so far
counts: other processes only ever slow a product down). Then per config: the counted GFLOP (convolutions, matmuls, attention), the
eager model's ATen call count times the measured per-call dispatch floor (the per-op overhead
fused kernels remove), and per route (``backend:precision``, :mod:`maptr_ros.engines.names`):
the network time, the whole-frame time through ``MapPipeline.run`` (preprocess + network +
decode on the demo frame, 6 images at 800x450; its preprocess and decode shown apart), the limit (counted GFLOP / the best bf16 peak),
the ratio frame / limit, and the outputs against torch fp32 on the same batch
(``maptr_ros.engines.check``: top-k ranking, score and point differences within the route's
stated tolerance). Random weights (seed 0 per config, the same in every run); the accuracy on
real weights: ``route_accuracy.py``.
Numbers are printed, not asserted: measure on a quiet machine (the load average is printed).
Goals: on a CPU without AMX each config <= 1.0x its limit; with AMX r18_realtime <= 50 ms,
tiny <= 12 ms, r50_nusc <= 0.5 s.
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
from machine import describe_machine, matmul_peaks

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
    low = precision != "fp32"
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


def demo_frame(n_cams: int = 6):
    """The demo frame: the synthetic val split's first frame at half size (800 x 450 per camera),
    -> (images [N uint8 BGR], calibration dict)."""
    from maptr_ros.data.synthetic import SyntheticDataset

    s = SyntheticDataset("val", num_scenes=1, frames_per_scene=1, seed=0, image_scale=0.5, with_depth=False)[
        0
    ]
    return list(s["images"][:n_cams]), {k: s[k] for k in ("intrinsics", "cam2ego", "lidar2ego")}


def time_frames(pipe, images, calib, runs: int) -> dict[str, float]:
    """Median seconds per whole frame (``MapPipeline.run``) after one warm-up, and of its stages:
    {"total", "preprocess", "model", "decode"}."""
    pipe.run(images, calib)
    timings = [pipe.run(images, calib).timings for _ in range(runs)]
    return {k: statistics.median(t[k] for t in timings) for k in timings[0]}


def route_plan(args) -> list[tuple[str, str]]:
    """(backend, precision) of every route ``--backends`` / ``--precisions`` /
    ``--openvino-precisions`` name, in that order."""
    from maptr_ros.engines.names import ROUTES

    plan = []
    for backend in args.backends:
        wanted = args.openvino_precisions if backend == "openvino" else args.precisions
        plan += [(backend, p) for p in wanted if p in ROUTES[backend] and (p != "fp16")]
    return plan


def engine_rows(name, base, cfg, batch, frame, args, tmp: Path) -> list[dict]:
    """One row per route: network and whole-frame times, the comparison with torch fp32 on
    ``batch`` and whether it lies within the route's tolerance."""
    from maptr_ros.engines import EngineUnavailableError
    from maptr_ros.engines.check import compare_outputs, tolerance_for
    from maptr_ros.engines.export import export_onnx
    from maptr_ros.pipeline import MapPipeline

    ref = None
    onnx_path = None
    rows = []
    for backend, precision in route_plan(args):
        engine_file = None
        t_build = time.perf_counter()
        if backend in ("onnxruntime", "openvino"):
            if onnx_path is None:
                onnx_path = export_onnx(base, cfg, tmp / f"{name}.onnx")
                print(f"{name}: exported to ONNX in {time.perf_counter() - t_build:.1f} s", flush=True)
            engine_file = onnx_path
        try:
            pipe = MapPipeline.from_model(
                base, cfg, precision=precision, backend=backend, engine_file=engine_file, name=name
            )
            out = pipe.engine(batch)  # compiles / warms up
        except (EngineUnavailableError, ValueError) as e:
            print(f"{name} {backend} {precision}: unavailable: {e}", flush=True)
            continue
        built = time.perf_counter() - t_build
        if ref is None:
            if (backend, precision) != ("torch", "fp32"):
                ref = MapPipeline.from_model(base, cfg).engine(batch)
            else:
                ref = out
        tol = tolerance_for(precision)
        comp = compare_outputs(ref, out, cfg, tie=tol.tie)
        rows.append(
            dict(
                backend=backend,
                precision=precision,
                network=statistics.median(time_engine(pipe.engine, batch, args.runs)),
                frame=time_frames(pipe, *frame, args.runs),
                built=built,
                comp=comp,
                ok=comp.within(tol),
                compiled=getattr(pipe.engine, "compiled", None),
            )
        )
        del pipe
    return rows


def print_engine_rows(name, rows, gflop: float, limit_peak: float) -> None:
    """The route table: network and frame ms (medians), the limit (counted GFLOP at the bf16
    peak), frame / limit, and the accuracy against torch fp32."""
    limit = gflop / limit_peak
    print(
        f"\n{name}: {gflop:.1f} GFLOP; limit = {gflop:.1f} GFLOP / {limit_peak:.0f} GFLOP/s (bf16 peak) = "
        f"{limit * 1e3:.1f} ms; ratio = frame / limit (goal <= 1.0 without AMX); accuracy vs torch fp32"
    )
    print(
        f"  {'backend':14s} {'precision':10s} {'network':>9s} {'frame':>9s} {'limit':>8s} {'ratio':>6s} "
        f"{'pre':>6s} {'post':>6s}  accuracy   (pre / post: the frame's preprocess and decode)"
    )
    for r in rows:
        note = " (compilation failed: eager)" if r["compiled"] is False else ""
        f = r["frame"]
        print(
            f"  {r['backend']:14s} {r['precision']:10s} {r['network'] * 1e3:7.1f}ms {f['total'] * 1e3:7.1f}ms "
            f"{limit * 1e3:6.1f}ms {f['total'] / limit:5.2f}x {f['preprocess'] * 1e3:4.1f}ms "
            f"{f['decode'] * 1e3:4.1f}ms  {'ok ' if r['ok'] else 'OUT'} "
            f"{r['comp'].summary()}; built in {r['built']:.0f} s{note}",
            flush=True,
        )


def count_ops(model, batch) -> int:
    """ATen operator calls of one eager inference (what each costs a dispatch)."""
    from torch.utils._python_dispatch import TorchDispatchMode

    class Count(TorchDispatchMode):
        n = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            Count.n += 1
            return func(*args, **(kwargs or {}))

    with torch.inference_mode(), Count():
        model(**batch)
    return Count.n


def dispatch_floor_us(calls: int = 20000) -> float:
    """Microseconds of one small ATen call (an in-place add on a 64-element tensor): the per-op
    floor every eager operator pays whatever its size."""
    x, y = torch.zeros(64), torch.ones(64)
    for _ in range(1000):
        x.add_(y)
    t = time.perf_counter()
    for _ in range(calls):
        x.add_(y)
    return (time.perf_counter() - t) / calls * 1e6


def main(argv=None):
    from maptr_ros.engines.names import BACKENDS, PRECISIONS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", nargs="+", default=["tiny", "r18_realtime", "r50_nusc"])
    ap.add_argument(
        "--precisions",
        nargs="+",
        default=["fp32", "bf16", "bf16all", "bf16mixed"],
        choices=PRECISIONS,
        help="of the torch backends (and the stage table): fp32; bf16 = autocast on backbone+neck; "
        "bf16all = autocast everywhere; bf16mixed = bf16all with the decoder's point arithmetic in fp32",
    )
    ap.add_argument(
        "--backends",
        nargs="+",
        default=["torch", "torch_compile", "onnxruntime", "openvino"],
        choices=[b for b in BACKENDS if b != "tensorrt"],
        help="routes compared side by side: torch / torch_compile at --precisions, onnxruntime fp32, "
        "openvino at --openvino-precisions",
    )
    ap.add_argument(
        "--openvino-precisions", nargs="+", default=["fp32", "bf16", "bf16all", "int8"], choices=PRECISIONS
    )
    ap.add_argument("--stages", action="store_true", help="also the per-stage torch table")
    ap.add_argument(
        "--no-stages", action="store_true", help="no per-stage table (the default; old command lines)"
    )
    ap.add_argument("--runs", type=int, default=9)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--peak-size", type=int, default=4096, help="n of the n^3 matmuls the peaks come from")
    ap.add_argument("--peak-trials", type=int, default=7, help="best of this many products")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads; {args.runs} runs per route, medians")
    lines, peak = describe_machine(args.peak_size, args.peak_trials)
    print("\n".join(lines), flush=True)
    from engine_peaks import openvino_peaks

    ov_peak = (
        openvino_peaks(args.peak_size, args.peak_trials, args.threads) if "openvino" in args.backends else {}
    )
    shown = ", ".join(f"{k} {v:.0f}" for k, v in ov_peak.items())
    limit_peak = max([peak["bf16"], ov_peak.get("bf16", 0.0)])
    print(
        f"OpenVINO matmul {args.peak_size}^3 peak (best of {args.peak_trials}): {shown or 'not measured'} GFLOP/s; "
        f"the limit below uses the best bf16 peak, {limit_peak:.0f} GFLOP/s",
        flush=True,
    )
    frame = demo_frame()
    floor = dispatch_floor_us()
    for name in args.configs:
        cfg = get_config(name)
        torch.manual_seed(0)  # the same random weights and batch in every run
        base = build_model(cfg).eval()
        batch = example_batch(cfg)
        gflop = count_gflop(base, batch)
        eager = prepare_for_inference(copy.deepcopy(base))
        ops = count_ops(eager, batch)
        print(
            f"\n{name}: {gflop:.1f} GFLOP per 6-camera frame (convolutions, matmuls, attention); eager: "
            f"{ops} ATen calls x {floor:.1f} us dispatch floor = {ops * floor / 1e3:.1f} ms of per-op overhead"
        )
        if args.stages and not args.no_stages:
            print_stages(name, base, batch, args, peak, gflop)
        with tempfile.TemporaryDirectory(prefix="maptr_bench_") as tmp:
            rows = engine_rows(name, base, cfg, batch, frame, args, Path(tmp))
        again = matmul_peaks(args.peak_size, args.peak_trials)["bf16"]  # other processes only slow it
        if again > limit_peak:
            print(
                f"{name}: torch bf16 peak measured again after the routes: {again:.0f} GFLOP/s (the limit uses it)"
            )
            limit_peak = again
        print_engine_rows(name, rows, gflop, limit_peak)


def print_stages(name, base, batch, args, peak, gflop) -> None:
    """The per-stage torch table (backbone+neck, PV-to-BEV, decoder, decode) per precision."""
    from maptr_ros.engines.torch_engine import prepare_model

    stages = ("backbone+neck", "pv_to_bev", "decoder", "decode", "total")
    print(
        f"{'config':14s} {'prec':10s} " + " ".join(f"{s:>14s}" for s in stages) + "   effective (median ms)"
    )
    for precision in args.precisions:
        if precision in ("fp16", "int8"):
            continue
        model = prepare_model(copy.deepcopy(base), torch.device("cpu"), precision)
        time_stages(model, batch, precision)  # warm-up
        runs = [time_stages(model, batch, precision) for _ in range(args.runs)]
        med = {s: statistics.median(r[s] for r in runs) * 1e3 for s in stages}
        rate = gflop / (med["total"] / 1e3)
        ref = peak["fp32" if precision == "fp32" else "bf16"]
        print(
            f"{name:14s} {precision:10s} "
            + " ".join(f"{med[s]:14.1f}" for s in stages)
            + f"   {rate:6.0f} GFLOP/s = {rate / ref:4.0%}",
            flush=True,
        )


if __name__ == "__main__":
    main()
