"""The map decoder: post-norm layers with one of three self-attention modes, then cross-attention.

Queries are vector-major: query index ``q = v * P + p`` (instance v, point p); tensors are
sequence-first (V*P, B, C) as in the official code.

Self-attention modes:
* ``decoupled`` (MapTRv2 default): inter-instance attention (sequence = V instances, batch =
  P x B, masked between the one-to-one and one-to-many groups) then intra-instance attention
  (sequence = P points, batch = V x B).
* ``inter``: the inter-instance attention only.
* ``vanilla``: one attention over all V*P queries (MapTR v1), the group mask expanded per point.

Cross-attention kinds (``cfg.cross_attn``): ``bev`` (deformable on the BEV feature), ``pv``
(deformable on the camera features at the projected 3-D reference points) or ``hybrid`` (BEV then
PV in every layer, each followed by its LayerNorm).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from .attention import BEVDeformableAttention, PVDeformableAttention, SelfAttention, project_channel_first
from .decode import denormalize_points


@dataclass
class CameraContext:
    """What PV cross-attention reads: feats (B,N,C,fH,fW) image features, lidar2img (B,N,4,4)
    lidar -> padded input pixels, img_hw (Hp, Wp), pc_range (6,), ground_z: the height 2-D
    reference points are lifted to (lidar frame, metres)."""

    feats: torch.Tensor
    lidar2img: torch.Tensor
    img_hw: tuple[int, int]
    pc_range: tuple[float, ...]
    ground_z: float

    def reference_metres(self, ref: torch.Tensor) -> torch.Tensor:
        """ref (B, Q, code) normalised -> (B, Q, 3) metres; code 2 gets z = ground_z."""
        m = denormalize_points(ref.float(), self.pc_range)
        if m.shape[-1] == 2:
            m = torch.cat([m, torch.full_like(m[..., :1], self.ground_z)], -1)
        return m


class FFN(nn.Module):
    """mmcv FFN: ``x + Dropout(Linear(Dropout(ReLU(Linear(x)))))`` (keys ``layers.0.0``, ``layers.1``)."""

    def __init__(self, embed_dims: int, ffn_dims: int, dropout: float):
        super().__init__()
        self.layers = nn.Sequential(
            nn.Sequential(nn.Linear(embed_dims, ffn_dims), nn.ReLU(inplace=True), nn.Dropout(dropout)),
            nn.Linear(ffn_dims, embed_dims),
            nn.Dropout(dropout),
        )

    def forward(self, x):
        return x + self.layers(x)


def to_inter(t, num_vec):
    """(V*P, B, C) -> (V, P*B, C): sequence = instances, batch = (point index, sample)."""
    vp, b, c = t.shape
    return t.reshape(num_vec, (vp // num_vec) * b, c)


def to_intra(t, num_vec):
    """(V*P, B, C) -> (P, V*B, C): sequence = points of one instance, batch = (instance, sample)."""
    vp, b, c = t.shape
    p = vp // num_vec
    # contiguous: with B = 1 the reshape is a strided view, and linear layers on it would fall
    # back to a batched matmul that copies the weight once per point index
    return t.reshape(num_vec, p, b, c).transpose(0, 1).reshape(p, num_vec * b, c).contiguous()


def from_intra(t, num_vec):
    """Inverse of :func:`to_intra`: (P, V*B, C) -> (V*P, B, C)."""
    p, vb, c = t.shape
    b = vb // num_vec
    return t.reshape(p, num_vec, b, c).transpose(0, 1).reshape(num_vec * p, b, c).contiguous()


class DecoderLayer(nn.Module):
    """One decoder layer.

    forward(x (V*P,B,C), pos (V*P,B,C), ref (B,V*P,code) normalised, bev (B,H*W,C) or None,
    bev_hw, num_vec V, group_mask (V,V) bool or None, bev_value: the BEV cross-attention's
    projected value (B,C,H*W) or None, cams: :class:`CameraContext` (PV / hybrid)) -> (V*P,B,C).
    """

    def __init__(self, cfg):
        super().__init__()
        c, h, drop = cfg.embed_dims, cfg.num_heads, cfg.dropout
        self.mode = cfg.self_attn_mode
        self.attn_inst = SelfAttention(c, h, drop)  # inter-instance, or all queries (vanilla)
        self.norm_inst = nn.LayerNorm(c)
        if self.mode == "decoupled":
            self.attn_pts = SelfAttention(c, h, drop)
            self.norm_pts = nn.LayerNorm(c)
        self.cross_kind = cfg.cross_attn
        if self.cross_kind in ("bev", "hybrid"):
            self.cross_attn = BEVDeformableAttention(c, h, cfg.num_points_deform, drop)
            self.norm_cross = nn.LayerNorm(c)
        if self.cross_kind in ("pv", "hybrid"):
            self.pv_attn = PVDeformableAttention(c, h, cfg.num_points_deform, drop)
            self.norm_pv = nn.LayerNorm(c)
        self.ffn = FFN(c, cfg.ffn_dims, drop)
        self.norm_ffn = nn.LayerNorm(c)

    def forward(self, x, pos, ref, bev, bev_hw, num_vec: int, group_mask=None, bev_value=None, cams=None):
        if self.mode == "vanilla":
            mask = None
            if group_mask is not None:
                p = x.shape[0] // num_vec
                mask = group_mask.repeat_interleave(p, 0).repeat_interleave(p, 1)
            x = self.attn_inst(x, pos, mask)
        else:
            x = self.attn_inst(to_inter(x, num_vec), to_inter(pos, num_vec), group_mask)
            x = x.reshape(pos.shape)
        x = self.norm_inst(x)
        if self.mode == "decoupled":
            x = self.attn_pts(to_intra(x, num_vec), to_intra(pos, num_vec))
            x = self.norm_pts(from_intra(x, num_vec))
        if self.cross_kind in ("bev", "hybrid"):
            x = self.norm_cross(self.cross_attn(x, pos, ref, bev, bev_hw, bev_value))  # reads x, y
        if self.cross_kind in ("pv", "hybrid"):
            pts = cams.reference_metres(ref)
            x = self.norm_pv(self.pv_attn(x, pos, pts, cams.feats, cams.lidar2img, cams.img_hw))
        return self.norm_ffn(self.ffn(x))


def inverse_sigmoid(x, eps: float = 1e-5):
    x = x.clamp(0, 1)
    return torch.log(x.clamp(min=eps) / (1 - x).clamp(min=eps))


class MapDecoder(nn.Module):
    """Stack of layers with per-layer reference refinement.

    forward(query, pos (V*P,B,C), ref0 (B,V*P,code) in [0,1], bev (B,H*W,C) or None (BEV-free),
    bev_hw, num_vec, reg_branches [L callables (…,C)->(…,code)], group_mask, cams
    (:class:`CameraContext`, PV / hybrid cross-attention)) ->
    (hidden: list (L) of (B, V*P, C), points (L, B, V*P, code)) with
    ``points_l = sigmoid(reg_l(h_l) + inverse_sigmoid(ref_l))`` and ``ref_{l+1} = points_l.detach()``.
    """

    def __init__(self, cfg):
        super().__init__()
        self.layers = nn.ModuleList([DecoderLayer(cfg) for _ in range(cfg.num_layers)])

    def forward(
        self,
        query,
        pos,
        ref,
        bev,
        bev_hw,
        num_vec: int,
        reg_branches: list[Callable],
        group_mask: torch.Tensor | None = None,
        cams: CameraContext | None = None,
    ) -> tuple[list[torch.Tensor], torch.Tensor]:
        hidden, points = [], []
        x = query
        if self.layers[0].cross_kind != "pv":  # every layer's BEV value projection in one matmul
            values = project_channel_first([layer.cross_attn.value_proj for layer in self.layers], bev)
        else:
            values = [None] * len(self.layers)
        for layer, reg, value in zip(self.layers, reg_branches, values):
            x = layer(x, pos, ref, bev, bev_hw, num_vec, group_mask, value, cams)
            h = x.transpose(0, 1).contiguous()  # (B, V*P, C)
            # refinement in float32 (under bf16 autocast the points would lose ~0.2 m)
            pts = torch.sigmoid(reg(h).float() + inverse_sigmoid(ref.float()))
            hidden.append(h)
            points.append(pts)
            ref = pts.detach()
        return hidden, torch.stack(points)
