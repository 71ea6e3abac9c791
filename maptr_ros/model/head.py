"""Prediction branches of the map head: per-layer classification / point regression, dense seg heads."""

from __future__ import annotations

import math

import torch
from torch import nn


def cls_branch(embed_dims: int, num_classes: int, num_fcs: int = 2) -> nn.Sequential:
    """``(Linear -> LN -> ReLU) x num_fcs -> Linear(num_classes)``, last bias at prior 0.01."""
    layers = []
    for _ in range(num_fcs):
        layers += [nn.Linear(embed_dims, embed_dims), nn.LayerNorm(embed_dims), nn.ReLU(inplace=True)]
    last = nn.Linear(embed_dims, num_classes)
    nn.init.constant_(last.bias, -math.log((1 - 0.01) / 0.01))
    return nn.Sequential(*layers, last)


def reg_branch(embed_dims: int, code_size: int, num_fcs: int = 2) -> nn.Sequential:
    """``(Linear -> ReLU) x num_fcs -> Linear(code_size)`` (default torch init)."""
    layers = []
    for _ in range(num_fcs):
        layers += [nn.Linear(embed_dims, embed_dims), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(embed_dims, code_size))


def seg_head(embed_dims: int, num_classes: int = 1) -> nn.Sequential:
    """``Conv3x3 (no bias) -> ReLU -> Conv1x1``: (B, C, h, w) -> (B, num_classes, h, w) logits."""
    return nn.Sequential(
        nn.Conv2d(embed_dims, embed_dims, 3, padding=1, bias=False),
        nn.ReLU(inplace=True),
        nn.Conv2d(embed_dims, num_classes, 1),
    )


def class_scores(hidden: torch.Tensor, branch: nn.Module, num_vec: int) -> torch.Tensor:
    """hidden (B, V*P, C) -> class logits (B, V, num_classes) from the mean over each instance's points."""
    b, vp, c = hidden.shape
    return branch(hidden.view(b, num_vec, vp // num_vec, c).mean(2))
