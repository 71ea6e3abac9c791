"""Soak test of ``map_node``: hours of 12 Hz input with a fault injected every minute.

    .venv/bin/python bench/soak.py --minutes 60 [--fault-every-s 60] [--scale 0.2] [--model-file F]

The node (``ros2 run maptr_ros map_node``), a fault publisher (6 JPEG cameras at ``--rate`` Hz,
``--scale`` x 1600x900, :mod:`maptr_ros.testing.fault_publisher`) and a listener run over the
shared-memory DDS profile on a domain of their own. Every ``--fault-every-s`` seconds the next
fault of the cycle is sent: corrupt JPEGs (6 frames in a row: a set the latest-frame policy
drops is never decoded), an image stamped an hour ahead, a clock step back,
a /tf stamped an hour ahead, a non-unit quaternion, a NaN camera_info. The node's resident memory
is sampled every 2 s.

Every output is checked (stamp of a sent frame and never of a corrupt one, ``base_link``, at most
``max_num`` elements of ``num_pts`` points, finite scores in [0, 1], names matching the
class ids), and after every fault the outputs must resume within ``--recover-s``. Printed: outputs
per input set, dropped (latest-frame policy) and incomplete sets, end-to-end latency p50 / p99
(publisher sent -> listener received), memory growth in MB/min (a line fitted to the RSS after the
first fifth of the run), the node's fault and time-jump counts, the slowest recovery. Exit code 0
when every check passed, 1 otherwise (the failures are listed).

Without ``--model-file`` a tiny model with seeded random weights is used (score thresholds 0: every
frame publishes ``max_num`` elements, the heaviest output).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import print_machine

from maptr_ros.model import get_config
from maptr_ros.ros_process import clean_stale_shm, local_dds_env
from maptr_ros.testing.fault_publisher import FAULTS
from maptr_ros.testing.launch import RosProcesses
from maptr_ros.testing.model_file import write_random_model

CYCLE = ["corrupt_jpeg", "future_image", "clock_back", "future_tf", "bad_quat", "nan_info"]
CLASSES = ("divider", "ped_crossing", "boundary", "centerline")


def rss_mb(pid: int) -> float:
    """Resident set size of a process in MB (nan when it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def max_published(cfg) -> int:
    """Most elements one output may hold: the model's ``max_num`` detections, plus the confirmed
    tracks coasting through up to ``track_max_misses`` missed frames when tracking is on (the node's
    defaults, which the soak runs with)."""
    from maptr_ros.ros.node_params import NodeParams

    p = NodeParams()
    return cfg.max_num * (p.track_max_misses + 1) if p.tracking else cfg.max_num


def check_outputs(outs, pub, corrupt_stamps, cfg) -> list[str]:
    """Problems of the recorded /map/elements messages (empty: all fine)."""
    problems = []
    most = max_published(cfg)
    for r in outs:
        where = f"output stamped {r['stamp_ns']}"
        if r["stamp_ns"] not in pub:
            problems.append(f"{where}: no frame was sent with that stamp")
        if r["stamp_ns"] in corrupt_stamps:
            problems.append(f"{where}: computed from a corrupt JPEG")
        if r["frame_id"] != "base_link":
            problems.append(f"{where}: frame '{r['frame_id']}'")
        if len(r["class_ids"]) > most or set(r["n_points"]) - {cfg.num_pts}:
            problems.append(
                f"{where}: {len(r['class_ids'])} elements with {sorted(set(r['n_points']))} points"
            )
        if not all(math.isfinite(s) and 0.0 <= s <= 1.0 for s in r["scores"]):
            problems.append(f"{where}: scores outside [0, 1]")
        if r["names"] != [r["class_names"][c] for c in r["class_ids"]]:
            problems.append(f"{where}: names do not match the class ids")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--fault-every-s", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=12.0)
    ap.add_argument("--scale", type=float, default=0.2, help="image size / 1600x900 (0.2: 320x180)")
    ap.add_argument("--model-file", default="", help="default: a tiny model with random weights")
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--recover-s", type=float, default=5.0, help="outputs must resume within this")
    ap.add_argument("--workdir", default="", help="logs and records (default: a new temporary folder)")
    ap.add_argument("--json", default="", help="also write the numbers to this file")
    args = ap.parse_args(argv)
    print_machine()

    work = Path(args.workdir or tempfile.mkdtemp(prefix="maptr_soak_"))
    work.mkdir(parents=True, exist_ok=True)
    model_file = args.model_file
    node_args = ["-p", f"torch_threads:={args.torch_threads}"]
    if not model_file:
        model_file = str(work / "tiny_random.pt")
        write_random_model(model_file)
        node_args += sum((["-p", f"score_threshold.{c}:=0.0"] for c in ("default", *CLASSES)), [])
    cfg = get_config("tiny")
    frames = int(args.minutes * 60 * args.rate)
    every = max(1, int(round(args.fault_every_s * args.rate)))
    schedule = {f: CYCLE[(k % len(CYCLE))] for k, f in enumerate(range(every, frames - every // 2, every))}
    print(
        f"soak: {args.minutes:g} min, {frames} frames of 6 JPEG cameras at {args.rate:g} Hz (scale {args.scale}), "
        f"{len(schedule)} faults (one every {args.fault_every_s:g} s); records in {work}",
        flush=True,
    )

    clean_stale_shm()
    procs = RosProcesses(local_dds_env(), work)
    rss: list = []  # (seconds since the first frame, MB)
    failures: list = []
    try:
        node = procs.start_node("-p", f"model_file:={model_file}", *node_args)
        procs.start_listener("--duration", str(args.minutes * 60 + 600))
        pub_argv = [
            sys.executable,
            "-m",
            "maptr_ros.testing.fault_publisher",
            "--log",
            str(work / "publisher.jsonl"),
        ]
        pub_argv += ["--frames", str(frames), "--rate", str(args.rate), "--scale", str(args.scale)]
        injected = dict(schedule)
        for f in [f for f, kind in schedule.items() if kind == "corrupt_jpeg"]:
            injected.update(dict.fromkeys(range(f, f + 6), "corrupt_jpeg"))  # a dropped set is not decoded
        pub_argv += [f"--fault={kind}@{f}" for f, kind in sorted(injected.items())]
        procs._start("publisher", pub_argv)
        procs.wait_for(lambda: procs.records("publisher"), 180, "the first frame (node active)")
        t0 = time.monotonic()
        next_report = t0 + 60
        while procs.procs["publisher"].poll() is None:
            if node.poll() is not None:
                failures.append(f"the node exited with code {node.returncode} during the run")
                break
            rss.append((time.monotonic() - t0, rss_mb(node.pid)))
            if time.monotonic() >= next_report:
                n_out = sum(r["topic"] == "elements" for r in procs.records("listener"))
                print(
                    f"  {rss[-1][0] / 60:5.1f} min: {n_out} outputs, node RSS {rss[-1][1]:.0f} MB", flush=True
                )
                next_report += 60
            time.sleep(2.0)
        time.sleep(3.0)  # the last outputs and a diagnostics period
        rc = procs.stop("node", signal.SIGINT)
        if rc != 0 and not failures:
            failures.append(f"the node ended with code {rc} on SIGINT")
    finally:
        procs.close()

    pub_recs = procs.records("publisher")
    pub = {r["stamp_ns"]: r for r in pub_recs}
    recs = procs.records("listener")
    outs = [r for r in recs if r["topic"] == "elements"]
    diags = [r["status"] for r in recs if r["topic"] == "diagnostics"]
    if not outs or not diags:
        print(f"no output from the node; its log:\n{procs.log('node')[-3000:]}")
        return 1
    corrupt = {r["stamp_ns"] for r in pub_recs if r["fault"] == "corrupt_jpeg"}
    failures += check_outputs(outs, pub, corrupt, cfg)[:20]

    out_frames = sorted((pub[r["stamp_ns"]]["i"], r["t"]) for r in outs if r["stamp_ns"] in pub)
    recovery = {}
    for f, kind in schedule.items():
        if f >= len(pub_recs):
            continue
        sent = pub_recs[f]["t"]
        later = [t for i, t in out_frames if i > f]
        recovery[(f, kind)] = (later[0] - sent) if later else float("inf")  # after the frame itself
        if recovery[(f, kind)] > args.recover_s:
            failures.append(f"no output within {args.recover_s:g} s after {kind} at frame {f}")

    lat = np.array([1000 * (r["t"] - pub[r["stamp_ns"]]["t"]) for r in outs if r["stamp_ns"] in pub])
    inf, faults, inputs = (diags[-1][f"map_node: {k}"] for k in ("inference", "faults", "inputs"))
    samples = np.array([(t, m) for t, m in rss if math.isfinite(m)])
    steady = samples[samples[:, 0] >= samples[-1, 0] / 5] if len(samples) else samples
    slope = float(np.polyfit(steady[:, 0] / 60, steady[:, 1], 1)[0]) if len(steady) >= 3 else float("nan")
    result = dict(
        minutes=args.minutes,
        frames_sent=len(pub_recs),
        outputs=len(outs),
        outputs_per_set=len(outs) / max(1, len(pub_recs)),
        dropped=int(inf.get("dropped", 0)),
        sets_incomplete=int(inputs.get("sets_incomplete", 0)),
        latency_ms_p50=float(np.percentile(lat, 50)),
        latency_ms_p99=float(np.percentile(lat, 99)),
        rss_mb_start=float(steady[0, 1]) if len(steady) else float("nan"),
        rss_mb_end=float(samples[-1, 1]) if len(samples) else float("nan"),
        rss_mb_per_min=slope,
        faults={k: int(v) for k, v in faults.items() if k != "level" and v.isdigit() and int(v)},
        time_jumps=int(inf.get("time_jumps", 0)),
        faults_sent=len(recovery),
        slowest_recovery_s=max(recovery.values(), default=0.0),
        failures=failures,
    )
    print(
        f"outputs / sets      {result['outputs']} / {result['frames_sent']} "
        f"({result['outputs_per_set']:.2f}); dropped {result['dropped']} (latest-frame policy), "
        f"incomplete {result['sets_incomplete']}"
    )
    print(f"latency (e2e)       p50 {result['latency_ms_p50']:.1f} ms, p99 {result['latency_ms_p99']:.1f} ms")
    print(
        f"node memory         {result['rss_mb_start']:.0f} -> {result['rss_mb_end']:.0f} MB, "
        f"{result['rss_mb_per_min']:+.2f} MB/min after the first fifth"
    )
    print(
        f"faults              {result['faults_sent']} sent; node counted {result['faults']}, "
        f"time_jumps {result['time_jumps']}; slowest recovery {result['slowest_recovery_s']:.2f} s"
    )
    for (f, kind), s in sorted(recovery.items()):
        print(f"  frame {f:6d} {kind:13s} outputs again after {s:.2f} s   ({FAULTS[kind]})")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    if failures:
        print("FAILED:\n  " + "\n  ".join(failures))
        return 1
    print("all outputs valid, every fault recovered")
    return 0


if __name__ == "__main__":
    sys.exit(main())
