"""The whole system end to end on a synthetic drive (``maptr-demo``, :mod:`maptr_ros.tools.demo`):

1. make a demo bag (six JPEG cameras at 12 Hz, camera_info, tf, ground truth);
2. start ``map_node`` with the shipped weights (``ros2 run`` resolution, local-only DDS on a
   private domain), replay the bag into it and record its outputs;
3. score the recording (official Chamfer AP, latency, drops);
4. draw it (BEV and camera PNGs, a video).

Everything lands in one folder. A few minutes on 2 CPU cores.
"""

from __future__ import annotations

import json
from pathlib import Path

from maptr_ros.bag.demo_bag import DEMO_FRAMES, DEMO_IMAGE_SCALE, DEMO_KIND, DEMO_SEED

DEMO_RATE = 0.25
"""Replay speed of the demo: 3 frame sets/s, which the node with the shipped weights keeps up with
on 2 CPU cores (``maptr-replay``'s own default is real time)."""


def _step(i: int, n: int, text: str) -> None:
    print(f"\n[{i}/{n}] {text}", flush=True)


def run_demo(
    out_dir: Path,
    frames: int = DEMO_FRAMES,
    image_scale: float = DEMO_IMAGE_SCALE,
    rate: float = DEMO_RATE,
    model_file: str | None = None,
    seed: int = DEMO_SEED,
    offline: bool = False,
    node_params=(),
    domain_id: int | None = None,
    kind: str | None = DEMO_KIND,
    namespace: str = "",
) -> dict:
    """Run the four steps into ``out_dir``; returns the score report."""
    from maptr_ros.bag.demo_bag import write_demo_bag
    from maptr_ros.bag.draw import draw_bag
    from maptr_ros.bag.replay import replay_live
    from maptr_ros.bag.replay_options import ReplayOptions
    from maptr_ros.bag.score import format_report, score_bag
    from maptr_ros.ros_process import clean_stale_shm

    clean_stale_shm()  # segments of hard-killed DDS processes of earlier runs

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
        namespace=namespace,
    )
    if offline:
        from maptr_ros.bag.offline import replay_offline

        _step(2, n, f"running the pipeline over every frame (offline) -> {rec}")
        summary = replay_offline(bag, rec, opt)
    else:
        _step(
            2,
            n,
            f"starting map_node{' in ' + namespace if namespace else ''} "
            f"({model_file or 'shipped weights'}) and replaying at "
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
