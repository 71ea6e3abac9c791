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

from maptr_ros.eval.chamfer_ap import evaluate

CLASSES = ("divider", "ped_crossing", "boundary")


def _polyline(rng: np.random.Generator, n: int) -> np.ndarray:
    """A smooth random open polyline of n vertices inside x in [-15, 15], y in [-30, 30]."""
    start = rng.uniform([-14, -29], [14, -5])
    heading = rng.uniform(np.pi / 3, 2 * np.pi / 3)
    length = rng.uniform(10, 60)
    curv = rng.normal(0, 0.02)
    s = np.linspace(0, length, n)
    ang = heading + curv * s
    step = np.diff(s, prepend=0)
    pts = start + np.cumsum(np.stack([np.cos(ang) * step, np.sin(ang) * step], 1), axis=0)
    return np.clip(pts, [-15, -30], [15, 30])


def _crossing(rng: np.random.Generator) -> np.ndarray:
    c = rng.uniform([-12, -27], [12, 27])
    w, h = rng.uniform(3, 12), rng.uniform(2, 5)
    a = rng.uniform(0, np.pi)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    box = np.array([[-w, -h], [w, -h], [w, h], [-w, h], [-w, -h]]) / 2
    return box @ R.T + c


def make_dataset(num_samples: int, preds_per_class: int, seed: int = 0):
    """-> gts {token: [(cls, pts)]}, preds {token: [(cls, score, pts)]}."""
    rng = np.random.default_rng(seed)
    gts, preds = {}, {}
    for i in range(num_samples):
        token = f"sample{i:05d}"
        g = []
        for cls, count in ((0, rng.integers(2, 12)), (1, rng.integers(0, 4)), (2, rng.integers(1, 6))):
            for _ in range(count):
                g.append((cls, _crossing(rng) if cls == 1 else _polyline(rng, int(rng.integers(2, 40)))))
        p = []
        for cls in range(3):
            own = [pts for c, pts in g if c == cls]
            for k in range(preds_per_class):
                if own and k < 2 * len(own):
                    src = own[k % len(own)]
                    line = _resample20(src) + rng.normal(0, rng.uniform(0.05, 1.5), size=(1, 2)) \
                        + rng.normal(0, 0.2, size=(20, 2))
                else:
                    line = _polyline(rng, 20)
                p.append((cls, float(np.float32(rng.random())), line.astype(np.float32)))
        gts[token], preds[token] = g, p
    return gts, preds


def _resample20(pts: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0], np.cumsum(seg)])
    t = np.linspace(0, cum[-1], 20)
    return np.stack([np.interp(t, cum, pts[:, 0]), np.interp(t, cum, pts[:, 1])], 1)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=6019)
    ap.add_argument("--preds-per-class", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    gts, preds = make_dataset(args.samples, args.preds_per_class, args.seed)
    t1 = time.perf_counter()
    n_gt = sum(len(v) for v in gts.values())
    n_pred = sum(len(v) for v in preds.values())
    print(f"data: {args.samples} samples, {n_gt} GT, {n_pred} predictions (made in {t1 - t0:.1f} s)")
    res = evaluate(gts, preds, CLASSES, progress=True)
    t2 = time.perf_counter()
    for name in CLASSES:
        aps = " ".join(f"{res['AP'][name][thr]:.4f}" for thr in res["AP"][name])
        print(f"{name:>13}: AP@0.5/1.0/1.5 {aps}  AP {res['AP_class'][name]:.4f}")
    print(f"mAP {res['mAP']:.4f}")
    print(f"evaluate: {t2 - t1:.1f} s for {args.samples} samples x {args.preds_per_class} predictions x "
          f"{len(CLASSES)} classes")


if __name__ == "__main__":
    main()
