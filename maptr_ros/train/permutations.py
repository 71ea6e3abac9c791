"""Permutation-equivalent ground truth (MapTRv2 ``shift_fixed_num_sampled_points_v2``).

Each GT element becomes a stack of equivalent point orders, every order being ``num_pts`` points
resampled at equal arc length, then clamped to the perception range:

* centerline (``centerline_cls``): 1 order, the given driving direction;
* closed polygon (first vertex == last vertex exactly): one order per original start vertex,
  same orientation (``n - 1`` orders; a random subset of ``max_orders`` beyond that);
* open polyline: the order as given and its reverse (2 orders).

The stack is padded to ``max_orders`` with ``PAD_VALUE`` (-10000, as the official code), so a
sample's GT is a tensor ``(G, max_orders, num_pts, code)`` plus the count of valid orders per element.
``code`` is 2 (x, y) or 3 (x, y, z: 3-D maps; the arc length is measured in x, y as shapely's
``interpolate`` does, z is interpolated along; x, y are clamped, z is not).
``mode="fixed"`` is the fixed-order ablation (MapTR "v0"): one order per element, as given.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..data.dense_gt import resample_by_arc_length as resample_polyline  # (n,2) -> (num,2), arc length
from ..vocabulary import CLASS_IDS

CENTERLINE_ID = CLASS_IDS["centerline"]
PAD_VALUE = -10000.0
MODES = ("v2", "fixed")


def element_orders(
    pts: np.ndarray,
    cls: int,
    num_pts: int = 20,
    max_orders: int = 19,
    mode: str = "v2",
    centerline_cls: int = CENTERLINE_ID,
    rng: np.random.Generator | None = None,
    code: int = 2,
) -> np.ndarray:
    """All equivalent point orders of one GT element, resampled, not yet clamped.

    pts: (n, >= code) raw vertices (closed rings repeat the first vertex at the end) ->
    (k, num_pts, code) with 1 <= k <= max_orders.
    """
    if mode not in MODES:
        raise ValueError(f"unknown permutation mode {mode!r}; expected one of {MODES}")
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < code:
        raise ValueError(f"a GT element needs (n, {code}) points for code size {code}, got {pts.shape}")
    pts = pts[:, :code]
    if mode == "fixed" or cls == centerline_cls or len(pts) < 2:
        return resample_polyline(pts, num_pts)[None]
    closed = len(pts) >= 3 and bool(np.all(pts[0] == pts[-1]))
    if not closed:
        fwd = resample_polyline(pts, num_pts)
        return np.stack([fwd, fwd[::-1]])
    ring = pts[:-1]
    n = len(ring)
    orders = []
    for i in range(n):
        shifted = np.roll(ring, i, axis=0)
        orders.append(resample_polyline(np.concatenate([shifted, shifted[:1]]), num_pts))
    orders = np.stack(orders)
    if n > max_orders:
        rng = rng if rng is not None else np.random.default_rng()
        orders = orders[rng.choice(n, max_orders, replace=False)]
    return orders


def build_gt_orders(
    vectors: Sequence[dict],
    pc_range: Sequence[float],
    num_pts: int = 20,
    max_orders: int = 19,
    mode: str = "v2",
    centerline_cls: int = CENTERLINE_ID,
    class_ids: Sequence[int] | None = None,
    rng: np.random.Generator | None = None,
    code: int = 2,
):
    """GT element list -> padded order tensor for the matcher and losses.

    vectors: list of dict(cls int, pts (n, >= code)) in metres (lidar frame); elements whose class
    is not in ``class_ids`` (when given) are dropped.
    Returns (labels (G,) int64, orders (G, max_orders, num_pts, code) float32 metres, x / y clamped
    to pc_range, padded with PAD_VALUE, num_orders (G,) int64).
    """
    x0, y0, x1, y1 = pc_range[0], pc_range[1], pc_range[3], pc_range[4]
    labels, stacks, counts = [], [], []
    for v in vectors:
        c = int(v["cls"])
        if class_ids is not None and c not in class_ids:
            continue
        o = element_orders(v["pts"], c, num_pts, max_orders, mode, centerline_cls, rng, code)
        o[..., 0] = np.clip(o[..., 0], x0, x1)
        o[..., 1] = np.clip(o[..., 1], y0, y1)
        padded = np.full((max_orders, num_pts, code), PAD_VALUE, dtype=np.float32)
        padded[: len(o)] = o
        labels.append(c)
        stacks.append(padded)
        counts.append(len(o))
    if not labels:
        return (
            np.zeros((0,), np.int64),
            np.zeros((0, max_orders, num_pts, code), np.float32),
            np.zeros((0,), np.int64),
        )
    return np.asarray(labels, np.int64), np.stack(stacks), np.asarray(counts, np.int64)
