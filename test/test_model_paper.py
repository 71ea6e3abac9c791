"""The rest of the MapTRv2 paper (arXiv 2308.05736): PV-based and hybrid cross-attention, the BEV-free model, 3-D
points, the AV2 configs and square padding, config version 2."""

import math

import numpy as np
import pytest
import torch

from maptr_ros.data.rig import nuscenes_rig
from maptr_ros.geometry import lidar2img as numpy_lidar2img
from maptr_ros.model import build_model, get_config
from maptr_ros.model.attention import PVDeformableAttention, project_to_cameras
from maptr_ros.model.config import CONFIG_VERSION, ModelConfig, upgrade_config_dict
from maptr_ros.model.decode import decode
from maptr_ros.model.decoder import CameraContext
from maptr_ros.model.maptrv2 import model_lidar2img, rigid_inverse
from maptr_ros.model.preprocess import preprocess_sample
from maptr_ros.vocabulary import AV2_CAM_NAMES


def _rig_batch(cfg, rig=None):
    """Model inputs for the nuScenes rig at the config's input size (random images)."""
    rig = rig or nuscenes_rig()
    g = np.random.default_rng(0)
    images = [g.integers(0, 255, (rig.height, rig.width, 3), dtype=np.uint8) for _ in rig.cam_names]
    s = preprocess_sample(images, rig.calib(), cfg)
    return {k: torch.from_numpy(v)[None] for k, v in s.items()}


def test_rigid_inverse_and_model_lidar2img_match_numpy():
    rig = nuscenes_rig()
    cfg = get_config("r50_nusc")
    b = _rig_batch(cfg, rig)
    inv = rigid_inverse(torch.from_numpy(rig.cam2ego))
    assert torch.allclose(inv.double(), torch.from_numpy(np.linalg.inv(rig.cam2ego)), atol=1e-6)
    got = model_lidar2img(b["intrinsics"], b["cam2ego"], b["lidar2ego"], b["img_aug"])[0]
    want = numpy_lidar2img(
        b["intrinsics"][0].numpy(),
        b["cam2ego"][0].numpy(),
        b["lidar2ego"][0].numpy(),
        b["img_aug"][0].numpy(),
    )
    assert np.allclose(got.numpy(), want, rtol=1e-5, atol=1e-3)


def test_project_to_cameras_pixels_and_visibility():
    cfg = get_config("r50_nusc")
    b = _rig_batch(cfg)
    l2i = model_lidar2img(b["intrinsics"], b["cam2ego"], b["lidar2ego"], b["img_aug"])  # (1,6,4,4)
    wp, hp = cfg.padded_size
    # lidar frame: x right, y forward. 10 m ahead on the ground, 10 m behind, and straight up
    pts = torch.tensor([[[0.0, 10.0, -1.6], [0.0, -10.0, -1.6], [0.0, 0.0, 50.0]]])
    uv, vis = project_to_cameras(pts, l2i, (hp, wp))
    assert uv.shape == (1, 6, 3, 2) and vis.shape == (1, 6, 3)
    front, back = 0, 3  # CAM_FRONT, CAM_BACK
    assert vis[0, front, 0] and not vis[0, back, 0]
    assert vis[0, back, 1] and not vis[0, front, 1]
    assert not vis[0, :, 2].any()  # nobody looks straight up
    # the pixel is the homogeneous projection, normalised by the padded input size
    p = np.array([0.0, 10.0, -1.6, 1.0])
    q = l2i[0, front].double().numpy() @ p
    assert np.allclose(uv[0, front, 0].numpy(), [q[0] / q[2] / wp, q[1] / q[2] / hp], atol=1e-5)
    # the front camera sees the point in the lower half of its (unpadded) image, near the middle
    assert 0.4 < uv[0, front, 0, 0] < 0.6 and 0.5 < uv[0, front, 0, 1] * hp / cfg.input_size[1] < 1


def _plain_pv_attention(c=8, heads=2, points=1):
    """PV attention reduced to 'sample the feature at the projected point': no offsets, one
    point, identity projections."""
    attn = PVDeformableAttention(c, heads, points, dropout=0.0).eval()
    with torch.no_grad():
        attn.sampling_offsets.weight.zero_()
        attn.sampling_offsets.bias.zero_()
        for lin in (attn.value_proj, attn.output_proj):
            lin.weight.copy_(torch.eye(c))
            lin.bias.zero_()
    return attn


def test_pv_attention_averages_the_cameras_that_see_a_point():
    cfg = get_config("r50_nusc")
    b = _rig_batch(cfg)
    l2i = model_lidar2img(b["intrinsics"], b["cam2ego"], b["lidar2ego"], b["img_aug"])
    wp, hp = cfg.padded_size
    c, n, fh, fw = 8, 6, 15, 25
    feats = torch.arange(1.0, n + 1)[None, :, None, None, None].expand(1, n, c, fh, fw).contiguous()
    pts = torch.tensor([[[0.0, 12.0, -1.6], [0.0, -12.0, -1.6], [0.0, 0.0, 60.0]]])  # front, back, sky
    uv, vis = project_to_cameras(pts, l2i, (hp, wp))
    attn = _plain_pv_attention(c)
    query = torch.zeros(3, 1, c)
    out = attn(query, torch.zeros_like(query), pts, feats, l2i, (hp, wp))
    for qi in range(3):
        seen = vis[0, :, qi].nonzero().flatten()
        want = (seen + 1.0).mean().item() if len(seen) else 0.0
        # interior samples of a constant map are the constant (bilinear, no border mixing)
        assert out[qi, 0].allclose(torch.full((c,), want), atol=1e-4), (qi, seen, out[qi, 0])
    assert out[2].abs().max() == 0  # seen by nobody: the query is left as it was


def test_pv_attention_reads_the_height_of_3d_references():
    """A 3-D reference point moved up by 1 m samples another image row."""
    cfg = get_config("r50_nusc")
    b = _rig_batch(cfg)
    l2i = model_lidar2img(b["intrinsics"], b["cam2ego"], b["lidar2ego"], b["img_aug"])
    wp, hp = cfg.padded_size
    c, n, fh, fw = 8, 6, 15, 25
    rows = torch.arange(fh, dtype=torch.float32)[None, None, None, :, None]
    feats = rows.expand(1, n, c, fh, fw).contiguous()
    attn = _plain_pv_attention(c)
    ctx = CameraContext(feats, l2i, (hp, wp), cfg.pc_range, -1.6)
    ref2 = torch.tensor([[[0.5, 0.7]]])  # normalised (x, y): 0 m right, 12 m ahead
    low = ctx.reference_metres(ref2)
    assert torch.allclose(low, torch.tensor([[[0.0, 12.0, -1.6]]]), atol=1e-5)
    r3 = torch.tensor([[[0.5, 0.7, (-0.6 + 10) / 20]]])  # the same point 1 m higher
    high = ctx.reference_metres(r3)
    assert torch.allclose(high, torch.tensor([[[0.0, 12.0, -0.6]]]), atol=1e-5)
    q = torch.zeros(1, 1, c)
    v_low = attn(q, q, low, feats, l2i, (hp, wp))[0, 0, 0]
    v_high = attn(q, q, high, feats, l2i, (hp, wp))[0, 0, 0]
    assert v_high < v_low - 0.3  # higher on the ground -> higher in the image (smaller row)


@pytest.mark.parametrize(
    "name, bev_attn, pv_attn, lss",
    [
        ("tiny", True, False, True),
        ("tiny_pv", False, True, True),
        ("tiny_hybrid", True, True, True),
        ("tiny_bevfree", False, True, False),
    ],
)
def test_cross_attention_kinds_forward_backward(name, bev_attn, pv_attn, lss):
    cfg = get_config(name)
    torch.manual_seed(0)
    model = build_model(cfg)
    keys = set(model.state_dict())
    assert any(".cross_attn." in k for k in keys) == bev_attn
    assert any(".pv_attn." in k for k in keys) == pv_attn
    assert any(k.startswith("lss.") for k in keys) == lss
    assert any(k.startswith("seg_head.") for k in keys) == lss
    batch = _rig_batch(cfg)
    model.train()
    out = model(**batch)
    assert out["pts"].shape == (cfg.num_layers, 1, cfg.num_vec_one2one, cfg.num_pts, 2)
    assert ("bev" in out) == lss and ("depth_logits" in out) == lss and ("bev_seg" in out) == lss
    assert out["pv_seg"].shape == (1, 6, 1, *cfg.feat_size[::-1])
    loss = out["pts"].sum() + out["cls"].sum() + out["pts_one2many"].sum()
    loss.backward()
    if pv_attn:
        g = model.decoder.layers[0].pv_attn.sampling_offsets.weight.grad
        assert g is not None and g.abs().sum() > 0
    model.eval()
    with torch.no_grad():
        preds = decode(*(t[-1] for t in (model(**batch)["cls"], model(**batch)["pts"])), cfg)
    assert len(preds[0]) == cfg.max_num


def test_pv_cross_attention_changes_the_output():
    """PV and hybrid decode from the cameras: other images, other points, with the BEV the same."""
    cfg = get_config("tiny_bevfree")
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    batch = _rig_batch(cfg)
    with torch.no_grad():
        a = model(**batch)["pts"]
        batch2 = dict(batch, img=batch["img"].flip(-1))
        b = model(**batch2)["pts"]
    assert not torch.allclose(a, b)


def test_3d_points_through_head_and_decode():
    cfg = get_config(
        "tiny",
        code_size=3,
        cross_attn="hybrid",
        pc_range=(-15, -30, -5, 15, 30, 3),
        voxel_size=(0.3, 0.3, 8.0),
    )
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    assert model.reference_points.out_features == 3 and model.reg_branches[0][-1].out_features == 3
    with torch.no_grad():
        out = model(**_rig_batch(cfg))
    assert out["pts"].shape[-1] == 3
    pred = decode(out["cls"][-1], out["pts"][-1], cfg)[0]
    assert pred.pts.shape == (cfg.max_num, cfg.num_pts, 3)
    assert (pred.pts[..., 2] >= -5).all() and (pred.pts[..., 2] <= 3).all()


@pytest.mark.parametrize(
    "name", ["r50_nusc_pv", "r50_nusc_hybrid", "r50_nusc_bevfree", "r50_av2_3d", "r50_av2_3d_hybrid"]
)
def test_paper_configs_build(name):
    cfg = get_config(name)
    model = build_model(cfg)
    n_params = sum(p.numel() for p in model.parameters())
    base = sum(p.numel() for p in build_model(get_config("r50_nusc")).parameters())
    if name == "r50_nusc_bevfree":
        assert model.lss is None and n_params < base - 5_000_000
    if "hybrid" in name:  # one more attention + LayerNorm per layer
        per_layer = 256 * (64 + 32 + 256 + 256) + 64 + 32 + 256 + 256 + 2 * 256
        assert n_params - base == 6 * per_layer + (0 if "nusc" in name else 6 * 257 + 257)


def test_av2_config_is_the_official_one():
    cfg = get_config("r50_av2_3d")
    assert cfg.cam_names == AV2_CAM_NAMES and cfg.num_cams == 7
    assert cfg.pc_range == (-30.0, -15.0, -5.0, 30.0, 15.0, 3.0) and cfg.voxel_size == (0.15, 0.15, 8.0)
    assert (cfg.bev_h, cfg.bev_w, cfg.code_size) == (100, 200, 3)
    assert cfg.lss_grid == (400, 200, 1)
    assert cfg.pad_square and cfg.padded_size == (640, 640) and cfg.feat_size == (20, 20)
    assert int(2048 * cfg.img_scale) == cfg.input_size[0] == cfg.input_size[1]


def test_pad_square_keeps_the_portrait_camera_undistorted():
    """An AV2 portrait front image (W 1550, H 2048) is padded to 2048 x 2048 before the 0.3
    resize: its content fills the left 465 columns, the rest is black (normalised), and K keeps
    its scale (the same img_aug as the landscape cameras)."""
    cfg = get_config("r50_av2_3d")
    portrait = np.full((2048, 1550, 3), 200, np.uint8)
    landscape = np.full((1550, 2048, 3), 200, np.uint8)
    k = np.array([[1700.0, 0, 775], [0, 1700.0, 1024], [0, 0, 1]])
    calib = {"intrinsics": np.stack([k, k]), "cam2ego": np.stack([np.eye(4)] * 2), "lidar2ego": np.eye(4)}
    s = preprocess_sample([portrait, landscape], calib, cfg)
    mean, std = np.array(cfg.img_mean), np.array(cfg.img_std)  # RGB order, as the channels
    grey, black = (200 - mean) / std, (0 - mean) / std
    img = s["img"]  # (2, 3, 640, 640); content 465 px on the short side, 614 on the long
    assert np.allclose(img[0, :, 100, 400], grey, atol=1e-4)
    assert np.allclose(img[0, :, 100, 500], black, atol=1e-4)  # right of the portrait image
    assert np.allclose(img[1, :, 400, 500], grey, atol=1e-4)
    assert np.allclose(img[1, :, 500, 100], black, atol=1e-4)  # below the landscape image
    assert np.allclose(img[:, :, 620, 620], 0.0)  # the stride padding after normalisation
    assert np.allclose(s["intrinsics"][0], s["intrinsics"][1]) and np.allclose(
        s["intrinsics"][0], k, atol=2.0
    )


def test_config_version_2_upgrade_and_validation():
    assert CONFIG_VERSION == 2
    d = get_config("r50_nusc").to_dict()
    for key in ("cross_attn", "bev_encoder", "pv_ground_z", "pad_square"):
        del d[key]
    old = ModelConfig.from_dict(d, "old.pt", version=1)  # a version-1 file: BEV, LSS, no padding
    assert old == get_config("r50_nusc")
    with pytest.raises(ValueError, match="cross_attn='sideways'"):
        get_config("tiny", cross_attn="sideways")
    with pytest.raises(ValueError, match="BEV-free .* needs cross_attn 'pv'"):
        get_config("tiny", bev_encoder=False, cross_attn="hybrid", bev_seg=False)
    with pytest.raises(ValueError, match="no BEV to segment"):
        get_config("tiny", bev_encoder=False, cross_attn="pv")
    assert upgrade_config_dict(get_config("tiny_pv").to_dict(), 2) == get_config("tiny_pv").to_dict()
    assert math.isclose(get_config("r50_nusc_pv").pv_ground_z, -1.6)
