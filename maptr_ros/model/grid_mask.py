"""GridMask image augmentation as the official detector applies it in training.

Settings of MapTRv2: use_h, use_w, rotate=1 (no rotation), offset=False, ratio=0.5, mode=1,
prob=0.7. One mask for the whole batch; mode 1 keeps the stripes and zeroes the grid squares.
"""

from __future__ import annotations

import numpy as np
import torch


def grid_mask(
    x: torch.Tensor, rng: np.random.Generator, prob: float = 0.7, ratio: float = 0.5
) -> torch.Tensor:
    """x (..., H, W) -> x times one random grid mask (or x unchanged with probability 1 - prob)."""
    if rng.random() > prob:
        return x
    h, w = x.shape[-2:]
    hh, ww = int(1.5 * h), int(1.5 * w)
    d = int(rng.integers(2, h))
    stripe = min(max(int(d * ratio + 0.5), 1), d - 1)
    keep = np.zeros((hh, ww), np.float32)
    st_h, st_w = int(rng.integers(d)), int(rng.integers(d))
    for i in range(hh // d):
        s = d * i + st_h
        keep[s : min(s + stripe, hh), :] = 1.0
    for i in range(ww // d):
        s = d * i + st_w
        keep[:, s : min(s + stripe, ww)] = 1.0
    top, left = (hh - h) // 2, (ww - w) // 2
    mask = torch.from_numpy(np.ascontiguousarray(keep[top : top + h, left : left + w]))
    return x * mask.to(x.device, x.dtype)
