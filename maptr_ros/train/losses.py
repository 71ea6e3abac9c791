"""MapTRv2 training losses (one-to-one set loss per decoder layer, one-to-many, dense losses).

* classification: sigmoid focal loss (gamma 2, alpha 0.25), one-hot targets, background all-zero,
  ``w_cls * sum / num_pos``;
* points: ``w_pts * sum |pred_n - tgt_n| / num_pos`` over the 20 x code normalised coordinates
  (code 2: x, y; code 3: x, y, z for 3-D maps, the height supervised like x and y);
* direction: ``w_dir * sum (1 - cos(d_pred, d_gt)) / num_pos`` over the 19 edge vectors in metres
  (3-D vectors for code 3);
* BEV / PV segmentation: BCE-with-logits (pos_weight 4 / 1), mean, weights 1 / 2;
* depth: ``w_depth * mean_valid -log p(gt bin)`` on 32x32 min-pooled GT depth.

``num_pos`` is the number of matched queries in the batch, averaged over processes when
``torch.distributed`` is initialised, clamped to >= 1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.distributed as dist
import torch.nn.functional as F

from ..model.decode import denormalize_points as denormalize_pts
from ..model.decode import normalize_points as normalize_pts
from .matcher import MatchConfig, hungarian_match


@dataclass
class LossConfig:
    """Loss weights and ablation switches (defaults = official MapTRv2 R50 config)."""

    cls_weight: float = 2.0
    pts_weight: float = 5.0
    dir_weight: float = 0.005
    dir_interval: int = 1
    focal_alpha: float = 0.25
    focal_gamma: float = 2.0
    match_cls_weight: float = 2.0
    match_pts_weight: float = 5.0
    bev_seg: bool = True
    bev_seg_weight: float = 1.0
    bev_seg_pos_weight: float = 4.0
    pv_seg: bool = True
    pv_seg_weight: float = 2.0
    pv_seg_pos_weight: float = 1.0
    depth: bool = True
    depth_weight: float = 3.0
    one2many: bool = True  # the model config decides whether the group exists at all
    lambda_one2many: float = 1.0
    aux_layers: bool = True  # loss on every decoder layer (official) or only the last

    def match_config(self) -> MatchConfig:
        return MatchConfig(self.match_cls_weight, self.match_pts_weight, self.focal_alpha, self.focal_gamma)


def reduce_mean(x: torch.Tensor) -> torch.Tensor:
    """Mean of a tensor over all processes (identity without torch.distributed)."""
    if dist.is_available() and dist.is_initialized():
        x = x.clone()
        dist.all_reduce(x)
        x = x / dist.get_world_size()
    return x


def sigmoid_focal_loss_sum(
    logits: torch.Tensor, targets: torch.Tensor, alpha: float, gamma: float
) -> torch.Tensor:
    """Summed sigmoid focal loss. logits, targets (M, C) -> scalar."""
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    pt = (1 - p) * targets + p * (1 - targets)
    w = (alpha * targets + (1 - alpha) * (1 - targets)) * pt.pow(gamma)
    return (ce * w).sum()


def dir_cos_loss_sum(pred_m: torch.Tensor, tgt_m: torch.Tensor, interval: int = 1) -> torch.Tensor:
    """Summed (1 - cos) between edge vectors. pred_m, tgt_m (M, P, code) metres -> scalar."""
    dp = pred_m[:, interval:] - pred_m[:, :-interval]
    dt = tgt_m[:, interval:] - tgt_m[:, :-interval]
    code = dp.shape[-1]
    cos = F.cosine_similarity(dp.reshape(-1, code), dt.reshape(-1, code), dim=1, eps=1e-8)
    return (1 - cos).sum()


def layer_set_loss(
    cls: torch.Tensor, pts: torch.Tensor, targets: Sequence[dict], pc_range, cfg: LossConfig, group: str = ""
) -> dict:
    """One decoder layer's set loss.

    cls (B, V, C) logits; pts (B, V, P, code) normalised; targets[b] = dict(labels<group> (G,) int64,
    orders<group> (G, O, P, code) metres padded with -10000), group "" (one-to-one) or "_one2many".
    Returns dict(cls, pts, dir) scalars.
    """
    B, V, C = cls.shape
    mcfg = cfg.match_config()
    cls_tgt = torch.zeros_like(cls)
    pos_pred, pos_tgt = [], []
    for b in range(B):
        labels = targets[b]["labels" + group]
        orders_m = targets[b]["orders" + group]
        orders_n = normalize_pts(orders_m, pc_range)
        q, g, o = hungarian_match(cls[b], pts[b], labels, orders_n, mcfg)
        if q.numel():
            cls_tgt[b, q, labels[g]] = 1.0
            pos_pred.append(pts[b, q])
            pos_tgt.append(orders_m[g, o])
    num_pos = sum(p.shape[0] for p in pos_pred)
    num_pos = reduce_mean(cls.new_tensor(float(num_pos))).clamp(min=1.0)
    loss_cls = (
        cfg.cls_weight * sigmoid_focal_loss_sum(cls, cls_tgt, cfg.focal_alpha, cfg.focal_gamma) / num_pos
    )
    if pos_pred:
        pred_n = torch.cat(pos_pred)
        tgt_m = torch.cat(pos_tgt)
        loss_pts = cfg.pts_weight * (pred_n - normalize_pts(tgt_m, pc_range)).abs().sum() / num_pos
        loss_dir = (
            cfg.dir_weight
            * dir_cos_loss_sum(denormalize_pts(pred_n, pc_range), tgt_m, cfg.dir_interval)
            / num_pos
        )
    else:  # keep the graph connected so every process runs the same backward
        loss_pts = pts.sum() * 0.0
        loss_dir = pts.sum() * 0.0
    return {
        "cls": torch.nan_to_num(loss_cls),
        "pts": torch.nan_to_num(loss_pts),
        "dir": torch.nan_to_num(loss_dir),
    }


def set_loss(
    cls_layers: torch.Tensor, pts_layers: torch.Tensor, targets, pc_range, cfg: LossConfig, group: str = ""
) -> dict:
    """Set loss over decoder layers. cls_layers (L, B, V, C), pts_layers (L, B, V, P, code).

    Keys: ``loss_cls``/``loss_pts``/``loss_dir`` for the last layer, ``d{i}.loss_*`` for the
    earlier ones (only the last when ``cfg.aux_layers`` is off), each followed by ``group``.
    """
    L = cls_layers.shape[0]
    layers = range(L) if cfg.aux_layers else [L - 1]
    out = {}
    for i in layers:
        losses = layer_set_loss(cls_layers[i], pts_layers[i], targets, pc_range, cfg, group)
        prefix = "" if i == L - 1 else f"d{i}."
        for k, v in losses.items():
            out[f"{prefix}loss_{k}{group}"] = v
    return out


def seg_loss(logits: torch.Tensor, mask: torch.Tensor, pos_weight: float) -> torch.Tensor:
    """Mean BCE-with-logits with a positive-class weight. logits, mask same shape."""
    return F.binary_cross_entropy_with_logits(
        logits, mask.to(logits.dtype), reduction="mean", pos_weight=logits.new_tensor(pos_weight)
    )


def depth_bin_targets(min_depth: torch.Tensor, dbound: Sequence[float], num_bins: int):
    """Bin index of the min-pooled GT depth. min_depth (...) metres, 0 = none -> (bins (...) int64, valid bool).

    Official: ``k = floor((d - (d0 - step)) / step)``, valid when 0 <= . < D + 1, one-hot over D + 1
    with column 0 dropped, i.e. bin ``k - 1`` for k in 1..D.
    """
    d0, _, step = dbound
    d = torch.where(min_depth > 0, min_depth, torch.full_like(min_depth, 1e5))
    k = (d - (d0 - step)) / step
    k = torch.where((k < num_bins + 1) & (k >= 0), k, torch.zeros_like(k)).long()
    return k - 1, k >= 1


def depth_loss(depth_logits: torch.Tensor, min_depth: torch.Tensor, dbound) -> torch.Tensor:
    """-log p(gt bin), mean over cells with a valid GT depth. depth_logits (B, N, D, fh, fw),
    min_depth (B, N, fh, fw) metres (0 = no depth)."""
    D = depth_logits.shape[2]
    bins, valid = depth_bin_targets(min_depth, dbound, D)
    logp = depth_logits.float().log_softmax(dim=2).clamp(min=-100.0)
    if not valid.any():
        return depth_logits.sum() * 0.0
    nll = -logp.permute(0, 1, 3, 4, 2)[valid].gather(1, bins[valid][:, None])
    return nll.sum() / valid.sum().clamp(min=1)


def dense_losses(out: dict, batch_targets: dict, cfg: LossConfig, dbound) -> dict:
    """Depth, BEV and PV segmentation losses (each only when switched on and present)."""
    losses = {}
    if cfg.depth and "depth_logits" in out and "min_depth" in batch_targets:
        losses["loss_depth"] = cfg.depth_weight * depth_loss(
            out["depth_logits"], batch_targets["min_depth"], dbound
        )
    if cfg.bev_seg and "bev_seg" in out and "bev_mask" in batch_targets:
        losses["loss_bev_seg"] = cfg.bev_seg_weight * seg_loss(
            out["bev_seg"], batch_targets["bev_mask"], cfg.bev_seg_pos_weight
        )
    if cfg.pv_seg and "pv_seg" in out and "pv_mask" in batch_targets:
        losses["loss_pv_seg"] = cfg.pv_seg_weight * seg_loss(
            out["pv_seg"], batch_targets["pv_mask"], cfg.pv_seg_pos_weight
        )
    return {k: torch.nan_to_num(v) for k, v in losses.items()}


def total_loss(
    out: dict, batch_targets: dict, cfg: LossConfig, pc_range, dbound
) -> tuple[torch.Tensor, dict]:
    """All MapTRv2 losses for one batch.

    out: the model's output dict (see DESIGN.md); batch_targets: dict(per_sample (list of dict with
    labels, orders, labels_one2many, orders_one2many), min_depth, bev_mask, pv_mask). Returns (sum, dict of parts).
    """
    per_sample = batch_targets["per_sample"]
    code = out["pts"].shape[-1]  # 2, or 3 for a 3-D map model (targets built with the same code)
    parts = set_loss(out["cls"], out["pts"][..., :code], per_sample, pc_range, cfg)
    if cfg.one2many and "cls_one2many" in out:
        o2m = set_loss(
            out["cls_one2many"], out["pts_one2many"][..., :code], per_sample, pc_range, cfg, group="_one2many"
        )
        parts.update({k: cfg.lambda_one2many * v for k, v in o2m.items()})
    parts.update(dense_losses(out, batch_targets, cfg, dbound))
    total = sum(parts.values())
    return total, parts
