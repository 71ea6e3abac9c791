"""Model building blocks against straightforward references written here."""

import itertools
import math

import numpy as np
import pytest
import torch

from maptr_ros.geometry import lidar2img
from maptr_ros.model import get_config
from maptr_ros.model.attention import BEVDeformableAttention, deformable_sample
from maptr_ros.model.decoder import DecoderLayer
from maptr_ros.model.lss import frustum_to_lidar, make_frustum, splat, voxel_indices

torch.set_num_threads(1)  # robust when other processes share the cores


def _bilinear_zero_pad(img, x, y):
    """img (d, H, W); continuous pixel coords with align_corners=False conventions."""
    d, h, w = img.shape
    px, py = x * w - 0.5, y * h - 0.5
    x0, y0 = math.floor(px), math.floor(py)
    out = np.zeros(d)
    for yy in (y0, y0 + 1):
        for xx in (x0, x0 + 1):
            wt = (1 - abs(px - xx)) * (1 - abs(py - yy))
            if 0 <= xx < w and 0 <= yy < h:
                out += wt * img[:, yy, xx]
    return out


def test_deformable_sample_matches_loop_reference():
    g = torch.Generator().manual_seed(0)
    b, heads, d, h, w, q, p = 2, 3, 4, 5, 7, 6, 4
    value = torch.randn(b, h * w, heads, d, generator=g, dtype=torch.float64)
    loc = torch.rand(b, q, heads, p, 2, generator=g, dtype=torch.float64) * 1.4 - 0.2  # some outside
    wts = torch.rand(b, q, heads, p, generator=g, dtype=torch.float64)
    value_cf = value.permute(0, 2, 3, 1).reshape(b, heads * d, h * w)  # channel-first
    got = deformable_sample(value_cf, (h, w), loc, wts).numpy()
    ref = np.zeros((b, q, heads * d))
    v = value.numpy()
    for bi in range(b):
        for hi in range(heads):
            img = v[bi, :, hi, :].T.reshape(d, h, w)  # value index r * W + c
            for qi in range(q):
                acc = np.zeros(d)
                for pi in range(p):
                    x, y = loc[bi, qi, hi, pi].tolist()
                    acc += wts[bi, qi, hi, pi].item() * _bilinear_zero_pad(img, x, y)
                ref[bi, qi, hi * d : (hi + 1) * d] = acc
    np.testing.assert_allclose(got, ref, atol=1e-10)


def test_deformable_attention_init_and_residual():
    att = BEVDeformableAttention(16, 4, 3, dropout=0.0)
    bias = att.sampling_offsets.bias.detach().view(4, 3, 2)
    # head 0 points along +x, head 1 along +y ... scaled by (point index + 1)
    np.testing.assert_allclose(bias[0].numpy(), [[1, 0], [2, 0], [3, 0]], atol=1e-6)
    np.testing.assert_allclose(bias[1].numpy(), [[0, 1], [0, 2], [0, 3]], atol=1e-6)
    assert att.attention_weights.weight.abs().sum() == 0
    q = torch.randn(5, 2, 16)
    out = att(q, torch.zeros_like(q), torch.rand(2, 5, 2), torch.randn(2, 12, 16), (3, 4))
    assert out.shape == (5, 2, 16)
    # value all zero -> output_proj(0) = bias = 0 -> pure residual
    out0 = att(q, torch.zeros_like(q), torch.rand(2, 5, 2), torch.zeros(2, 12, 16), (3, 4))
    torch.testing.assert_close(out0, q)


def test_splat_equals_naive_loop():
    g = torch.Generator().manual_seed(1)
    b, n, d, h, w, c, cells = 2, 3, 4, 2, 5, 6, 17
    depth = torch.rand(b, n, d, h, w, generator=g, dtype=torch.float64)
    ctx = torch.randn(b, n, h, w, c, generator=g, dtype=torch.float64)
    cell = torch.randint(0, cells, (b, n, d, h, w), generator=g)
    valid = torch.rand(b, n, d, h, w, generator=g) > 0.3
    ctx[0, 0, 0, 0] = 1e6  # what an invalid point carries must not show
    valid[0, 0, :, 0, 0] = False
    got = splat(depth, ctx, cell, valid, cells)
    ref = torch.zeros(b, cells, c, dtype=torch.float64)
    for idx in itertools.product(*(range(k) for k in (b, n, d, h, w))):
        bi, ni, di, hi, wi = idx
        if valid[idx]:
            ref[bi, cell[idx]] += depth[idx] * ctx[bi, ni, hi, wi]
    assert got.dtype == torch.float32
    torch.testing.assert_close(got, ref.float(), rtol=1e-5, atol=1e-5)


def test_voxel_index_truncates_toward_zero():
    lower = torch.tensor([-15.0, -30.0, -10.0])
    dx = torch.tensor([0.15, 0.15, 20.0])
    nx = (200, 400, 1)
    pts = torch.tensor(
        [
            [-15.1, -29.9, 0.0],  # x in (-15.15, -15): truncates to cell 0, kept
            [-15.2, 0.0, 0.0],  # x index -1.33 -> -1: dropped
            [14.99, 29.99, 9.9],  # last cell
            [15.1, 0.0, 0.0],  # x beyond upper: index 200: dropped
            [0.0, 0.0, 10.5],
        ]
    )  # above z range
    cell, valid = voxel_indices(pts, lower, dx, nx)
    assert valid.tolist() == [True, False, True, False, False]
    assert cell[0].item() == 0 * 200 + 0
    assert cell[2].item() == 399 * 200 + 199


def test_frustum_uses_linspace_over_padded_image():
    fr = make_frustum((480, 800), (15, 25), torch.arange(1.0, 35.0, 0.5))
    assert fr.shape == (68, 15, 25, 3)
    assert fr[0, 0, -1, 0].item() == 799.0 and fr[0, -1, 0, 1].item() == 479.0
    assert fr[-1, 0, 0, 2].item() == 34.5


def test_lift_inverts_lidar2img_projection():
    """A LiDAR point projected to the network input and lifted with its depth comes back."""
    from maptr_ros.data.rig import nuscenes_rig
    from maptr_ros.model.preprocess import image_geometry

    rig = nuscenes_rig()
    cfg = get_config("tiny")
    small = rig.scaled(0.25)  # incoming images 400x225 with matching intrinsics
    geo = [image_geometry((small.height, small.width), k, cfg) for k in small.intrinsics]
    k = torch.tensor(np.stack([g[0] for g in geo]))[None]
    aug = torch.tensor(np.stack([g[1] for g in geo]))[None]
    c2e = torch.tensor(rig.cam2ego)[None]
    l2e = torch.tensor(rig.lidar2ego)[None]
    proj = lidar2img(k, c2e, l2e, aug)[0]  # (N,4,4)
    pt = torch.tensor([2.0, 12.0, -1.6, 1.0], dtype=torch.float64)  # 12 m ahead, on the ground
    uvd = proj[0] @ pt
    u, v, d = (uvd[0] / uvd[2]).item(), (uvd[1] / uvd[2]).item(), uvd[2].item()
    assert 0 <= u < 256 and 0 <= v < 144
    # the same projection, via the original K and the actual resize factor
    direct = (
        np.diag([256 / 400, 144 / 225, 1.0])
        @ small.intrinsics[0]
        @ (np.linalg.inv(rig.cam2ego[0]) @ rig.lidar2ego @ pt.numpy())[:3]
    )
    np.testing.assert_allclose([u, v], direct[:2] / direct[2], atol=1e-6)
    frustum = torch.tensor([u, v, d], dtype=torch.float64).view(1, 1, 1, 3)
    back = frustum_to_lidar(frustum, k[:, :1], c2e[:, :1], l2e, aug[:, :1]).view(3)
    np.testing.assert_allclose(back.numpy(), pt[:3].numpy(), atol=1e-6)


def _mha_ref(mha, x, pos, mask=None):
    """Explicit nn.MultiheadAttention call for one sequence (L, C): q = k = x + pos, v = x."""
    qk = (x + pos)[:, None]
    return x + mha(qk, qk, x[:, None], attn_mask=mask, need_weights=False)[0][:, 0]


@pytest.mark.parametrize("mode", ["decoupled", "inter", "vanilla"])
def test_self_attention_modes_equal_explicit_per_axis_attention(mode):
    cfg = get_config("tiny", self_attn_mode=mode, dropout=0.0, embed_dims=16, num_heads=2, ffn_dims=32)
    layer = DecoderLayer(cfg).eval()
    v, p, b, c = 5, 4, 2, 16
    g = torch.Generator().manual_seed(3)
    x = torch.randn(v * p, b, c, generator=g)
    pos = torch.randn(v * p, b, c, generator=g)
    mask = torch.zeros(v, v, dtype=torch.bool)
    mask[3:, :3] = mask[:3, 3:] = True
    # stop after the self-attention part: replace cross-attn / FFN by identities
    layer.cross_attn.forward = lambda q, *a: q
    layer.norm_cross = torch.nn.Identity()
    layer.ffn = torch.nn.Identity()
    layer.norm_ffn = torch.nn.Identity()
    with torch.no_grad():
        got = layer(x, pos, None, None, None, v, mask)
        xs, ps = x.view(v, p, b, c), pos.view(v, p, b, c)
        ref = torch.empty(v, p, b, c)
        if mode == "vanilla":
            full = mask.repeat_interleave(p, 0).repeat_interleave(p, 1)
            for bi in range(b):
                ref[:, :, bi] = _mha_ref(
                    layer.attn_inst.attn, xs[:, :, bi].reshape(v * p, c), ps[:, :, bi].reshape(v * p, c), full
                ).view(v, p, c)
        else:
            for bi in range(b):
                for pi in range(p):
                    ref[:, pi, bi] = _mha_ref(layer.attn_inst.attn, xs[:, pi, bi], ps[:, pi, bi], mask)
        ref = layer.norm_inst(ref)
        if mode == "decoupled":
            inter = ref.clone()
            for bi in range(b):
                for vi in range(v):
                    ref[vi, :, bi] = _mha_ref(layer.attn_pts.attn, inter[vi, :, bi], ps[vi, :, bi])
            ref = layer.norm_pts(ref)
    torch.testing.assert_close(got, ref.view(v * p, b, c), rtol=1e-5, atol=1e-5)


def test_grid_mask_one_mask_for_all_images():
    from maptr_ros.model.grid_mask import grid_mask

    x = torch.ones(4, 3, 64, 96)
    rng = np.random.default_rng(0)
    out = grid_mask(x, rng, prob=1.0)
    assert set(out.unique().tolist()) <= {0.0, 1.0}
    assert torch.equal(out, out[:1, :1].expand_as(out))  # same mask everywhere
    zero = (out[0, 0] == 0).float().mean().item()
    assert 0.05 < zero < 0.6  # grid squares removed, stripes kept
    assert torch.equal(grid_mask(x, rng, prob=0.0), x)


def test_backbone_frozen_stages_and_norm_eval():
    from maptr_ros.model.backbone import ResNet

    net = ResNet(18, 16, num_stages=4, frozen_stages=1, norm_eval=True).train()
    assert not any(p.requires_grad for p in net.layer1.parameters())
    assert not net.conv1.weight.requires_grad and net.layer2[0].conv1.weight.requires_grad
    assert all(not m.training for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d))
    before = net.layer3[0].bn1.running_mean.clone()
    net(torch.randn(2, 3, 64, 64))
    assert torch.equal(before, net.layer3[0].bn1.running_mean)  # frozen statistics
    free = ResNet(18, 16, num_stages=3).train()
    assert free.stride == 16 and free.out_channels == 64 and not hasattr(free, "layer4")
    free(torch.randn(2, 3, 64, 64))
    assert free.layer1[0].bn1.num_batches_tracked.item() == 1
    # torchvision's parameter names and shapes (resnet18 minus fc)
    names = {k: tuple(v.shape) for k, v in ResNet(18).state_dict().items()}
    assert names["layer2.0.downsample.0.weight"] == (128, 64, 1, 1)
    assert names["layer4.1.bn2.running_var"] == (512,) and "layer1.0.downsample.0.weight" not in names


def test_fold_batchnorm_keeps_outputs():
    from maptr_ros.model import build_model
    from maptr_ros.model.fuse import fold_batchnorm

    cfg = get_config("tiny")
    model = build_model(cfg)
    for m in model.modules():  # non-trivial running statistics
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
    model.eval()
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 3, 64, 96, generator=g)
    feats = torch.randn(1, 2, cfg.embed_dims, 4, 6, generator=g)
    geo = (
        torch.eye(3).expand(1, 2, 3, 3) * 100 + torch.tensor([[0, 0, 40], [0, 0, 30], [0, 0, 0.0]])
    ).clone()
    geo[..., 2, 2] = 1
    cam = torch.eye(4).expand(1, 2, 4, 4)
    args = (feats, (64, 96), geo, cam, torch.eye(4)[None], torch.eye(4).expand(1, 2, 4, 4))
    with torch.no_grad():
        ref_bb, ref_lss = model.img_backbone(x), model.lss(*args)
        fold_batchnorm(model)
        assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in model.img_backbone.modules())
        torch.testing.assert_close(model.img_backbone(x), ref_bb, rtol=1e-4, atol=1e-4)
        got = model.lss(*args)
    torch.testing.assert_close(got[1], ref_lss[1], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(got[0], ref_lss[0], rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="eval"):
        fold_batchnorm(build_model(cfg).train())
