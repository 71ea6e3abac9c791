"""Ground-truth tensors for training, built from a sample dict (DESIGN.md "data").

* set targets (rebuilt every time a sample is drawn, since the polygon-order subset is random):
  ``labels`` (G,), ``orders`` (G, O, P, 2) metres, and the one-to-many copies
  ``labels_one2many`` (K*G,), ``orders_one2many`` (K*G, O, P, 2) (GT list repeated K times,
  ``[g0..gG-1] x K``, each copy with its own draw);
* dense targets (fixed per frame, so they can be cached): ``min_depth`` (N, fh, fw) the smallest
  non-zero GT depth of each feature cell, ``bev_mask`` (1, bev_h, bev_w), ``pv_mask`` (N, 1, fh, fw).
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np
import torch

from ..model.config import ModelConfig
from ..model.preprocess import image_geometry, lidar2img
from .permutations import build_gt_orders

NO_DEPTH = 1e5


def min_pool_depth(depth: np.ndarray, cfg: ModelConfig) -> np.ndarray:
    """Per feature cell, the smallest non-zero depth (0 where a cell has none).

    depth (N, H, W) metres at the image's own size -> (N, fh, fw) float32 on the padded network
    input grid (nearest-neighbour resize to ``cfg.input_size``, zero padding, stride blocks).
    """
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 3:
        raise ValueError(f"depth must be (N, H, W), got shape {depth.shape}")
    w, h = cfg.input_size
    pw, ph = cfg.padded_size
    s = cfg.feat_down_sample
    out = np.zeros((depth.shape[0], ph // s, pw // s), np.float32)
    for i, d in enumerate(depth):
        if d.shape != (h, w):
            d = cv2.resize(d, (w, h), interpolation=cv2.INTER_NEAREST)
        pad = np.zeros((ph, pw), np.float32)
        pad[:h, :w] = d
        pad = np.where(pad > 0, pad, NO_DEPTH).reshape(ph // s, s, pw // s, s).min(axis=(1, 3))
        out[i] = np.where(pad < NO_DEPTH, pad, 0.0)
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
    l2i = lidar2img(np.stack([g[0] for g in geo]), np.asarray(sample["cam2ego"]),
                    np.asarray(sample["lidar2ego"]), np.stack([g[1] for g in geo]))
    if sample.get("depth") is not None:
        min_depth = min_pool_depth(sample["depth"], cfg)
    else:
        min_depth = np.zeros((n, fh, fw), np.float32)
    return {
        "min_depth": min_depth,
        "bev_mask": np.asarray(dense_gt.bev_mask(vecs, cfg.bev_h, cfg.bev_w, cfg.pc_range), np.uint8),
        "pv_mask": np.asarray(dense_gt.pv_mask(vecs, l2i, fh, fw, cfg.feat_down_sample), np.uint8),
    }


def set_targets(vectors: Sequence[dict], cfg: ModelConfig, perm_mode: str = "v2",
                max_orders: int = 19, rng: np.random.Generator | None = None) -> dict:
    """Labels and padded point orders (torch tensors) for the one-to-one and one-to-many groups."""
    vecs = model_vectors(vectors, cfg)
    kw = dict(pc_range=cfg.pc_range, num_pts=cfg.num_pts, max_orders=max_orders, mode=perm_mode, rng=rng)
    labels, orders, _ = build_gt_orders(vecs, **kw)
    out = {"labels": torch.from_numpy(labels), "orders": torch.from_numpy(orders)}
    if cfg.one2many and cfg.num_vec_one2many > 0:
        labels_m, orders_m, _ = build_gt_orders(list(vecs) * cfg.k_one2many, **kw)
        out["labels_one2many"] = torch.from_numpy(labels_m)
        out["orders_one2many"] = torch.from_numpy(orders_m)
    return out
