"""End-to-end latency and throughput of ``map_node`` through real DDS, next to the bare model time.

    .venv/bin/python bench/node_latency.py [--model-file F] [--frames 120] [--rate 12] [--scale 1.0]

1. Bare model: :class:`MapPipeline` in this process on the same images (decoded as the node
   decodes them), ``--torch-threads`` threads, median of ``--iters`` runs.
2. The node (``ros2 run maptr_ros map_node``), a camera publisher (6 JPEG cameras at ``--rate`` Hz,
   ``--scale`` x 1600x900) and a listener, all over the shared-memory DDS profile on a domain of
   their own.
3. Printed: end-to-end latency (publisher: last image of a set sent -> listener: /map/elements
   received, so DDS both ways included), the node's own per-stage latencies from /diagnostics
   (queue wait, image decode, calibration, model, publish; ``node_overhead`` = processing minus the
   model forward pass), input and output rates, dropped sets. The node's overhead target is
   < 15 ms per frame.

Without ``--model-file`` the shipped weights are used when present, else a tiny model with random
weights (score thresholds 0 then, so every frame publishes ``max_num`` elements).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from machine import print_machine

from maptr_ros.model.checkpoint import DEFAULT_MODEL_FILE
from maptr_ros.pipeline import MapPipeline
from maptr_ros.ros.image_codec import decode_compressed, reduction_for
from maptr_ros.ros_process import clean_stale_shm, local_dds_env
from maptr_ros.testing.frames import frame_image, make_rig
from maptr_ros.testing.launch import RosProcesses
from maptr_ros.testing.model_file import write_random_model
from maptr_ros.vocabulary import DEFAULT_SCORE_THRESHOLD


def _pct(values, q):
    return float(np.percentile(values, q)) if len(values) else float("nan")


def bare_model(model_file, rig, threads, iters, score_threshold, backend="torch", precision="fp32"):
    """Median seconds per stage of MapPipeline.run on node-like decoded images."""
    torch.set_num_threads(threads)
    pipe = MapPipeline(model_file, score_threshold=score_threshold, backend=backend, precision=precision)
    r = reduction_for(rig.width, rig.height, *pipe.cfg.input_size)
    images = [
        decode_compressed(
            "jpeg",
            cv2.imencode(".jpg", frame_image(k, 0, rig.width, rig.height), [cv2.IMWRITE_JPEG_QUALITY, 90])[1],
            r,
        )
        for k in range(len(rig.cam_names))
    ]
    calib = rig.calib()
    calib["intrinsics"] = calib["intrinsics"].copy()
    calib["intrinsics"][:, :2] /= r
    for _ in range(3):
        pipe.run(images, calib)
    runs = [pipe.run(images, calib).timings for _ in range(iters)]
    return {k: statistics.median(t[k] for t in runs) for k in runs[0]}, pipe.model_name


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model-file", default="")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--rate", type=float, default=12.0)
    ap.add_argument("--scale", type=float, default=1.0, help="image size / 1600x900")
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=15)
    ap.add_argument(
        "--backend", default="torch", help="node parameter backend: torch | onnxruntime | openvino | tensorrt"
    )
    ap.add_argument("--precision", default="fp32", help="node parameter precision")
    ap.add_argument(
        "--score-threshold",
        type=float,
        default=None,
        help="all classes (default: node defaults; 0 for a random model)",
    )
    ap.add_argument("--json", default="", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    print_machine()

    tmp = Path(tempfile.mkdtemp(prefix="maptr_bench_"))
    model_file = args.model_file or (str(DEFAULT_MODEL_FILE) if Path(DEFAULT_MODEL_FILE).is_file() else "")
    thr = args.score_threshold
    if not model_file:
        model_file = str(tmp / "tiny_random.pt")
        write_random_model(model_file)
        thr = 0.0 if thr is None else thr
        print(f"no model file given and no shipped weights: random tiny model {model_file}")
    rig, cams = make_rig(args.scale)

    print(f"bare model: {args.iters} runs, {args.torch_threads} torch thread(s) ...", flush=True)
    bare, model_name = bare_model(
        model_file,
        rig,
        args.torch_threads,
        args.iters,
        DEFAULT_SCORE_THRESHOLD if thr is None else thr,
        args.backend,
        args.precision,
    )

    clean_stale_shm()  # segments of hard-killed DDS processes of earlier runs
    procs = RosProcesses(local_dds_env(), tmp)
    node_args = ["-p", f"model_file:={model_file}", "-p", f"torch_threads:={args.torch_threads}"]
    node_args += ["-p", f"backend:={args.backend}", "-p", f"precision:={args.precision}"]
    if thr is not None:
        node_args += ["-p", f"score_threshold.default:={float(thr)}"]
        node_args += sum(
            (
                ["-p", f"score_threshold.{c}:={float(thr)}"]
                for c in ("divider", "ped_crossing", "boundary", "centerline")
            ),
            [],
        )
    print(
        f"node + publisher ({len(cams)} x {rig.width}x{rig.height} JPEG at {args.rate} Hz, "
        f"{args.frames} frames) + listener over shared-memory DDS ...",
        flush=True,
    )
    try:
        procs.start_node(*node_args)
        procs.start_listener()
        procs.start_publisher(
            "--frames",
            str(args.frames),
            "--rate",
            str(args.rate),
            "--scale",
            str(args.scale),
            "--cycle",
            "12",
        )
        procs.wait_for(
            lambda: len(procs.records("publisher")) >= args.frames,
            120 + 2 * args.frames / args.rate,
            "the publisher to finish",
        )
        time.sleep(2.5)  # last outputs and a diagnostics period
        rc = procs.stop("node", signal.SIGINT)
    finally:
        procs.close()
    pub = {r["stamp_ns"]: r["t"] for r in procs.records("publisher")}
    recs = procs.records("listener")
    outs = [r for r in recs if r["topic"] == "elements"]
    diags = [r["status"] for r in recs if r["topic"] == "diagnostics"]
    if not outs or not diags:
        raise SystemExit(f"no output from the node; its log:\n{procs.log('node')[-3000:]}")
    lat = [1000 * (r["t"] - pub[r["stamp_ns"]]) for r in outs if r["stamp_ns"] in pub]
    span = outs[-1]["t"] - outs[0]["t"]
    inf = diags[-1]["map_node: inference"]
    stages = {k.split("/", 1)[1]: float(v) for k, v in inf.items() if k.startswith("latency_ms/")}
    frames_in = args.frames
    result = dict(
        model=model_name,
        image_size=f"{rig.width}x{rig.height}",
        cameras=len(cams),
        input_hz=args.rate,
        frames=frames_in,
        torch_threads=args.torch_threads,
        bare_model_ms=1000 * bare["model"],
        bare_pipeline_ms=1000 * bare["total"],
        e2e_ms_median=_pct(lat, 50),
        e2e_ms_p90=_pct(lat, 90),
        e2e_ms_max=max(lat),
        output_hz=(len(outs) - 1) / span if span > 0 else 0.0,
        outputs=len(outs),
        dropped=int(inf["dropped"]),
        node_stage_ms=stages,
        node_exit_code=rc,
        elements_per_frame=statistics.median(len(r["class_ids"]) for r in outs),
    )
    print()
    result["load_average_1min"] = os.getloadavg()[0]
    print(
        f"model {model_name}, {len(cams)} cameras {rig.width}x{rig.height} JPEG at {args.rate} Hz "
        f"({frames_in} frames), torch threads {args.torch_threads}, "
        f"{result['elements_per_frame']:.0f} elements/frame; {os.cpu_count()} CPUs, load average "
        f"{result['load_average_1min']:.1f}"
    )
    print(
        f"  bare model forward            {result['bare_model_ms']:8.1f} ms   "
        f"(whole pipeline {result['bare_pipeline_ms']:.1f} ms)"
    )
    print(
        f"  end to end (sent -> received) {result['e2e_ms_median']:8.1f} ms median, "
        f"p90 {result['e2e_ms_p90']:.1f}, max {result['e2e_ms_max']:.1f}"
    )
    print(
        f"  throughput                    {result['output_hz']:8.2f} Hz out of {args.rate} Hz in "
        f"({len(outs)} outputs, {result['dropped']} sets dropped by the latest-frame policy)"
    )
    print("  node stages (mean ms, from /diagnostics):")
    for k in (
        "queue_wait",
        "decode_images",
        "calibration",
        "pipeline_preprocess",
        "pipeline_model",
        "pipeline_decode",
        "to_messages",
        "publish",
        "node_overhead",
        "end_to_end",
    ):
        if k in stages:
            print(f"    {k:22s} {stages[k]:8.1f}")
    ov = stages.get("node_overhead", float("nan"))
    print(
        f"  node overhead over the model: {ov:.1f} ms per frame "
        f"({'within' if ov < 15 else 'OVER'} the 15 ms target); node exit code {rc}"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
