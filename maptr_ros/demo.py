"""``maptr-demo``: the whole system end to end on a synthetic drive.

1. make a demo bag (six JPEG cameras at 12 Hz, camera_info, tf, ground truth);
2. start ``map_node`` with the shipped weights (``ros2 run`` resolution, local-only DDS on a
   private domain), replay the bag into it and record its outputs;
3. score the recording (official Chamfer AP, latency, drops);
4. draw it (BEV and camera PNGs, a video).

Everything lands in one folder (printed at the start and the end). A few minutes on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def _step(i: int, n: int, text: str) -> None:
    print(f"\n[{i}/{n}] {text}", flush=True)


def run_demo(
    out_dir: Path,
    frames: int = 48,
    image_scale: float = 0.5,
    rate: float = 0.25,
    model_file: str | None = None,
    seed: int = 0,
    offline: bool = False,
    node_params=(),
    domain_id: int | None = None,
    kind: str | None = "crossing",
) -> dict:
    """Run the four steps into ``out_dir``; returns the score report."""
    from maptr_ros.bag.demo_bag import write_demo_bag
    from maptr_ros.bag.draw import draw_bag
    from maptr_ros.bag.replay import ReplayOptions, replay_live
    from maptr_ros.bag.score import format_report, score_bag

    out_dir.mkdir(parents=True, exist_ok=True)
    bag, rec, pictures = out_dir / "demo_bag", out_dir / "recording", out_dir / "pictures"
    n = 4
    _step(1, n, f"making the demo bag: {frames} frames of a synthetic drive -> {bag}")
    write_demo_bag(bag, frames=frames, seed=seed, image_scale=image_scale, kind=kind)
    opt = ReplayOptions(
        rate=rate,
        start_node=not offline,
        model_file=model_file,
        node_params=list(node_params),
        offline=offline,
        domain_id=domain_id,
    )
    if offline:
        from maptr_ros.bag.offline import replay_offline

        _step(2, n, f"running the pipeline over every frame (offline) -> {rec}")
        summary = replay_offline(bag, rec, opt)
    else:
        _step(
            2,
            n,
            f"starting map_node ({model_file or 'shipped weights'}) and replaying at "
            f"{rate}x real time -> {rec}",
        )
        summary = replay_live(bag, rec, opt)
    print(json.dumps(summary, indent=1))
    _step(3, n, "scoring the recording against the ground truth")
    report = score_bag(rec)
    print(format_report(report))
    with open(out_dir / "score.json", "w") as f:
        json.dump(report, f, indent=1)
    _step(4, n, f"drawing -> {pictures}")
    info = draw_bag(rec, pictures, every=12)
    print(f"{len(info['png'])} PNGs, video {info['video']}")
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="maptr-demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out-dir", default=None, help="output folder (default: ./maptr_demo_<date>_<time>)")
    p.add_argument("--frames", type=int, default=48, help="frames at 12 Hz (default 48 = 4 s)")
    p.add_argument(
        "--image-scale", type=float, default=0.5, help="camera image size relative to 1600x900 (default 0.5)"
    )
    p.add_argument(
        "--rate", type=float, default=0.25, help="replay speed (default 0.25: 3 frame sets/s for a CPU)"
    )
    p.add_argument("--model-file", default=None, help="model file (default: shipped weights)")
    p.add_argument("--seed", type=int, default=0, help="synthetic world seed")
    p.add_argument(
        "--kind",
        default="crossing",
        choices=("road", "tjunction", "crossing"),
        help="road layout of the drive (default: crossing)",
    )
    p.add_argument(
        "--offline", action="store_true", help="run the pipeline in-process instead of through the ROS node"
    )
    p.add_argument(
        "--node-param",
        dest="node_params",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="extra node parameter (repeatable)",
    )
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID for the node and the replay (default: a random one)",
    )
    a = p.parse_args(argv)
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    out_dir = Path(a.out_dir or time.strftime("maptr_demo_%Y%m%d_%H%M%S")).resolve()
    if (out_dir / "demo_bag").exists() or (out_dir / "recording").exists():
        p.error(f"{out_dir} holds an earlier demo; give a new --out-dir")
    print(f"maptr-demo: outputs go to {out_dir}")
    t0 = time.time()
    try:
        report = run_demo(
            out_dir,
            a.frames,
            a.image_scale,
            a.rate,
            a.model_file,
            a.seed,
            a.offline,
            a.node_params,
            a.domain_id,
            a.kind,
        )
    except (RuntimeError, TimeoutError, ValueError, FileNotFoundError) as exc:
        print(f"\nmaptr-demo failed: {exc}", file=sys.stderr)
        return 1
    acc = report["accuracy"].get("all_frames", {})
    print(
        f"\ndone in {time.time() - t0:.0f} s: mAP {acc.get('mAP', float('nan')):.4f}; "
        f"outputs in {out_dir} (score.json, pictures/, recording/, demo_bag/)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
