"""The official MapTR Chamfer-distance average precision, vectorised (the official code:
github.com/hustvl/MapTR, branch maptrv2, commit e03f097, ``projects/mmdet3d_plugin/datasets/
map_utils/mean_ap.py``, ``tpfp.py``, ``tpfp_chamfer.py``).

For every class and every sample, predictions of that class with at least 2 points are
resampled to 100 points by arc length (unless they already have exactly 100), the GT always.
A prediction-GT pair is eligible when the 2 m flat-cap, mitre-join buffers of the two resampled
lines intersect; its distance is the Chamfer distance, the mean of the two directed mean
nearest-point distances. Each prediction takes its nearest eligible GT (first on ties); in
descending-score order (numpy's default ``argsort`` of the negated scores) it is a true
positive when that distance is within the threshold and that GT is not yet taken, else a false
positive (no fall-back to the next GT). Over the whole dataset the detections are ranked by
score (again the default ``argsort``), precision/recall accumulate in float32, and AP is the VOC
"area" AP; the class AP averages the thresholds (0.5, 1.0, 1.5 m), the mAP averages classes.

Speed: the distance matrix does not depend on the threshold, and only pairs whose Chamfer
distance can reach the largest threshold matter (a pair farther than that is never the reason a
prediction is a TP, and never the nearest eligible GT of one that is). So pairs are pruned with
exact lower bounds (the gap of the line boxes, then of boxes of 25- and of 5-point runs), exact
distances are computed in batches, and shapely buffers are built only for the lines of the few
pairs left. The result is identical to the per-pair official computation.

3-D maps (``code_size=3``, the official AV2 3-D evaluation): lines carry (x, y, z); the resampling
measures arc length in x, y (GEOS lengths are planar) and interpolates z along, the Chamfer
distance is Euclidean in 3-D, the buffers (and so eligibility) are planar. The planar box bounds
stay exact lower bounds (a 3-D distance is never below its planar part).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import shapely

NUM_SAMPLE_PTS = 100
BUFFER_WIDTH = 2.0
DEFAULT_THRESHOLDS = (0.5, 1.0, 1.5)
MITRE_LIMIT = 5.0
_CHUNK_LEVELS = (4, 20)  # chunk-box lower bounds (chunks per line), coarse then fine
_PAIR_BATCH = 64  # pairs per batch of exact distances (B x 100 x 100 floats)
_BOUND_SLACK = 1e-6  # metres of slack on the lower bounds against rounding


# ------------------------------------------------------------------------------------------
# resampling


def resample_lines(lines: Sequence[np.ndarray], num: int = NUM_SAMPLE_PTS, code: int = 2) -> np.ndarray:
    """Arc-length resampling of polylines, as ``LineString.interpolate`` at ``linspace(0, L, num)``.

    lines: sequence of (n_i, >= code) arrays, n_i >= 2 -> (len(lines), num, code) float64 (the
    arc length in x, y; z, for code 3, interpolated along).
    Lines of equal vertex count are processed together (the arithmetic follows GEOS: cumulative
    segment lengths summed in order, the first segment whose end lies beyond the distance,
    ``p0 + frac * (p1 - p0)``).
    """
    out = np.empty((len(lines), num, code), dtype=np.float64)
    if not len(lines):
        return out
    counts = np.array([len(l) for l in lines])
    if counts.min() < 2:
        raise ValueError("a line needs at least 2 points to be resampled")
    for n in np.unique(counts):
        idx = np.flatnonzero(counts == n)
        pts = np.stack([np.asarray(lines[i], dtype=np.float64)[:, :code] for i in idx])  # (M, n, code)
        out[idx] = _resample_equal(pts, num)
    return out


def _resample_equal(pts: np.ndarray, num: int, chunk: int = 8192) -> np.ndarray:
    """pts (M, n, code) -> (M, num, code), in chunks of rows (arc length over x, y)."""
    if len(pts) > chunk:
        return np.concatenate([_resample_equal(pts[s : s + chunk], num) for s in range(0, len(pts), chunk)])
    M, n, code = pts.shape
    d = np.diff(pts[..., :2], axis=1)  # (M, n-1, 2)
    seg = np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])  # (M, n-1)
    cum_end = np.cumsum(seg, axis=1)
    length = cum_end[:, -1]
    targets = _linspace_rows(length, num)  # (M, num)
    # index of the first segment whose cumulative end is > target (n-1 = past the end)
    k = _count_le(cum_end, targets, length / (num - 1))  # (M, num)
    n_seg = n - 1
    past = k >= n_seg
    kk = np.minimum(k, n_seg - 1)
    flat = (np.arange(M)[:, None] * n_seg + kk).ravel()  # segment index into (M*(n-1))
    cum_start = np.concatenate([np.zeros((M, 1)), cum_end[:, :-1]], axis=1).ravel()
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (targets.ravel() - cum_start[flat]) / seg.ravel()[flat]
    p0 = pts[:, :-1].reshape(-1, code)[flat]
    p1 = pts[:, 1:].reshape(-1, code)[flat]
    res = (p1 - p0) * frac[:, None] + p0
    low = ~(frac > 0)  # frac <= 0 or not finite
    res[low] = p0[low]
    high = frac >= 1
    res[high] = p1[high]
    res = res.reshape(M, num, code)
    past_r, past_c = np.nonzero(past)
    res[past_r, past_c] = pts[past_r, -1]
    zr, zc = np.nonzero(targets <= 0)
    res[zr, zc] = pts[zr, 0]
    return res


def _count_le(cum: np.ndarray, targets: np.ndarray, step: np.ndarray) -> np.ndarray:
    """k[r, j] = #{i : cum[r, i] <= targets[r, j]} for rows of non-decreasing cum and
    targets = linspace rows of spacing ``step``; exact comparisons, O(M (n + num))."""
    M, num = targets.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        j = np.ceil(cum / step[:, None])
    j = np.where(np.isfinite(j), j, 0).clip(0, num).astype(np.int64)  # first guess of searchsorted
    rows = np.arange(M)[:, None]
    padded = np.concatenate([targets, np.full((M, 1), np.inf)], axis=1)  # t[num] = +inf
    for _ in range(2):  # fix the guess: the first j with t[j] >= cum
        back = (j > 0) & (padded[rows, np.maximum(j - 1, 0)] >= cum)
        j -= back
        fwd = padded[rows, j] < cum
        j += fwd
    counts = np.bincount((rows * (num + 1) + j).ravel(), minlength=M * (num + 1)).reshape(M, num + 1)
    return np.cumsum(counts, axis=1)[:, :num]


def _linspace_rows(length: np.ndarray, num: int) -> np.ndarray:
    """``np.linspace(0, L, num)`` for every L, bit-identical to calling it row by row."""
    step = length / (num - 1)
    t = np.arange(num, dtype=np.float64)[None, :] * step[:, None]
    t[:, -1] = length
    return t


# ------------------------------------------------------------------------------------------
# distances


def chamfer_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Chamfer distance of paired point sets: a (B, n, code), b (B, m, code) -> (B,), code 2 or 3.

    ``(mean_k min_l |a_k - b_l| + mean_l min_k |a_k - b_l|) / 2`` in metres (Euclidean, the
    arithmetic of ``scipy.spatial.distance.cdist``).
    """
    d2 = a[:, :, None, 0] - b[:, None, :, 0]
    d2 *= d2
    dy = a[:, :, None, 1] - b[:, None, :, 1]
    dy *= dy
    d2 += dy  # (B, n, m) squared distances
    if a.shape[-1] > 2:
        dz = a[:, :, None, 2] - b[:, None, :, 2]
        dz *= dz
        d2 += dz
    row = d2.min(axis=2)  # (B, n)
    ab = np.sqrt(row).mean(axis=1)
    ba = np.sqrt(d2.min(axis=1)).mean(axis=1)
    return (ba + ab) / 2.0


def _box_gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance between boxes a (..., 4) and b (..., 4) (0 when they overlap)."""
    gx = np.maximum(0.0, np.maximum(a[..., 0] - b[..., 2], b[..., 0] - a[..., 2]))
    gy = np.maximum(0.0, np.maximum(a[..., 1] - b[..., 3], b[..., 1] - a[..., 3]))
    return np.sqrt(gx * gx + gy * gy)


def _merge_boxes(boxes: np.ndarray, groups: int) -> np.ndarray:
    """Boxes (N, K, 4) -> (N, groups, 4), each the union of K / groups consecutive boxes."""
    n, k, _ = boxes.shape
    b = boxes.reshape(n, groups, k // groups, 4)
    out = b[:, :, 0].copy()
    for j in range(1, k // groups):
        np.minimum(out[..., :2], b[:, :, j, :2], out=out[..., :2])
        np.maximum(out[..., 2:], b[:, :, j, 2:], out=out[..., 2:])
    return out


def _box_pyramid(lines: np.ndarray) -> dict:
    """Boxes of runs of consecutive points: {chunks: (N, chunks, 4) (xmin, ymin, xmax, ymax)}
    for the levels of ``_CHUNK_LEVELS`` that divide the point count, and 1 (whole line)."""
    n, p, _ = lines.shape
    levels = sorted({c for c in _CHUNK_LEVELS if p % c == 0} | {1}, reverse=True)
    xy = lines[..., :2]
    points = np.concatenate([xy, xy], axis=2).reshape(n, p, 4)  # a point is its own box
    out, cur = {}, points
    for c in levels:
        cur = _merge_boxes(cur, c)
        out[c] = cur
    return out


def _chamfer_lower_bound(ca: np.ndarray, cb: np.ndarray) -> np.ndarray:
    """Lower bound of the Chamfer distance from chunk boxes ca (B, K, 4), cb (B, K, 4) -> (B,).

    Every point of chunk i is at least ``gap(box_i, box_j)`` from every point of chunk j, so
    ``mean_i min_j gap`` bounds each directed mean (all chunks hold the same number of points).
    """
    g = _box_gap(ca[:, :, None, :], cb[:, None, :, :])  # (B, K, K)
    return (g.min(axis=2).mean(axis=1) + g.min(axis=1).mean(axis=1)) / 2.0


def _prune(cp, cg, pi, gi, limit):
    """Pairs whose chunk-box lower bound (chunk boxes cp (P, K, 4), cg (G, K, 4)) allows <= limit."""
    k = cp.shape[1]
    keep = np.zeros(len(pi), dtype=bool)
    batch = max(1, (1 << 20) // (k * k))
    for s in range(0, len(pi), batch):
        sl = slice(s, s + batch)
        keep[sl] = _chamfer_lower_bound(cp[pi[sl]], cg[gi[sl]]) <= limit
    return pi[keep], gi[keep]


def _near_pairs(pred: np.ndarray, gt: np.ndarray, pi: np.ndarray, gi: np.ndarray, max_dist: float):
    """Of the candidate pairs (pi, gi), those with Chamfer distance <= max_dist.

    -> (pi, gi, distance).
    """
    limit = max_dist + _BOUND_SLACK
    bp, bg = _box_pyramid(pred), _box_pyramid(gt)
    # a directed mean <= 2*max_dist needs some point pair within 2*max_dist: box gap bound
    keep = _box_gap(bp[1][pi, 0], bg[1][gi, 0]) <= 2.0 * max_dist + _BOUND_SLACK
    pi, gi = pi[keep], gi[keep]
    for chunks in sorted(c for c in bp if c > 1):  # coarse to fine
        pi, gi = _prune(bp[chunks], bg[chunks], pi, gi, limit)
    cd = np.empty(len(pi), dtype=np.float64)
    for s in range(0, len(pi), _PAIR_BATCH):
        sl = slice(s, s + _PAIR_BATCH)
        cd[sl] = chamfer_distance(pred[pi[sl]], gt[gi[sl]])
    keep = cd <= max_dist
    return pi[keep], gi[keep], cd[keep]


def _buffer_all(lines: np.ndarray) -> np.ndarray:
    """2 m flat-cap mitre buffers of lines (N, P, 2) -> (N,) shapely polygons (2 threads; GEOS
    releases the GIL)."""

    def work(part):
        return shapely.buffer(
            shapely.linestrings(part),
            BUFFER_WIDTH,
            cap_style="flat",
            join_style="mitre",
            mitre_limit=MITRE_LIMIT,
        )

    if len(lines) < 2000:
        return work(lines)
    from concurrent.futures import ThreadPoolExecutor

    half = len(lines) // 2
    with ThreadPoolExecutor(2) as pool:
        parts = list(pool.map(work, [lines[:half], lines[half:]]))
    return np.concatenate(parts)


def _buffers_intersect(pred: np.ndarray, gt: np.ndarray, pi: np.ndarray, gi: np.ndarray) -> np.ndarray:
    """Eligibility of pairs: do the 2 m flat-cap mitre buffers of the resampled lines intersect?

    Always decided by GEOS (for tiny zig-zag lines its flat-cap buffer need not even contain
    the line, so no geometric shortcut is exact); buffers only for lines in the pairs given.
    """
    if not len(pi):
        return np.zeros(0, dtype=bool)
    up, inv_p = np.unique(pi, return_inverse=True)
    ug, inv_g = np.unique(gi, return_inverse=True)
    bp, bg = _buffer_all(pred[up, :, :2]), _buffer_all(gt[ug, :, :2])  # planar buffers
    return np.asarray(shapely.intersects(bp[inv_p], bg[inv_g]), dtype=bool)


# ------------------------------------------------------------------------------------------
# AP


def average_precision_area(recalls: np.ndarray, precisions: np.ndarray) -> np.float32:
    """VOC 'area' AP of one PR curve (float32 arithmetic like the official code)."""
    mrec = np.concatenate([np.zeros(1, recalls.dtype), recalls, np.ones(1, recalls.dtype)])
    mpre = np.concatenate([np.zeros(1, precisions.dtype), precisions, np.zeros(1, precisions.dtype)])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    ind = np.where(mrec[1:] != mrec[:-1])[0]
    ap = np.zeros(1, dtype=np.float32)
    ap[0] = np.sum((mrec[ind + 1] - mrec[ind]) * mpre[ind + 1])
    return ap[0]


@dataclass
class _ClassData:
    """Everything about one class across the dataset (lines resampled)."""

    pred: np.ndarray  # (P, 100, code)
    score: np.ndarray  # (P,) float64, dataset order
    pred_sample: np.ndarray  # (P,) sample index
    rank: np.ndarray  # (P,) position in its sample's np.argsort(-scores)
    gt: np.ndarray  # (G, 100, code)
    gt_sample: np.ndarray  # (G,)
    gt_local: np.ndarray  # (G,) index of the GT within its sample's GTs of this class


def _class_data(gts: list, preds: list, cls: int, num: int, code: int = 2) -> _ClassData:
    """Gather, in dataset order, the predictions (>= 2 points) and GTs of class ``cls``."""
    pred_lines, scores, pred_sample, ranks = [], [], [], []
    gt_lines, gt_sample, gt_local = [], [], []
    for si, (g_items, p_items) in enumerate(zip(gts, preds)):
        s_scores = []
        for c, score, pts in p_items:
            if c != cls or len(pts) < 2:
                continue
            pred_lines.append(pts)
            s_scores.append(float(score))
        if s_scores:
            order = np.argsort(-np.asarray(s_scores, dtype=np.float64))
            r = np.empty(len(order), dtype=np.int64)
            r[order] = np.arange(len(order))
            ranks.append(r)
            scores.extend(s_scores)
            pred_sample.extend([si] * len(s_scores))
        k = 0
        for c, pts in g_items:
            if c != cls:
                continue
            gt_lines.append(pts)
            gt_sample.append(si)
            gt_local.append(k)
            k += 1
    pred = _resample_preds(pred_lines, num, code)
    return _ClassData(
        pred=pred,
        score=np.asarray(scores, dtype=np.float64),
        pred_sample=np.asarray(pred_sample, dtype=np.int64),
        rank=np.concatenate(ranks) if ranks else np.zeros(0, np.int64),
        gt=resample_lines(gt_lines, num, code),
        gt_sample=np.asarray(gt_sample, dtype=np.int64),
        gt_local=np.asarray(gt_local, dtype=np.int64),
    )


def _resample_preds(lines: list, num: int, code: int = 2) -> np.ndarray:
    """Predictions that already have ``num`` points are kept as they are, others resampled."""
    out = np.empty((len(lines), num, code), dtype=np.float64)
    exact = [i for i, l in enumerate(lines) if len(l) == num]
    other = [i for i, l in enumerate(lines) if len(l) != num]
    if exact:
        out[exact] = np.stack([np.asarray(lines[i], dtype=np.float64)[:, :code] for i in exact])
    if other:
        out[other] = resample_lines([lines[i] for i in other], num, code)
    return out


def _sample_pairs(pred_sample: np.ndarray, gt_sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All (pred, gt) index pairs that share a sample; both inputs sorted by sample."""
    if not len(pred_sample) or not len(gt_sample):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    n_samples = int(max(pred_sample.max(), gt_sample.max())) + 1
    g_count = np.bincount(gt_sample, minlength=n_samples)
    g_start = np.concatenate([[0], np.cumsum(g_count)[:-1]])
    per_pred = g_count[pred_sample]
    pi = np.repeat(np.arange(len(pred_sample)), per_pred)
    offs = np.arange(len(pi)) - np.repeat(np.cumsum(per_pred) - per_pred, per_pred)
    gi = g_start[pred_sample][pi] + offs
    return pi, gi


def _nearest_eligible(data: _ClassData, max_thr: float) -> tuple[np.ndarray, np.ndarray]:
    """Per prediction: distance to its nearest eligible GT if <= max_thr (else inf) and that GT."""
    n_pred = len(data.pred)
    best = np.full(n_pred, np.inf)
    best_g = np.full(n_pred, -1, dtype=np.int64)
    pi, gi = _sample_pairs(data.pred_sample, data.gt_sample)
    pi, gi, cd = _near_pairs(data.pred, data.gt, pi, gi, max_thr)
    ok = _buffers_intersect(data.pred, data.gt, pi, gi)
    pi, gi, cd = pi[ok], gi[ok], cd[ok]
    if len(pi):
        # per prediction: smallest distance, then the first GT (argmin order) among equal ones
        order = np.lexsort((data.gt_local[gi], cd, pi))
        pi, gi, cd = pi[order], gi[order], cd[order]
        first = np.ones(len(pi), dtype=bool)
        first[1:] = pi[1:] != pi[:-1]
        best[pi[first]] = cd[first]
        best_g[pi[first]] = gi[first]
    return best, best_g


def _tp_fp(data: _ClassData, best: np.ndarray, best_g: np.ndarray, thr: float) -> np.ndarray:
    """Greedy assignment: tp (P,) float32 (fp = 1 - tp for every prediction)."""
    tp = np.zeros(len(best), dtype=np.float32)
    cand = np.flatnonzero(best <= thr)
    if len(cand):
        # a candidate is a TP iff no higher-ranked candidate of its sample took the same GT
        order = np.lexsort((data.rank[cand], best_g[cand]))
        c = cand[order]
        first = np.ones(len(c), dtype=bool)
        first[1:] = best_g[c[1:]] != best_g[c[:-1]]
        tp[c[first]] = 1.0
    return tp


def _class_ap(data: _ClassData, tp: np.ndarray) -> np.float32:
    fp = (1.0 - tp).astype(np.float32)
    order = np.argsort(-data.score)
    tp_c = np.cumsum(tp[order], axis=0)
    fp_c = np.cumsum(fp[order], axis=0)
    eps = np.finfo(np.float32).eps
    recalls = tp_c / np.maximum(len(data.gt), eps)
    precisions = tp_c / np.maximum(tp_c + fp_c, eps)
    return average_precision_area(recalls, precisions)


def _check_tokens(gts: Mapping, preds: Mapping) -> None:
    missing = [t for t in gts if t not in preds]
    extra = [t for t in preds if t not in gts]
    if missing or extra:
        raise ValueError(
            f"GT and predictions do not pair by sample_token: {len(missing)} GT sample(s) without "
            f"predictions {missing[:10]}{' ...' if len(missing) > 10 else ''}, {len(extra)} prediction "
            f"sample(s) without GT {extra[:10]}{' ...' if len(extra) > 10 else ''}"
        )


def evaluate(
    gts: Mapping[str, list],
    preds: Mapping[str, list],
    class_names: Sequence[str],
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    num_sample_pts: int = NUM_SAMPLE_PTS,
    progress: bool = False,
    code_size: int = 2,
) -> dict:
    """Official Chamfer AP (``code_size`` 3: the AV2 3-D evaluation, see the module docstring).

    gts: ``{token: [(cls, pts (n, >= code_size)), ...]}`` (its order is the dataset order);
    preds: ``{token: [(cls, score, pts (n, >= code_size)), ...]}`` with the same tokens;
    ``cls`` indexes ``class_names``.
    Returns ``{"AP": {class: {thr: ap}}, "AP_class": {class: ap}, "mAP": float,
    "num_gts": {class: int}, "num_dets": {class: int}}``.
    """
    if num_sample_pts < 2:
        raise ValueError("num_sample_pts must be at least 2")
    if code_size not in (2, 3):
        raise ValueError(f"code_size must be 2 or 3, got {code_size}")
    _check_tokens(gts, preds)
    tokens = list(gts)
    gt_list = [[(int(c), np.asarray(p, dtype=np.float64)) for c, p in gts[t]] for t in tokens]
    pred_list = [
        [(int(c), float(s), np.asarray(p, dtype=np.float64)) for c, s, p in preds[t]] for t in tokens
    ]
    for t, items in zip(tokens, gt_list):
        for c, p in items:
            if p.ndim != 2 or p.shape[0] < 2 or p.shape[1] < code_size:
                what = "(x, y)" if code_size == 2 else "(x, y, z)"
                raise ValueError(
                    f"GT of sample {t!r} (class {c}) needs >= 2 points of {what}, got shape {p.shape}"
                )
    for t, items in zip(tokens, pred_list):
        for c, _, p in items:
            if p.ndim == 2 and len(p) >= 2 and p.shape[1] < code_size:
                raise ValueError(
                    f"prediction of sample {t!r} (class {c}) needs points of {code_size} coordinates, "
                    f"got shape {p.shape}"
                )
    thresholds = [float(t) for t in thresholds]
    max_thr = max(thresholds)
    cls_aps = np.zeros((len(thresholds), len(class_names)), dtype=np.float64)
    num_gts, num_dets = {}, {}
    iterator = list(enumerate(class_names))
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="chamfer AP", unit="class")
    for ci, name in iterator:
        data = _class_data(gt_list, pred_list, ci, num_sample_pts, code_size)
        best, best_g = _nearest_eligible(data, max_thr)
        for ti, thr in enumerate(thresholds):
            cls_aps[ti, ci] = _class_ap(data, _tp_fp(data, best, best_g, thr))
        num_gts[name], num_dets[name] = int(len(data.gt)), int(len(data.pred))
    ap_class = cls_aps.mean(axis=0)
    return {
        "AP": {
            name: {thr: float(cls_aps[ti, ci]) for ti, thr in enumerate(thresholds)}
            for ci, name in enumerate(class_names)
        },
        "AP_class": {name: float(ap_class[ci]) for ci, name in enumerate(class_names)},
        "mAP": float(ap_class.mean()) if len(class_names) else 0.0,
        "num_gts": num_gts,
        "num_dets": num_dets,
    }
