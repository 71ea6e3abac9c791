"""Model outputs -> map elements in metres (the official NMS-free coder), and the point normalisation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .config import ModelConfig


@dataclass
class Prediction:
    """One sample's decoded elements: labels (K,) int64, scores (K,) float32,
    pts (K, P, code) float32 in metres, LiDAR frame. Sorted by descending score."""

    labels: np.ndarray
    scores: np.ndarray
    pts: np.ndarray

    def __len__(self):
        return len(self.labels)


def _range_lo_size(pc_range, code: int, like):
    idx = [0, 1, 2][:code]
    if isinstance(like, np.ndarray):
        r = np.asarray(pc_range, like.dtype)
    else:
        r = torch.as_tensor(pc_range, dtype=like.dtype, device=like.device)
    lo = r[idx]
    return lo, r[[i + 3 for i in idx]] - lo


def denormalize_points(pts, pc_range):
    """Normalised (..., code) in [0,1] -> metres: ``x = x_n * (x_max - x_min) + x_min`` (same y, z);
    a torch tensor or a numpy array, returned as the same kind."""
    lo, size = _range_lo_size(pc_range, pts.shape[-1], pts)
    return pts * size + lo


def normalize_points(pts: torch.Tensor, pc_range) -> torch.Tensor:
    """Metres (..., code) -> normalised: ``x_n = (x - x_min) / (x_max - x_min)`` (same y, z)."""
    lo, size = _range_lo_size(pc_range, pts.shape[-1], pts)
    return (pts - lo) / size


@torch.no_grad()
def decode(
    cls: torch.Tensor, pts: torch.Tensor, cfg: ModelConfig, max_num: int | None = None
) -> list[Prediction]:
    """cls (B,V,C) logits, pts (B,V,P,code) normalised -> list (B) of Prediction.

    Top-k (k = ``max_num`` or ``cfg.max_num``) over the flattened sigmoid scores (V*C);
    label = index % C, query = index // C (a query can appear with several labels);
    no score threshold. Take the last decoder layer: ``decode(out["cls"][-1], out["pts"][-1], cfg)``.
    """
    if cls.dim() != 3 or pts.dim() != 4 or cls.shape[:2] != pts.shape[:2]:
        raise ValueError(
            f"decode: expected cls (B,V,C) and pts (B,V,P,code), got "
            f"{tuple(cls.shape)} and {tuple(pts.shape)}"
        )
    b, v, c = cls.shape
    k = min(max_num or cfg.max_num, v * c)
    scores, idx = cls.float().sigmoid().flatten(1).topk(k, dim=1)
    # the rest in numpy: a few microseconds an operation where torch takes tens
    scores, idx = scores.cpu().numpy(), idx.cpu().numpy()
    labels, query = idx % c, idx // c
    metres = denormalize_points(pts.detach().float().cpu().numpy(), cfg.pc_range)
    return [
        Prediction(labels=labels[i].astype(np.int64), scores=scores[i], pts=metres[i, query[i]])
        for i in range(b)
    ]
