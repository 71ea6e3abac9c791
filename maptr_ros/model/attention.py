"""Attention blocks of the map decoder: deformable BEV cross-attention and masked self-attention."""
from __future__ import annotations

import math
from typing import Optional

import torch
import torch.nn.functional as F
from torch import nn


def deformable_sample(value, spatial_hw, sampling_locations, attention_weights):
    """Single-level multi-scale deformable attention core (the official op's semantics).

    value (B, H*W, heads, d) [row-major, index r*W + c]; spatial_hw (H, W);
    sampling_locations (B, Q, heads, P, 2) normalised (x over W, y over H) in [0, 1];
    attention_weights (B, Q, heads, P) -> (B, Q, heads*d).
    Bilinear ``grid_sample(2*loc - 1, align_corners=False, padding_mode='zeros')``, computed in
    float32 (or float64) even under autocast (bf16 locations would be off by ~0.2 BEV cells).
    """
    b, _, heads, d = value.shape
    h, w = spatial_hw
    _, q, _, p, _ = sampling_locations.shape
    dt = torch.promote_types(value.dtype, torch.float32)
    with torch.autocast(value.device.type, enabled=False):
        v = value.to(dt).permute(0, 2, 3, 1).reshape(b * heads, d, h, w)
        grid = (2 * sampling_locations.to(dt) - 1).permute(0, 2, 1, 3, 4).reshape(b * heads, q, p, 2)
        sampled = F.grid_sample(v, grid, mode="bilinear", padding_mode="zeros",
                                align_corners=False)                           # (B*h, d, Q, P)
        wts = attention_weights.to(dt).permute(0, 2, 1, 3).reshape(b * heads, 1, q, p, 1)
        # weighted sum over the P points as a matmul: no (B*h, d, Q, P) product tensor
        out = (sampled.unsqueeze(-2) @ wts).view(b * heads, d, q)                # (B*h, d, Q)
    return out.view(b, heads * d, q).transpose(1, 2).to(value.dtype)


class BEVDeformableAttention(nn.Module):
    """``CustomMSDeformableAttention`` with one level.

    forward(query (Q,B,C), query_pos (Q,B,C), reference (B,Q,2) normalised, value (B,H*W,C),
    spatial_hw (H,W)) -> (Q,B,C) = query + dropout(output_proj(sampled)).
    """

    def __init__(self, embed_dims: int, num_heads: int, num_points: int = 4, dropout: float = 0.1):
        super().__init__()
        self.embed_dims, self.num_heads, self.num_points = embed_dims, num_heads, num_points
        self.sampling_offsets = nn.Linear(embed_dims, num_heads * num_points * 2)
        self.attention_weights = nn.Linear(embed_dims, num_heads * num_points)
        self.value_proj = nn.Linear(embed_dims, embed_dims)
        self.output_proj = nn.Linear(embed_dims, embed_dims)
        self.dropout = nn.Dropout(dropout)
        self.init_weights()

    def init_weights(self):
        nn.init.zeros_(self.sampling_offsets.weight)
        theta = torch.arange(self.num_heads, dtype=torch.float32) * (2.0 * math.pi / self.num_heads)
        grid = torch.stack([theta.cos(), theta.sin()], -1)
        grid = grid / grid.abs().max(-1, keepdim=True)[0]
        grid = grid.view(self.num_heads, 1, 2).repeat(1, self.num_points, 1)
        grid = grid * torch.arange(1, self.num_points + 1, dtype=torch.float32).view(1, -1, 1)
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(grid.flatten())
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        for lin in (self.value_proj, self.output_proj):
            nn.init.xavier_uniform_(lin.weight)
            nn.init.zeros_(lin.bias)

    def forward(self, query, query_pos, reference, value, spatial_hw):
        identity = query
        q = (query + query_pos).transpose(0, 1).contiguous()                    # (B, Q, C)
        b, nq, _ = q.shape
        h, w = spatial_hw
        v = self.value_proj(value).view(b, h * w, self.num_heads, -1)
        off = self.sampling_offsets(q).view(b, nq, self.num_heads, self.num_points, 2)
        wts = self.attention_weights(q).view(b, nq, self.num_heads, self.num_points).softmax(-1)
        normalizer = off.new_tensor([w, h])
        loc = reference[:, :, None, None, :2].float() + off.float() / normalizer.float()
        out = self.output_proj(deformable_sample(v, (h, w), loc, wts))
        return identity + self.dropout(out.transpose(0, 1))


class SelfAttention(nn.Module):
    """mmcv ``MultiheadAttention``: ``q + dropout(MHA(q + pos, q + pos, q, attn_mask))``.

    forward(x (L, S, C), pos (L, S, C), attn_mask (L, L) bool or None, True = blocked).
    The wrapped ``nn.MultiheadAttention`` is named ``attn`` (official parameter names).
    """

    def __init__(self, embed_dims: int, num_heads: int, dropout: float = 0.1):
        super().__init__()
        self.attn = nn.MultiheadAttention(embed_dims, num_heads, dropout=dropout)
        self.proj_drop = nn.Dropout(dropout)

    def forward(self, x, pos, attn_mask: Optional[torch.Tensor] = None):
        qk = x + pos
        out = self.attn(qk, qk, x, attn_mask=attn_mask, need_weights=False)[0]
        return x + self.proj_drop(out)
