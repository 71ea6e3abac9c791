"""LSS view transform: camera features -> depth distribution -> lifted frustum -> summed BEV grid.

Reproduces the official ``LSSTransform`` (BEVDepth-style DepthNet with camera-parameter SE
gating, BasicBlocks and ASPP; BEVFusion "v1" sum pooling; the stride-2 downsample block).
Quirks kept on purpose: the frustum uses ``linspace(0, W - 1, fW)`` over the padded image (not
pixel centres), voxel indices truncate toward zero (``.long()``), pooling is a sum.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .backbone import BasicBlock


class Mlp(nn.Module):
    def __init__(self, cin: int, hidden: int, cout: int):
        super().__init__()
        self.fc1 = nn.Linear(cin, hidden)
        self.act = nn.ReLU()
        self.fc2 = nn.Linear(hidden, cout)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class SELayer(nn.Module):
    """``x * sigmoid(expand(relu(reduce(x_se))))`` with 1x1 convs (camera-parameter gating)."""

    def __init__(self, channels: int):
        super().__init__()
        self.conv_reduce = nn.Conv2d(channels, channels, 1, bias=True)
        self.act = nn.ReLU()
        self.conv_expand = nn.Conv2d(channels, channels, 1, bias=True)

    def forward(self, x, x_se):
        return x * torch.sigmoid(self.conv_expand(self.act(self.conv_reduce(x_se))))


class ASPPBranch(nn.Module):
    def __init__(self, cin: int, cout: int, k: int, dilation: int):
        super().__init__()
        pad = 0 if k == 1 else dilation
        self.atrous_conv = nn.Conv2d(cin, cout, k, padding=pad, dilation=dilation, bias=False)
        self.bn = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU()

    def forward(self, x):
        return self.relu(self.bn(self.atrous_conv(x)))


class ASPP(nn.Module):
    """Dilations 1, 6, 12, 18 + global pooling, concatenated (5 * mid) -> 1x1 -> BN -> ReLU -> Dropout."""

    def __init__(self, inplanes: int, mid: int):
        super().__init__()
        self.aspp1 = ASPPBranch(inplanes, mid, 1, 1)
        self.aspp2 = ASPPBranch(inplanes, mid, 3, 6)
        self.aspp3 = ASPPBranch(inplanes, mid, 3, 12)
        self.aspp4 = ASPPBranch(inplanes, mid, 3, 18)
        self.global_avg_pool = nn.Sequential(
            nn.AdaptiveAvgPool2d((1, 1)),
            nn.Conv2d(inplanes, mid, 1, bias=False),
            nn.BatchNorm2d(mid),
            nn.ReLU(),
        )
        self.conv1 = nn.Conv2d(mid * 5, inplanes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(inplanes)
        self.relu = nn.ReLU()
        self.dropout = nn.Dropout(0.5)

    def forward(self, x):
        x1, x2, x3, x4 = self.aspp1(x), self.aspp2(x), self.aspp3(x), self.aspp4(x)
        x5 = F.interpolate(self.global_avg_pool(x), size=x4.shape[2:], mode="bilinear", align_corners=True)
        x = torch.cat((x1, x2, x3, x4, x5), dim=1)
        return self.dropout(self.relu(self.bn1(self.conv1(x))))


MLP_INPUT_DIMS = 22


class DepthNet(nn.Module):
    """(B*N, C_in, h, w), (B*N, 22) -> (B*N, D + C_ctx, h, w): depth logits then context."""

    def __init__(
        self, in_channels: int, mid: int, context: int, depth: int, num_blocks: int = 3, aspp_mid: int = 96
    ):
        super().__init__()
        self.reduce_conv = nn.Sequential(
            nn.Conv2d(in_channels, mid, 3, 1, 1, bias=True), nn.BatchNorm2d(mid), nn.ReLU(inplace=True)
        )
        self.context_conv = nn.Conv2d(mid, context, 1, bias=True)
        self.bn = nn.BatchNorm1d(MLP_INPUT_DIMS)
        self.depth_mlp = Mlp(MLP_INPUT_DIMS, mid, mid)
        self.depth_se = SELayer(mid)
        self.context_mlp = Mlp(MLP_INPUT_DIMS, mid, mid)
        self.context_se = SELayer(mid)
        layers = [BasicBlock(mid, mid) for _ in range(num_blocks)]
        layers += [ASPP(mid, aspp_mid), nn.Conv2d(mid, depth, 1, bias=True)]
        self.depth_conv = nn.Sequential(*layers)

    def forward(self, x, mlp_input):
        mlp_input = self.bn(mlp_input)
        x = self.reduce_conv(x)
        context = self.context_conv(self.context_se(x, self.context_mlp(mlp_input)[..., None, None]))
        depth = self.depth_conv(self.depth_se(x, self.depth_mlp(mlp_input)[..., None, None]))
        return torch.cat([depth, context], dim=1)


def mlp_input(intrinsics, cam2ego, img_aug):
    """Camera parameters for the SE gating: (B, N, 22).

    intrinsics (B,N,3,3) [unscaled K], cam2ego (B,N,4,4), img_aug (B,N,4,4) [post_rot | post_trans].
    """
    k, r, t = intrinsics, img_aug[..., :3, :3], img_aug[..., :3, 3]
    cols = [
        k[..., 0, 0],
        k[..., 1, 1],
        k[..., 0, 2],
        k[..., 1, 2],
        r[..., 0, 0],
        r[..., 0, 1],
        t[..., 0],
        r[..., 1, 0],
        r[..., 1, 1],
        t[..., 1],
    ]
    return torch.cat([torch.stack(cols, -1), cam2ego[..., :3, :4].flatten(-2)], dim=-1)


def make_frustum(img_hw: tuple[int, int], feat_hw: tuple[int, int], depth_bins: torch.Tensor):
    """(D, fH, fW, 3) of (u, v, d): u over linspace(0, W - 1, fW), v over linspace(0, H - 1, fH)."""
    (h, w), (fh, fw) = img_hw, feat_hw
    d = depth_bins.float().view(-1, 1, 1).expand(-1, fh, fw)
    xs = torch.linspace(0, w - 1, fw).view(1, 1, fw).expand(d.shape[0], fh, fw)
    ys = torch.linspace(0, h - 1, fh).view(1, fh, 1).expand(d.shape[0], fh, fw)
    return torch.stack((xs, ys, d), -1)


def inverse_3x3(m: torch.Tensor) -> torch.Tensor:
    """Inverse of (..., 3, 3) matrices by the adjugate (cofactors / determinant): elementwise ops
    only, which ONNX has (it has no matrix inverse)."""
    a, b, c = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    d, e, f = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    g, h, i = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    rows = (
        (e * i - f * h, c * h - b * i, b * f - c * e),
        (f * g - d * i, a * i - c * g, c * d - a * f),
        (d * h - e * g, b * g - a * h, a * e - b * d),
    )
    adj = torch.stack([torch.stack(r, -1) for r in rows], -2)
    det = a * rows[0][0] + b * rows[1][0] + c * rows[2][0]
    return adj / det[..., None, None]


def inverse(m: torch.Tensor) -> torch.Tensor:
    """``torch.inverse`` in eager mode; :func:`inverse_3x3` while exporting to ONNX."""
    return inverse_3x3(m) if torch.onnx.is_in_onnx_export() else torch.inverse(m)


def frustum_to_lidar(frustum, intrinsics, cam2ego, lidar2ego, img_aug):
    """Frustum (D,fH,fW,3) -> points (B,N,D,fH,fW,3) in the LiDAR frame.

    ``p = inv(post_rot) (uvd - post_trans)``; ``p = (u d, v d, d)``;
    ``p = R_c2e inv(K) p + t_c2e``; ``p = inv(R_l2e) (p - t_l2e)``.
    """
    b, n = intrinsics.shape[:2]
    post_rot, post_trans = img_aug[..., :3, :3], img_aug[..., :3, 3]
    pts = frustum.to(intrinsics.dtype)[None, None] - post_trans.view(b, n, 1, 1, 1, 3)
    pts = torch.einsum("bnij,bndhwj->bndhwi", inverse(post_rot), pts)
    pts = torch.cat((pts[..., :2] * pts[..., 2:3], pts[..., 2:3]), -1)
    combine = cam2ego[..., :3, :3] @ inverse(intrinsics)
    pts = torch.einsum("bnij,bndhwj->bndhwi", combine, pts) + cam2ego[..., :3, 3].view(b, n, 1, 1, 1, 3)
    pts = pts - lidar2ego[:, :3, 3].view(b, 1, 1, 1, 1, 3)
    return torch.einsum("bij,bndhwj->bndhwi", inverse(lidar2ego[:, :3, :3]), pts)


def voxel_indices(points, lower, dx, nx):
    """LiDAR points (..., 3) -> (flat cell index (...,) over (y, x), valid mask (...,)).

    Index = ``((p - lower) / dx).long()`` (truncation toward zero, as the official code);
    only cells with ``0 <= i < n`` on all three axes are valid. Flat index = ``iy * nx + ix``.
    """
    idx = ((points.float() - lower) / dx).long()
    ix, iy, iz = idx.unbind(-1)
    valid = (ix >= 0) & (ix < nx[0]) & (iy >= 0) & (iy < nx[1]) & (iz >= 0) & (iz < nx[2])
    return iy * nx[0] + ix, valid


class ScatterAddRows(torch.autograd.Function):
    """``out.index_add(0, index, src)``: out (R, C), index (M,) int64, src (M, C) -> (R, C), rows
    of ``src`` summed into the rows ``index`` names (repeated rows add up). Exported to ONNX as
    ``ScatterND(out, index[:, None], src, reduction="add")``, a standard op (opset >= 16), where
    the exporter's own index_put lowering would drop repeated rows."""

    @staticmethod
    def forward(ctx, out, index, src):
        return out.index_add(0, index, src)

    @staticmethod
    def symbolic(g, out, index, src):
        rows = g.op("Unsqueeze", index, g.op("Constant", value_t=torch.tensor([1], dtype=torch.int64)))
        return g.op("ScatterND", out, rows, src, reduction_s="add")


def splat(depth, ctx, cell, valid, num_cells: int):
    """Lift and sum-pool the frustum: depth (B, N, D, fH, fW) weights, ctx (B, N, fH, fW, C)
    features, cell (B, N, D, fH, fW) int64, valid (B, N, D, fH, fW) -> (B, num_cells, C)
    float32: for each cell the sum of ``depth * ctx`` over its valid frustum points.

    The mask goes into the depth weights (D values a pixel, not D x C): an invalid point adds an
    exact zero to a cell of its sample (point m to cell m mod num_cells, so that no one cell
    collects them all: OpenVINO pools cell by cell, :mod:`maptr_ros.engines.openvino_bags`), and
    one ``index_add_`` covers all points with a result that needs no cut (in ONNX a Slice copy
    of the whole BEV). Accumulates in float32 whatever the feature dtype (bf16 sums of many rays
    lose precision).
    """
    b, c = ctx.shape[0], ctx.shape[-1]
    weight = depth * valid.to(depth.dtype)
    feats = (weight.unsqueeze(-1) * ctx.unsqueeze(2)).reshape(-1, c).float()  # (B*M, C)
    cell, valid = cell.reshape(b, -1), valid.reshape(b, -1)
    offset = torch.arange(b, device=ctx.device).view(b, 1) * num_cells
    spread = torch.arange(cell.shape[1], device=ctx.device) % num_cells
    flat = (torch.where(valid, cell, spread) + offset).reshape(-1)
    out = ctx.new_zeros(b * num_cells, c, dtype=torch.float32)
    if torch.onnx.is_in_onnx_export():  # ONNX has no index_add: ScatterND with reduction "add"
        out = ScatterAddRows.apply(out, flat, feats)
    else:
        out.index_add_(0, flat, feats)
    return out.view(b, num_cells, c)


class LSSTransform(nn.Module):
    """Image features -> BEV.

    forward(feats (B,N,C,fH,fW), img_hw (Hp,Wp), intrinsics (B,N,3,3), cam2ego (B,N,4,4),
    lidar2ego (B,4,4), img_aug (B,N,4,4)) -> (bev (B, C, bev_h, bev_w),
    depth_logits (B, N, D, fH, fW)). BEV row r <-> y, column c <-> x.
    """

    def __init__(self, cfg):
        super().__init__()
        c = cfg.embed_dims
        r, v = cfg.pc_range, cfg.voxel_size
        bounds = [(r[i], r[i + 3], v[i]) for i in range(3)]
        # float32 as in the official code, so the truncating index matches bit for bit
        dx = torch.tensor([b[2] for b in bounds], dtype=torch.float32)
        bx = torch.tensor([b[0] + b[2] / 2.0 for b in bounds], dtype=torch.float32)
        self.register_buffer("lower", bx - dx / 2.0, persistent=False)
        self.register_buffer("dx", dx, persistent=False)
        self.nx = tuple(int((b[1] - b[0]) / b[2]) for b in bounds)
        self.register_buffer("depth_bins", torch.arange(*cfg.dbound, dtype=torch.float), persistent=False)
        self.D = self.depth_bins.numel()
        self.C = c
        self.depth_net = DepthNet(
            c, cfg.depth_mid_channels, c, self.D, cfg.depth_num_blocks, cfg.aspp_mid_channels
        )
        if cfg.lss_downsample == 2:
            self.downsample = nn.Sequential(
                nn.Conv2d(c, c, 3, padding=1, bias=False),
                nn.BatchNorm2d(c),
                nn.ReLU(True),
                nn.Conv2d(c, c, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(c),
                nn.ReLU(True),
                nn.Conv2d(c, c, 3, padding=1, bias=False),
                nn.BatchNorm2d(c),
                nn.ReLU(True),
            )
        else:
            self.downsample = nn.Identity()
        self._frustums: dict[tuple, torch.Tensor] = {}
        self.channels_last = False  # BEV convs in NHWC (set by MapTRv2.set_channels_last)

    def frustum(self, img_hw, feat_hw, device):
        key = (tuple(img_hw), tuple(feat_hw), str(device))
        if key not in self._frustums:
            self._frustums[key] = make_frustum(img_hw, feat_hw, self.depth_bins.cpu()).to(device)
        return self._frustums[key]

    def geometry(self, img_hw, feat_hw, intrinsics, cam2ego, lidar2ego, img_aug):
        """(B, N, D, fH, fW, 3) LiDAR-frame points of the frustum."""
        return frustum_to_lidar(
            self.frustum(img_hw, feat_hw, intrinsics.device), intrinsics, cam2ego, lidar2ego, img_aug
        )

    def forward(self, feats, img_hw, intrinsics, cam2ego, lidar2ego, img_aug):
        b, n, c, fh, fw = feats.shape
        if not torch.is_autocast_enabled(feats.device.type):  # e.g. bf16 neck, fp32 head
            feats = feats.to(self.depth_net.context_conv.weight.dtype)
        mlp = mlp_input(intrinsics, cam2ego, img_aug).reshape(b * n, -1).to(feats.dtype)
        x = self.depth_net(feats.reshape(b * n, c, fh, fw), mlp)
        depth_logits = x[:, : self.D]
        prob = depth_logits.softmax(dim=1).view(b, n, self.D, fh, fw)
        ctx = x[:, self.D : self.D + self.C].permute(0, 2, 3, 1).view(b, n, fh, fw, self.C)
        # geometry in float32 even under autocast (bf16 would move 35 m rays by ~0.1 m)
        with torch.no_grad(), torch.autocast(feats.device.type, enabled=False):
            geom = self.geometry(
                (img_hw[0], img_hw[1]),
                (fh, fw),
                intrinsics.float(),
                cam2ego.float(),
                lidar2ego.float(),
                img_aug.float(),
            )
            cell, valid = voxel_indices(geom, self.lower, self.dx, self.nx)
        nxy = self.nx[0] * self.nx[1]
        pooled = splat(prob, ctx, cell, valid, nxy)
        bev = pooled.view(b, self.nx[1], self.nx[0], self.C).permute(0, 3, 1, 2)  # (B,C,Y,X)
        bev = bev.contiguous(
            memory_format=torch.channels_last if self.channels_last else torch.contiguous_format
        )
        bev = self.downsample(bev)
        return bev, depth_logits.reshape(b, n, self.D, fh, fw)
