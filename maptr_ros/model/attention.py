"""Attention blocks of the map decoder: deformable BEV and PV (camera) cross-attention, masked
self-attention."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def deformable_sample(value, spatial_hw, sampling_locations, attention_weights):
    """Single-level multi-scale deformable attention core (the official op's semantics).

    value (B, heads*d, H*W) channel-first [head-major channels, row-major pixels r*W + c];
    spatial_hw (H, W); sampling_locations (B, Q, heads, P, 2) normalised (x over W, y over H) in
    [0, 1]; attention_weights (B, Q, heads, P) -> (B, Q, heads*d).
    Bilinear ``grid_sample(2*loc - 1, align_corners=False, padding_mode='zeros')``, computed in
    float32 (or float64) even under autocast (bf16 locations would be off by ~0.2 BEV cells).
    """
    b, c, _ = value.shape
    h, w = spatial_hw
    _, q, heads, p, _ = sampling_locations.shape
    d = c // heads
    dt = torch.promote_types(value.dtype, torch.float32)
    with torch.autocast(value.device.type, enabled=False):
        v = value.to(dt).reshape(b * heads, d, h, w)  # a view
        # grid rows = the P points, columns = the Q queries: each point's samples are then a
        # contiguous (B*h, d, Q) slice, summed in place (no (B*h, d, Q, P) product tensor)
        grid = (2 * sampling_locations.to(dt) - 1).permute(0, 2, 3, 1, 4).reshape(b * heads, p, q, 2)
        sampled = F.grid_sample(
            v, grid, mode="bilinear", padding_mode="zeros", align_corners=False
        )  # (B*h, d, P, Q)
        wts = attention_weights.to(dt).permute(0, 2, 3, 1).reshape(b * heads, 1, p, q)
        if torch.onnx.is_in_onnx_export():  # one Mul + ReduceSum, not a Gather per point
            out = (sampled * wts).sum(2)
        else:
            out = sampled[:, :, 0] * wts[:, :, 0]
            for i in range(1, p):
                out.addcmul_(sampled[:, :, i], wts[:, :, i])  # (B*h, d, Q)
    return out.view(b, c, q).transpose(1, 2).to(value.dtype)


def project_channel_first(linears, x):
    """Several linear layers on the same input, transposed: x (B, L, C_in) -> list of
    (B, C_out_i, L), ``W_i @ x_b^T + b_i`` per sample.

    One matmul with the stacked weights (the map decoder projects its BEV value for all its layers
    at once), and no (L, C) result is ever transposed: a bf16 transpose copy of the 5000 x 256 BEV
    value costs more on the CPU than the projection itself.
    """
    w = torch.cat([lin.weight for lin in linears]) if len(linears) > 1 else linears[0].weight
    b = torch.cat([lin.bias for lin in linears]) if len(linears) > 1 else linears[0].bias
    # batched, not per sample: in an exported graph the transpose then meets the one that made
    # ``x`` from a channel-first map, and the two cancel
    out = torch.matmul(w, x.transpose(1, 2)) + b[:, None]  # (B, sum C_out, L)
    return list(out.split([lin.out_features for lin in linears], dim=1))


class BEVDeformableAttention(nn.Module):
    """``CustomMSDeformableAttention`` with one level.

    forward(query (Q,B,C), query_pos (Q,B,C), reference (B,Q,2) normalised, value (B,H*W,C),
    spatial_hw (H,W), projected: value_proj(value) as (B,C,H*W) if already computed, else None)
    -> (Q,B,C) = query + dropout(output_proj(sampled)).
    The value projection is computed transposed, ``W @ value^T`` (B, C, H*W), which is the
    channel-first layout ``grid_sample`` reads, so the (B, H*W, C) projection is never permuted.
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

    def forward(self, query, query_pos, reference, value, spatial_hw, projected=None):
        identity = query
        q = (query + query_pos).transpose(0, 1).contiguous()  # (B, Q, C)
        b, nq, _ = q.shape
        h, w = spatial_hw
        v = project_channel_first([self.value_proj], value)[0] if projected is None else projected
        heads, pts = self.num_heads, self.num_points
        f32 = dict(dtype=torch.float32, memory_format=torch.contiguous_format)
        # offsets and weights laid out (B, heads, P, Q): what deformable_sample reads, so its
        # reshapes are views, and the softmax over P runs on a strided axis (vectorised over Q:
        # six times faster on the CPU than a softmax over a last axis of 4)
        off = self.sampling_offsets(q).view(b, nq, heads, pts, 2).permute(0, 2, 3, 1, 4).to(**f32)
        wts = self.attention_weights(q).view(b, nq, heads, pts).permute(0, 2, 3, 1).to(**f32)
        wts = wts.softmax(2)
        normalizer = torch.tensor([w, h], dtype=torch.float32, device=q.device)
        loc = reference[:, None, None, :, :2].float() + off / normalizer  # (B, heads, P, Q, 2)
        out = deformable_sample(v, (h, w), loc.permute(0, 3, 1, 2, 4), wts.permute(0, 3, 1, 2))
        out = self.output_proj(out)
        return identity + self.dropout(out.transpose(0, 1))


def project_to_cameras(points: torch.Tensor, lidar2img: torch.Tensor, img_hw, eps: float = 1e-5):
    """Lidar-frame points into every camera of the padded network input.

    points (B, Q, 3) metres; lidar2img (B, N, 4, 4) lidar -> input pixels; img_hw (Hp, Wp) ->
    (uv (B, N, Q, 2) normalised (u / Wp, v / Hp), visible (B, N, Q) bool: in front of the camera
    (depth > eps) and inside [0, 1] x [0, 1]). Float32 (or float64) even under autocast.
    """
    dt = torch.promote_types(points.dtype, torch.float32)
    with torch.autocast(points.device.type, enabled=False):
        p = points.to(dt)
        m = lidar2img.to(dt)
        cam = torch.einsum("bnij,bqj->bnqi", m[..., :3, :3], p) + m[:, :, None, :3, 3]  # (B,N,Q,3)
        depth = cam[..., 2:3]
        uv = cam[..., :2] / depth.clamp(min=eps)
        h, w = img_hw
        uv = uv / torch.tensor([w, h], dtype=dt, device=p.device)
        visible = (depth[..., 0] > eps) & (uv > 0).all(-1) & (uv < 1).all(-1)
    return uv, visible


class PVDeformableAttention(BEVDeformableAttention):
    """PV-based cross-attention: each query's reference point, lifted to 3-D, is projected into
    every camera (``lidar2img``) and deformable-sampled on that camera's feature map; the samples
    of the cameras that see the point are averaged (BEVFormer's spatial cross-attention read on
    map queries, as the MapTRv2 paper describes PV-based cross-attention).

    Same parameters and init as :class:`BEVDeformableAttention`; the sampling offsets and weights
    are shared by the cameras, the offsets are in feature cells.

    forward(query (Q,B,C), query_pos (Q,B,C), points (B,Q,3) metres in the lidar frame,
    feats (B,N,C,fH,fW), lidar2img (B,N,4,4) to padded input pixels, img_hw (Hp,Wp))
    -> (Q,B,C) = query + dropout(output_proj(mean over seeing cameras of the samples)).
    A point no camera sees gets no update (the identity).
    """

    def forward(self, query, query_pos, points, feats, lidar2img, img_hw):
        identity = query
        q = (query + query_pos).transpose(0, 1).contiguous()  # (B, Q, C)
        b, nq, c = q.shape
        n, fh, fw = feats.shape[1], feats.shape[-2], feats.shape[-1]
        heads, pts = self.num_heads, self.num_points
        flat = feats.to(q.dtype).flatten(3).transpose(2, 3).reshape(b * n, fh * fw, c)
        v = project_channel_first([self.value_proj], flat)[0]  # (B*N, C, fH*fW)
        f32 = dict(dtype=torch.float32, memory_format=torch.contiguous_format)
        off = self.sampling_offsets(q).view(b, nq, heads, pts, 2).to(**f32)
        wts = self.attention_weights(q).view(b, nq, heads, pts).to(**f32).softmax(-1)
        uv, visible = project_to_cameras(points.detach(), lidar2img, img_hw)
        normalizer = torch.tensor([fw, fh], dtype=torch.float32, device=q.device)
        loc = uv.float()[:, :, :, None, None, :] + (off / normalizer)[:, None]  # (B,N,Q,h,P,2)
        wts = wts[:, None].expand(b, n, nq, heads, pts)
        out = deformable_sample(v, (fh, fw), loc.flatten(0, 1), wts.flatten(0, 1))  # (B*N, Q, C)
        vis = visible.to(out.dtype)[..., None]  # (B, N, Q, 1)
        out = (out.view(b, n, nq, c) * vis).sum(1) / vis.sum(1).clamp(min=1.0)
        out = self.output_proj(out)
        return identity + self.dropout(out.transpose(0, 1))


class SelfAttention(nn.Module):
    """mmcv ``MultiheadAttention``: ``q + dropout(MHA(q + pos, q + pos, q, attn_mask))``.

    forward(x (L, S, C), pos (L, S, C), attn_mask (L, L) bool or None, True = blocked).
    The parameters live in an ``nn.MultiheadAttention`` named ``attn`` (official parameter names);
    the forward computes the same function itself: q/k projected from ``x + pos`` in one matmul,
    v from ``x``, then the fused attention kernel on (S, heads, L, d) tensors, which on CPU is
    about twice as fast as ``nn.MultiheadAttention``'s (S*heads, L, d) call for the short
    sequences of the decoupled decoder (L = 20 points, L = 50 instances).
    """

    def __init__(self, embed_dims: int, num_heads: int, dropout: float = 0.1):
        super().__init__()
        self.attn = nn.MultiheadAttention(embed_dims, num_heads, dropout=dropout)
        self.proj_drop = nn.Dropout(dropout)

    def forward(self, x, pos, attn_mask: torch.Tensor | None = None):
        seq, batch, c = x.shape
        heads = self.attn.num_heads
        w, b = self.attn.in_proj_weight, self.attn.in_proj_bias
        qk = F.linear(x + pos, w[: 2 * c], b[: 2 * c]).view(seq, batch, 2, heads, c // heads)
        q, k = qk.permute(2, 1, 3, 0, 4).unbind(0)  # (S, heads, L, d)
        v = F.linear(x, w[2 * c :], b[2 * c :]).view(seq, batch, heads, c // heads).permute(1, 2, 0, 3)
        keep = None if attn_mask is None else ~attn_mask  # SDPA: True = attend
        out = F.scaled_dot_product_attention(
            q, k, v, attn_mask=keep, dropout_p=self.attn.dropout if self.training else 0.0
        )
        out = self.attn.out_proj(out.permute(2, 0, 1, 3).reshape(seq, batch, c))
        return x + self.proj_drop(out)
