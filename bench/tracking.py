"""Tracking on vs off, from one run: per-frame mAP, consistency-aware mAP, id switches and
fragmentations per 100 frames, mean point jitter (docs/tracking.md).

For each drive (the default demo drive: 48 frames, seed 0, half-size images, a crossing; a
longer synthetic drive; and a long drive through a crossing) a demo bag is made once, replayed offline (``maptr-replay --offline``'s
processing, every frame set) with ``tracking:=false`` and ``tracking:=true``, and both recordings
are scored by ``maptr-score-bag``'s :func:`~maptr_ros.bag.score.score_bag`. Prints a Markdown
table and writes ``tracking.json`` into the output folder.

    .venv/bin/python bench/tracking.py --out tracking_bench [--long-frames 240] [--jobs 4]
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from machine import print_machine

DRIVES = {
    # name: (frames, seed, kind); images at half size like maptr-demo
    "demo": (48, 0, "crossing"),
    "long": (240, 1, None),
    # 20 s through a crossing: more GT instances, elements entering and leaving the view
    "junction": (240, 2, "crossing"),
}


def row(name: str, tracking: bool, report: dict, seconds: float) -> dict:
    tem = report["temporal"]
    return {
        "drive": name,
        "tracking": tracking,
        "frames": report["accuracy"]["frames"],
        "mAP": report["accuracy"]["all_frames"]["mAP"],
        "C-mAP": tem["consistency_mAP"]["mAP"],
        "id_switches_per_100": tem["identity"]["id_switches_per_100"],
        "fragmentations_per_100": tem["identity"]["fragmentations_per_100"],
        "jitter_m": tem["jitter"]["mean_jitter_m"],
        "gt_instances": tem["identity"]["gt_instances"],
        "seconds": seconds,
    }


def table(rows: list) -> str:
    head = "| drive | frames | tracking | mAP | C-mAP | id switches / 100 fr | fragmentations / 100 fr | jitter (m) |"
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        j = "n/a" if r["jitter_m"] is None else f"{r['jitter_m']:.3f}"
        lines.append(
            f"| {r['drive']} | {r['frames']} | {'on' if r['tracking'] else 'off'} | {r['mAP']:.4f} | "
            f"{r['C-mAP']:.4f} | {r['id_switches_per_100']:.1f} | {r['fragmentations_per_100']:.1f} | {j} |"
        )
    return "\n".join(lines)


def replay_and_score(bag: Path, rec: Path, name: str, tracking: bool, extra: list) -> dict:
    """One offline replay of ``bag`` into ``rec`` and its score (a row of the table)."""
    from maptr_ros.bag.offline import replay_offline
    from maptr_ros.bag.replay_options import ReplayOptions
    from maptr_ros.bag.score import score_bag

    shutil.rmtree(rec, ignore_errors=True)
    params = [f"tracking:={str(tracking).lower()}", *extra]
    t0 = time.perf_counter()
    replay_offline(
        bag, rec, ReplayOptions(offline=True, start_node=False, node_params=params, progress=False)
    )
    return row(name, tracking, score_bag(rec), time.perf_counter() - t0)


def main(argv=None) -> int:
    from concurrent.futures import ProcessPoolExecutor

    from maptr_ros.bag.demo_bag import write_demo_bag

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output folder (bags, recordings, JSON)")
    ap.add_argument("--long-frames", type=int, default=DRIVES["long"][0], help="frames of the long drives")
    ap.add_argument("--drives", nargs="+", default=list(DRIVES), choices=list(DRIVES))
    ap.add_argument("--node-param", action="append", default=[], help="extra NAME:=VALUE for both runs")
    ap.add_argument("--jobs", type=int, default=1, help="replays at once (processes)")
    args = ap.parse_args(argv)
    print_machine()
    runs = []
    for name in args.drives:
        frames, seed, kind = DRIVES[name]
        frames = args.long_frames if name != "demo" else frames
        bag = args.out / f"{name}_bag"
        if not (bag / "metadata.yaml").exists():  # made once, reused by later runs
            write_demo_bag(bag, frames=frames, seed=seed, image_scale=0.5, kind=kind, progress=False)
        for tracking in (False, True):
            rec = args.out / f"{name}_tracking_{'on' if tracking else 'off'}"
            runs.append((bag, rec, name, tracking, list(args.node_param)))
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        rows = list(pool.map(replay_and_score, *zip(*runs)))
    for r in rows:
        print(json.dumps(r), flush=True)
    (args.out / "tracking.json").write_text(json.dumps(rows, indent=1))
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
