"""Whole-model forward: shapes for every config, determinism, batching, one-to-many isolation, bf16."""

import pytest
import torch

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.model import CONFIG_NAMES, build_model, decode, get_config

torch.set_num_threads(1)  # robust when other processes share the cores


def _batch(b, n, hw, seed=0):
    """Random images with the nuScenes rig geometry (first n cameras), K at nominal size."""
    rig = nuscenes_rig()
    g = torch.Generator().manual_seed(seed)
    s = 0.5
    aug = torch.diag(torch.tensor([s, s, 1.0, 1.0]))
    return {
        "img": torch.randn(b, n, 3, *hw, generator=g),
        "intrinsics": torch.tensor(rig.intrinsics[:n], dtype=torch.float32).expand(b, n, 3, 3).clone(),
        "cam2ego": torch.tensor(rig.cam2ego[:n], dtype=torch.float32).expand(b, n, 4, 4).clone(),
        "lidar2ego": torch.tensor(rig.lidar2ego, dtype=torch.float32).expand(b, 4, 4).clone(),
        "img_aug": aug.expand(b, n, 4, 4).clone(),
    }


def _small(**overrides):
    """The tiny config on a coarse 1.2 m LSS grid (BEV 25 x 13): same code paths, less compute."""
    kw = dict(voxel_size=(1.2, 1.2, 20.0), bev_h=25, bev_w=13)
    kw.update(overrides)
    return get_config("tiny", **kw)


def _check_shapes(cfg, out, b, n, hw, train):
    L, V, P, C, code = cfg.num_layers, cfg.num_vec_one2one, cfg.num_pts, cfg.num_classes, cfg.code_size
    fh, fw = hw[0] // cfg.feat_down_sample, hw[1] // cfg.feat_down_sample
    assert out["cls"].shape == (L, b, V, C)
    assert out["pts"].shape == (L, b, V, P, code)
    if train:
        if cfg.bev_seg:
            assert out["bev_seg"].shape == (b, 1, cfg.bev_h, cfg.bev_w)
        assert out["pv_seg"].shape == (b, n, 1, fh, fw)
    else:
        assert "bev_seg" not in out and "pv_seg" not in out  # inference skips the seg heads
    if cfg.bev_encoder:
        assert out["depth_logits"].shape == (b, n, cfg.num_depth_bins, fh, fw)
    else:  # BEV-free: no LSS, so neither depth nor BEV
        assert "depth_logits" not in out and "bev" not in out
    assert ((out["pts"] >= 0) & (out["pts"] <= 1)).all()
    if train and cfg.one2many:
        T = cfg.num_vec_one2many
        assert out["cls_one2many"].shape == (L, b, T, C)
        assert out["pts_one2many"].shape == (L, b, T, P, code)
    else:
        assert "cls_one2many" not in out and "pts_one2many" not in out


@pytest.mark.parametrize("name", CONFIG_NAMES)
def test_shapes_every_config(name):
    cfg = get_config(name)
    model = build_model(cfg).eval()
    hw = (64, 96)  # any multiple of 32 works; small to keep the test fast
    with torch.no_grad():
        out = model(**_batch(1, 2, hw))
    _check_shapes(cfg, out, 1, 2, hw, train=False)
    preds = decode(out["cls"][-1], out["pts"][-1], cfg)
    assert len(preds) == 1 and len(preds[0]) == cfg.max_num
    assert preds[0].pts.shape == (cfg.max_num, cfg.num_pts, cfg.code_size)


def test_official_dimensions_r50():
    cfg = get_config("r50_nusc")
    assert cfg.padded_size == (800, 480) and cfg.feat_size == (25, 15)
    assert cfg.num_depth_bins == 68 and cfg.lss_grid == (200, 400, 1)
    assert (cfg.bev_h, cfg.bev_w, cfg.num_vec_total, cfg.k_one2many) == (200, 100, 350, 6)
    model = build_model(cfg)
    sd = model.state_dict()
    assert sd["instance_embedding.weight"].shape == (350, 512)
    assert sd["lss.depth_net.depth_conv.4.weight"].shape == (68, 256, 1, 1)
    assert sd["img_neck.lateral_convs.0.conv.weight"].shape == (256, 2048, 1, 1)
    cl = get_config("r50_nusc_centerline")
    assert cl.num_classes == 4 and cl.num_vec_total == 370


@pytest.mark.parametrize("code_size,n_cams", [(2, 6), (3, 3)])
def test_train_mode_tiny_any_cameras_and_code_size(code_size, n_cams):
    cfg = get_config("tiny", code_size=code_size) if code_size == 2 else _small(code_size=3)
    model = build_model(cfg).train()
    hw = (64, 128)
    out = model(**_batch(2, n_cams, hw))
    _check_shapes(cfg, out, 2, n_cams, hw, train=True)
    loss = sum(v.float().mean() for k, v in out.items() if k != "bev")
    loss.backward()
    assert model.img_backbone.conv1.weight.grad is not None
    assert model.instance_embedding.weight.grad[cfg.num_vec_one2one :].abs().sum() > 0


def test_eval_is_deterministic_and_batch_of_two_equals_two_of_one():
    cfg = _small()
    model = build_model(cfg).eval()
    batch = _batch(2, 6, (64, 128), seed=5)
    with torch.no_grad():
        a = model(**batch, dense=True)
        b = model(**batch, dense=True)
        singles = [model(**{k: v[i : i + 1] for k, v in batch.items()}, dense=True) for i in range(2)]
    for key in ("cls", "pts", "bev_seg", "pv_seg", "depth_logits"):
        assert torch.equal(a[key], b[key]), key
        batched_dim = 1 if key in ("cls", "pts") else 0
        joined = torch.cat([s[key] for s in singles], dim=batched_dim)
        torch.testing.assert_close(a[key], joined, rtol=1e-4, atol=1e-5, msg=key)


def test_one2one_outputs_unaffected_by_one2many_group():
    cfg = _small(dropout=0.0)
    model = build_model(cfg).train()
    batch = _batch(1, 6, (64, 128), seed=7)
    with torch.no_grad():
        torch.manual_seed(0)  # same dropout draws (ASPP) in both runs
        with_many = model(**batch)
        model.cfg = cfg.replace(one2many=False)
        torch.manual_seed(0)
        alone = model(**batch)
    assert "cls_one2many" in with_many and "cls_one2many" not in alone
    torch.testing.assert_close(with_many["cls"], alone["cls"], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(with_many["pts"], alone["pts"], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("head_autocast", [False, True])
def test_bf16_autocast_close_to_fp32(head_autocast):
    cfg = _small()
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    model.head_autocast = head_autocast  # default False: only backbone + neck in bf16
    batch = _batch(1, 6, (64, 128), seed=9)
    with torch.no_grad():
        ref = model(**batch)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = model(**batch)
    assert low["cls"].dtype == (torch.bfloat16 if head_autocast else torch.float32)
    assert low["pts"].dtype == torch.float32  # the refinement always runs in float32
    assert torch.isfinite(low["pts"]).all()
    err = (low["pts"] - ref["pts"]).abs()
    assert err.max() < 0.05 and err.mean() < 0.01, (err.max(), err.mean())
    cls_err = (low["cls"].float().sigmoid() - ref["cls"].sigmoid()).abs().max()
    assert cls_err < 0.05, cls_err


def test_image_size_must_fit_the_feature_stride():
    cfg = get_config("tiny")
    model = build_model(cfg).eval()
    batch = _batch(1, 1, (64, 128))
    batch["img"] = torch.randn(1, 1, 3, 64, 120)
    with pytest.raises(ValueError, match="multiple of 16"):
        model(**batch)


def test_prepare_for_inference_keeps_outputs():
    import copy

    from maptr_ros.model.fuse import prepare_for_inference

    cfg = _small()
    model = build_model(cfg).eval().set_channels_last(False)  # plain NCHW, BN unfolded
    assert model.img_backbone.conv1.weight.is_contiguous()
    fast = prepare_for_inference(copy.deepcopy(model))
    assert fast.channels_last and fast.lss.channels_last
    assert fast.img_backbone.conv1.weight.is_contiguous(memory_format=torch.channels_last)
    batch = _batch(1, 6, (64, 128), seed=11)
    with torch.no_grad():
        ref, got = model(**batch), fast(**batch)
    torch.testing.assert_close(got["pts"], ref["pts"], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(got["cls"], ref["cls"], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("head_autocast", [False, True])
def test_prepare_for_bf16_autocast_stores_bf16_weights_same_outputs(head_autocast):
    import copy

    from maptr_ros.model.fuse import prepare_for_inference

    cfg = _small()
    torch.manual_seed(1)
    model = prepare_for_inference(build_model(cfg), head_autocast=head_autocast)
    low = prepare_for_inference(copy.deepcopy(model), autocast_dtype=torch.bfloat16)
    assert low.head_autocast == head_autocast
    assert low.img_backbone.conv1.weight.dtype == torch.bfloat16
    assert all(
        p.dtype == torch.bfloat16 for n, p in low.img_neck.named_parameters() if n.endswith("conv.weight")
    )
    head_dtype = torch.bfloat16 if head_autocast else torch.float32
    layer = low.decoder.layers[0]
    assert layer.attn_inst.attn.in_proj_weight.dtype == head_dtype
    assert layer.cross_attn.value_proj.weight.dtype == head_dtype
    assert low.reg_branches[0][0].weight.dtype == head_dtype
    assert low.instance_embedding.weight.dtype == torch.float32  # embeddings stay float32
    assert layer.norm_inst.weight.dtype == torch.float32  # norms too
    batch = _batch(1, 6, (64, 128), seed=12)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        ref, got = model(**batch), low(**batch)
    # autocast casts the float32 weights to the very values stored in bf16: same function
    torch.testing.assert_close(got["pts"], ref["pts"], rtol=0, atol=1e-3)
    torch.testing.assert_close(got["cls"].float(), ref["cls"].float(), rtol=0, atol=2e-2)


@pytest.mark.parametrize("mode", ["vanilla", "inter"])
def test_other_self_attention_modes_train_with_one2many(mode):
    cfg = _small(self_attn_mode=mode, num_layers=1, num_vec_one2one=8, num_vec_one2many=16, max_num=8)
    model = build_model(cfg).train()
    out = model(**_batch(1, 2, (32, 64)))
    assert out["pts_one2many"].shape == (1, 1, 16, cfg.num_pts, 2)
    assert not hasattr(model.decoder.layers[0], "attn_pts")
    (out["cls"].sum() + out["pts_one2many"].sum()).backward()
