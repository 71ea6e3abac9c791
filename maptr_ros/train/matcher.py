"""Hierarchical bipartite matching of MapTRv2 (instance level + point-order level).

Instance level: ``cost[q, g] = w_cls * focal_cost[q, label_g] + w_pts * min_o L1(pred_q, gt_{g,o})``
solved by the Hungarian algorithm (``scipy.optimize.linear_sum_assignment``); point level: the
order ``o`` that minimises the L1 cost is the regression target of the matched query.
Everything is vectorised over queries x GT x orders (one ``torch.cdist``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment


@dataclass
class MatchConfig:
    """Matching cost weights (official ``MapTRAssigner``)."""

    cls_weight: float = 2.0
    pts_weight: float = 5.0
    alpha: float = 0.25
    gamma: float = 2.0


def focal_class_cost(cls_logits: torch.Tensor, gt_labels: torch.Tensor, cfg: MatchConfig) -> torch.Tensor:
    """FocalLossCost. cls_logits (V, C), gt_labels (G,) -> (V, G)."""
    p = cls_logits.sigmoid()
    neg = -(1 - p + 1e-12).log() * (1 - cfg.alpha) * p.pow(cfg.gamma)
    pos = -(p + 1e-12).log() * cfg.alpha * (1 - p).pow(cfg.gamma)
    return (pos[:, gt_labels] - neg[:, gt_labels]) * cfg.cls_weight


def ordered_pts_cost(pts_pred: torch.Tensor, gt_orders: torch.Tensor, cfg: MatchConfig) -> torch.Tensor:
    """OrderedPtsL1Cost. pts_pred (V, P, code), gt_orders (G, O, P, code) (same normalisation)
    -> (V, G, O); code 2 or 3 (3-D maps: the height counts like x and y)."""
    V = pts_pred.shape[0]
    G, O = gt_orders.shape[:2]
    d = torch.cdist(pts_pred.reshape(V, -1), gt_orders.reshape(G * O, -1), p=1)
    return d.view(V, G, O) * cfg.pts_weight


@torch.no_grad()
def hungarian_match(
    cls_logits: torch.Tensor,
    pts_pred: torch.Tensor,
    gt_labels: torch.Tensor,
    gt_orders: torch.Tensor,
    cfg: MatchConfig = MatchConfig(),
):
    """Match V queries of one sample to its G GT elements.

    cls_logits (V, C); pts_pred (V, P, code) normalised; gt_labels (G,) int64; gt_orders (G, O, P, code)
    normalised (padding rows stay far away, so they never win the order minimum).
    Returns (query_idx (M,), gt_idx (M,), order_idx (M,)) int64 tensors, M = min(V, G);
    all empty when G == 0.
    """
    device = cls_logits.device
    G = gt_labels.shape[0]
    if G == 0:
        empty = torch.zeros(0, dtype=torch.long, device=device)
        return empty, empty, empty
    cls_logits = cls_logits.detach().float()
    pts_pred = pts_pred.detach().float()
    pts_all = ordered_pts_cost(pts_pred, gt_orders.float(), cfg)
    pts_cost, order = pts_all.min(dim=2)
    cost = focal_class_cost(cls_logits, gt_labels, cfg) + pts_cost
    cost = torch.nan_to_num(cost, nan=1e8, posinf=1e8, neginf=-1e8).cpu().numpy()
    q, g = linear_sum_assignment(cost)
    q = torch.as_tensor(q, dtype=torch.long, device=device)
    g = torch.as_tensor(g, dtype=torch.long, device=device)
    return q, g, order[q, g]


def match_costs_numpy(cls_logits, pts_pred, gt_labels, gt_orders, cfg: MatchConfig = MatchConfig()):
    """Full (V, G) cost and (V, G) best order as numpy arrays (for inspection and tests)."""
    pts_all = ordered_pts_cost(torch.as_tensor(pts_pred).float(), torch.as_tensor(gt_orders).float(), cfg)
    pts_cost, order = pts_all.min(dim=2)
    cls_cost = focal_class_cost(torch.as_tensor(cls_logits).float(), torch.as_tensor(gt_labels).long(), cfg)
    return (cls_cost + pts_cost).numpy(), pts_cost.numpy(), order.numpy().astype(np.int64)
