"""Ground-truth tensors for training, built from a sample dict (DESIGN.md "data").

* set targets (rebuilt every time a sample is drawn, since the polygon-order subset is random):
  ``labels`` (G,), ``orders`` (G, O, P, code) metres, and the one-to-many copies
  ``labels_one2many`` (K*G,), ``orders_one2many`` (K*G, O, P, code) (GT list repeated K times,
  ``[g0..gG-1] x K``, each copy with its own draw);
* dense targets (fixed per frame, so they can be cached): ``min_depth`` (N, fh, fw) the smallest
  non-zero GT depth of each feature cell, ``bev_mask`` (1, bev_h, bev_w), ``pv_mask`` (N, 1, fh, fw).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ..geometry import lidar2img
from ..model.config import ModelConfig
from ..model.preprocess import image_geometry, pad_to_square
from .permutations import build_gt_orders

NO_DEPTH = 1e5


def min_pool_depth(depth: np.ndarray, cfg: ModelConfig) -> np.ndarray:
    """Per feature cell, the smallest non-zero depth (0 where a cell has none).

    depth (N, H, W) metres at the image's own size (dense or sparse) -> (N, fh, fw) float32 on the
    padded network input grid. A pixel (r, c) belongs to the cell of its centre after the resize to
    ``cfg.input_size``; the padding rows / columns have no depth.
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 3:
        raise ValueError(f"depth must be (N, H, W), got shape {depth.shape}")
    if cfg.pad_square and depth.shape[1] != depth.shape[2]:  # the images' padding has no depth
        depth = np.stack([pad_to_square(d) for d in depth])
    n, h0, w0 = depth.shape
    w, h = cfg.input_size
    pw, ph = cfg.padded_size
    s = cfg.feat_down_sample
    if (h0, w0) == (h, w):  # at the input size: plain block minimum
        pad = np.full((n, ph, pw), NO_DEPTH, np.float32)
        pad[:, :h, :w] = np.where(depth > 0, depth, NO_DEPTH)
        out = pad.reshape(n, ph // s, s, pw // s, s).min(axis=(2, 4))
    else:
        out = np.full((n, ph // s, pw // s), NO_DEPTH, np.float32)
        rows = (np.floor((np.arange(h0) + 0.5) * h / h0).astype(np.int64)) // s
        cols = (np.floor((np.arange(w0) + 0.5) * w / w0).astype(np.int64)) // s
        for i, d in enumerate(depth):
            v, u = np.nonzero(d > 0)
            np.minimum.at(out[i], (rows[v], cols[u]), d[v, u])
    return np.where(out < NO_DEPTH, out, 0.0).astype(np.float32)


def lidar_depth_maps(
    points: np.ndarray,
    cam2lidar: np.ndarray,
    intrinsics: np.ndarray,
    image_hw: tuple,
    dmin: float = 1.0,
    dmax: float = 35.0,
) -> np.ndarray:
    """Sparse depth images from LiDAR points (the official ``CustomPointToMultiViewDepth``).

    points (n, 3+) in the LiDAR frame; cam2lidar (N, 4, 4); intrinsics (N, 3, 3) for images of
    size image_hw = (H, W) -> (N, H, W) float32: per pixel (rounded projection) the nearest point's
    depth in [dmin, dmax), 0 elsewhere.
    """
    h, w = image_hw
    pts = np.concatenate([np.asarray(points, np.float64)[:, :3], np.ones((len(points), 1))], axis=1)
    out = np.zeros((len(cam2lidar), h, w), np.float32)
    for i, (c2l, k) in enumerate(zip(np.asarray(cam2lidar, np.float64), np.asarray(intrinsics, np.float64))):
        cam = (np.linalg.inv(c2l) @ pts.T)[:3]
        d = cam[2]
        keep = (d >= dmin) & (d < dmax)
        uv = k @ cam[:, keep]
        u = np.round(uv[0] / uv[2]).astype(np.int64)
        v = np.round(uv[1] / uv[2]).astype(np.int64)
        d = d[keep]
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        u, v, d = u[inside], v[inside], d[inside]
        order = np.argsort(-d)  # far first, so the nearest point is written last
        out[i, v[order], u[order]] = d[order]
    return out


def model_vectors(vectors: Sequence[dict], cfg: ModelConfig) -> list:
    """The GT elements of the classes the model predicts."""
    return [v for v in vectors if int(v["cls"]) < cfg.num_classes]


def dense_targets(sample: dict, cfg: ModelConfig) -> dict:
    """min_depth (N, fh, fw) float32 (zeros without a depth map), bev_mask (1, bev_h, bev_w) uint8,
    pv_mask (N, 1, fh, fw) uint8 for one sample."""
    from ..data import dense_gt

    n = len(sample["images"])
    fw, fh = cfg.feat_size
    vecs = model_vectors(sample["vectors"], cfg)
    geo = [image_geometry(im.shape[:2], k, cfg) for im, k in zip(sample["images"], sample["intrinsics"])]
    l2i = lidar2img(
        np.stack([g[0] for g in geo]),
        np.asarray(sample["cam2ego"]),
        np.asarray(sample["lidar2ego"]),
        np.stack([g[1] for g in geo]),
    )
    if sample.get("depth") is not None:
        min_depth = min_pool_depth(sample["depth"], cfg)
    else:
        min_depth = np.zeros((n, fh, fw), np.float32)
    return {
        "min_depth": min_depth,
        "bev_mask": np.asarray(dense_gt.bev_mask(vecs, cfg.bev_h, cfg.bev_w, cfg.pc_range), np.uint8),
        "pv_mask": np.asarray(dense_gt.pv_mask(vecs, l2i, fh, fw, cfg.feat_down_sample), np.uint8),
    }


def set_targets(
    vectors: Sequence[dict],
    cfg: ModelConfig,
    perm_mode: str = "v2",
    max_orders: int = 19,
    rng: np.random.Generator | None = None,
) -> dict:
    """Labels and padded point orders (torch tensors) for the one-to-one and one-to-many groups."""
    vecs = model_vectors(vectors, cfg)
    kw = dict(
        pc_range=cfg.pc_range,
        num_pts=cfg.num_pts,
        max_orders=max_orders,
        mode=perm_mode,
        rng=rng,
        code=cfg.code_size,
    )
    labels, orders, _ = build_gt_orders(vecs, **kw)
    out = {"labels": torch.from_numpy(labels), "orders": torch.from_numpy(orders)}
    if cfg.one2many and cfg.num_vec_one2many > 0:
        labels_m, orders_m, _ = build_gt_orders(list(vecs) * cfg.k_one2many, **kw)
        out["labels_one2many"] = torch.from_numpy(labels_m)
        out["orders_one2many"] = torch.from_numpy(orders_m)
    return out
