"""Speed of the official Chamfer AP at the full nuScenes val size, on synthetic data.

    .venv/bin/python bench/metric_speed.py                 # 6019 samples, 50 predictions per class, 3 classes
    .venv/bin/python bench/metric_speed.py --samples 500   # quicker

Each sample gets map-like GT in the 30 m x 60 m patch (long dividers and boundaries, closed ped
crossing rings) and predictions of 20 points: noisy copies of some GT (true positives at
various distances) plus random lines (false positives), scores uniform. Prints the time of
``evaluate`` and the APs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import print_machine

from maptr_ros.eval.chamfer_ap import evaluate

CLASSES = ("divider", "ped_crossing", "boundary")


def _polylines(rng: np.random.Generator, count: int, n: int) -> np.ndarray:
    """``count`` smooth random open polylines of n vertices inside x in [-15, 15], y in [-30, 30]."""
    start = rng.uniform([-14, -29], [14, -5], size=(count, 2))
    heading = rng.uniform(np.pi / 3, 2 * np.pi / 3, size=(count, 1))
    length = rng.uniform(10, 60, size=(count, 1))
    curv = rng.normal(0, 0.02, size=(count, 1))
    s = np.linspace(0, 1, n)[None, :] * length  # (count, n)
    ang = heading + curv * s
    step = np.diff(s, axis=1, prepend=0)
    d = np.stack([np.cos(ang) * step, np.sin(ang) * step], -1)  # (count, n, 2)
    return np.clip(start[:, None, :] + np.cumsum(d, axis=1), [-15, -30], [15, 30])


def _crossing(rng: np.random.Generator) -> np.ndarray:
    """A closed rectangle ring (5 vertices) of a zebra crossing."""
    c = rng.uniform([-12, -27], [12, 27])
    w, h = rng.uniform(3, 12), rng.uniform(2, 5)
    a = rng.uniform(0, np.pi)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    ring = np.array([[-w, -h], [w, -h], [w, h], [-w, h], [-w, -h]]) / 2
    return ring @ R.T + c


def _resample20(pts: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0], np.cumsum(seg)])
    t = np.linspace(0, cum[-1], 20)
    return np.stack([np.interp(t, cum, pts[:, 0]), np.interp(t, cum, pts[:, 1])], 1)


def make_dataset(num_samples: int, preds_per_class: int, seed: int = 0):
    """-> gts {token: [(cls, pts)]}, preds {token: [(cls, score, pts)]}.

    Per class, the first 2 x (#GT) predictions are noisy copies of the GT (offset 0.05-1.5 m
    plus 0.2 m jitter per point), the rest random lines; scores uniform, float32 like the model's.
    """
    rng = np.random.default_rng(seed)
    gts, preds = {}, {}
    for i in range(num_samples):
        g = []
        for cls, count in ((0, rng.integers(2, 12)), (1, rng.integers(0, 4)), (2, rng.integers(1, 6))):
            for _ in range(count):
                g.append(
                    (cls, _crossing(rng) if cls == 1 else _polylines(rng, 1, int(rng.integers(2, 40)))[0])
                )
        p = []
        for cls in range(3):
            own = [_resample20(pts) for c, pts in g if c == cls]
            n_copy = min(preds_per_class, 2 * len(own))
            lines = _polylines(rng, preds_per_class, 20)
            if n_copy:
                src = np.stack([own[k % len(own)] for k in range(n_copy)])
                lines[:n_copy] = (
                    src
                    + rng.normal(0, rng.uniform(0.05, 1.5, size=(n_copy, 1, 1)), size=(n_copy, 1, 2))
                    + rng.normal(0, 0.2, size=(n_copy, 20, 2))
                )
            scores = rng.random(preds_per_class).astype(np.float32)
            p.extend((cls, float(sc), ln.astype(np.float32)) for sc, ln in zip(scores, lines))
        gts[f"sample{i:05d}"], preds[f"sample{i:05d}"] = g, p
    return gts, preds


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=6019)
    ap.add_argument("--preds-per-class", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print_machine()
    t0 = time.perf_counter()
    gts, preds = make_dataset(args.samples, args.preds_per_class, args.seed)
    t1, c1 = time.perf_counter(), time.process_time()
    n_gt = sum(len(v) for v in gts.values())
    n_pred = sum(len(v) for v in preds.values())
    print(f"data: {args.samples} samples, {n_gt} GT, {n_pred} predictions (made in {t1 - t0:.1f} s)")
    res = evaluate(gts, preds, CLASSES, progress=True)
    t2, c2 = time.perf_counter(), time.process_time()
    for name in CLASSES:
        aps = " ".join(f"{res['AP'][name][thr]:.4f}" for thr in res["AP"][name])
        print(f"{name:>13}: AP@0.5/1.0/1.5 {aps}  AP {res['AP_class'][name]:.4f}")
    print(f"mAP {res['mAP']:.4f}")
    print(
        f"evaluate: {t2 - t1:.1f} s wall, {c2 - c1:.1f} s CPU (this process, all threads) for "
        f"{args.samples} samples x {args.preds_per_class} predictions x {len(CLASSES)} classes"
    )


if __name__ == "__main__":
    main()
