"""Every route on the official parity fixture: the official R18 weights through our importer and
the fixture's six images through our ``preprocess`` (the ``r50_nusc`` layout), each route's
outputs against torch fp32 on the same batch, held to the route's stated tolerance
(``maptr_ros.engines.check.tolerance_for``: top-k ranking, scores, points). The limit on the
confident detections is printed but not applied: the fixture's weights are random (the official
init, perturbed), so every detection scores as confident and the limit, stated for trained
weights, does not fit it.

    .venv/bin/python bench/route_parity.py [--parity ../shared/reference/parity]
        [--routes torch:bf16mixed openvino:int8 ...] [--threads 2]

The fp32 routes' agreement with the official outputs themselves is the fixture's own checker
(``check_parity.py``); this script holds the reduced-precision routes to their tolerances on a
config other than the shipped ``tiny`` weights. Exits 1 when a route misses.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import torch
from gpu_check import parity_model
from machine import print_machine
from route_accuracy import parse_route

DEFAULT_ROUTES = (
    "onnxruntime:fp32",
    "openvino:fp32",
    "torch:bf16",
    "torch:bf16all",
    "torch:bf16mixed",
    "openvino:bf16all",
    "openvino:int8",
)


def main(argv=None) -> int:
    repo = Path(__file__).resolve().parents[1]
    default = os.environ.get("MAPTR_PARITY_DIR") or str(repo.parent / "shared" / "reference" / "parity")
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parity", default=default)
    ap.add_argument("--routes", nargs="+", type=parse_route, default=[parse_route(r) for r in DEFAULT_ROUTES])
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    print_machine(n=1024, trials=3)
    fixture = Path(args.parity)
    if not (fixture / "official_state_dict.pth").is_file():
        print(f"route_parity: no parity fixture at {fixture} (--parity or $MAPTR_PARITY_DIR)")
        return 2
    from maptr_ros.engines import EngineUnavailableError, build_engine
    from maptr_ros.engines.check import compare_outputs, tolerance_for

    model, cfg, batch, what = parity_model(fixture, lambda c: c)
    ref = build_engine("torch", copy.deepcopy(model), cfg)(batch)
    print(
        f"{what}: {cfg.name} with backbone depth {cfg.backbone_depth}, top-{cfg.max_num} against torch fp32"
    )
    failed = 0
    with tempfile.TemporaryDirectory(prefix="maptr_parity_routes_") as tmp:
        os.environ["MAPTR_ENGINE_CACHE"] = tmp
        for backend, precision in args.routes:
            t = time.perf_counter()
            try:
                engine = build_engine(backend, copy.deepcopy(model), cfg, precision=precision, log=print)
                out = engine(batch)
            except EngineUnavailableError as e:
                print(f"  {backend:14s} {precision:10s} unavailable: {e}")
                continue
            tol = dataclasses.replace(tolerance_for(precision), confident_m=math.inf)
            comp = compare_outputs(ref, out, cfg, tie=tol.tie)
            ok = comp.within(tol)
            failed += not ok
            print(
                f"  {backend:14s} {precision:10s} {'ok ' if ok else 'OUT'} {comp.summary()} "
                f"(tolerance: scores {tol.score:g}, points {tol.points_m:g} m; "
                f"{time.perf_counter() - t:.0f} s)",
                flush=True,
            )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
