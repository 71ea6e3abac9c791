"""MapTRv2: surround images -> BEV (LSS) -> hierarchical queries -> map decoder -> vectors.

The decoder's cross-attention reads the BEV (``cross_attn="bev"``), the camera features at the
projected reference points (``"pv"``) or both (``"hybrid"``); a BEV-free model
(``bev_encoder=False``) has no LSS module at all and decodes from the camera features only.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch
from torch import nn

from .attention import BEVDeformableAttention
from .backbone import build_backbone
from .config import ModelConfig
from .decoder import CameraContext, MapDecoder
from .grid_mask import grid_mask
from .head import class_scores, cls_branch, reg_branch, seg_head
from .lss import LSSTransform
from .neck import FPN1


def group_attention_mask(num_one2one: int, num_total: int, device=None) -> torch.Tensor:
    """(V, V) bool, True = blocked: the one-to-one and one-to-many groups never see each other."""
    mask = torch.zeros(num_total, num_total, dtype=torch.bool, device=device)
    mask[num_one2one:, :num_one2one] = True
    mask[:num_one2one, num_one2one:] = True
    return mask


def check_inputs(img, intrinsics, cam2ego, lidar2ego, img_aug, stride: int) -> None:
    """Raise ValueError naming the first input whose shape does not fit the batch contract."""
    if img.dim() != 5 or img.shape[2] != 3:
        raise ValueError(f"MapTRv2: img must be (B, N, 3, H, W), got {tuple(img.shape)}")
    b, n, _, h, w = img.shape
    if h % stride or w % stride:
        raise ValueError(
            f"MapTRv2: image size {h}x{w} is not a multiple of {stride} (pad the images, see preprocess)"
        )
    for name, t, shape in (
        ("intrinsics", intrinsics, (b, n, 3, 3)),
        ("cam2ego", cam2ego, (b, n, 4, 4)),
        ("lidar2ego", lidar2ego, (b, 4, 4)),
        ("img_aug", img_aug, (b, n, 4, 4)),
    ):
        if tuple(t.shape) != shape:
            raise ValueError(f"MapTRv2: {name} has shape {tuple(t.shape)}, expected {shape}")


def rigid_inverse(m: torch.Tensor) -> torch.Tensor:
    """(..., 4, 4) rigid transforms -> their inverses ``[R^T, -R^T t]`` (no general 4x4 inverse,
    so the exported graph keeps standard ops)."""
    r_t = m[..., :3, :3].transpose(-1, -2)
    out = torch.zeros_like(m)
    out[..., :3, :3] = r_t
    out[..., :3, 3] = -(r_t @ m[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def model_lidar2img(intrinsics, cam2ego, lidar2ego, img_aug) -> torch.Tensor:
    """(B,N,4,4) lidar -> padded input pixels: ``img_aug @ K4 @ inv(cam2ego) @ lidar2ego``
    (the same product as :func:`maptr_ros.geometry.lidar2img`), float32."""
    k4 = torch.zeros_like(img_aug, dtype=torch.float32)
    k4[..., :3, :3] = intrinsics.float()
    k4[..., 3, 3] = 1.0
    return img_aug.float() @ k4 @ rigid_inverse(cam2ego.float()) @ lidar2ego.float()[:, None]


class MapTRv2(nn.Module):
    """The whole network.

    forward(img (B,N,3,Hp,Wp), intrinsics (B,N,3,3), cam2ego (B,N,4,4), lidar2ego (B,4,4),
    img_aug (B,N,4,4)) -> dict (see ``forward``). Hp, Wp must be multiples of the feature stride.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        c = cfg.embed_dims
        self.img_backbone = build_backbone(cfg)
        self.img_neck = FPN1(self.img_backbone.out_channels, c)
        self.lss = LSSTransform(cfg) if cfg.bev_encoder else None
        self.decoder = MapDecoder(cfg)
        self.reference_points = nn.Linear(c, cfg.code_size)
        self.instance_embedding = nn.Embedding(cfg.num_vec_total, 2 * c)
        self.pts_embedding = nn.Embedding(cfg.num_pts, 2 * c)
        self.cls_branches = nn.ModuleList(
            [cls_branch(c, cfg.num_classes, cfg.num_reg_fcs) for _ in range(cfg.num_layers)]
        )
        self.reg_branches = nn.ModuleList(
            [reg_branch(c, cfg.code_size, cfg.num_reg_fcs) for _ in range(cfg.num_layers)]
        )
        self.seg_head = seg_head(c) if cfg.bev_seg and cfg.bev_encoder else None
        self.pv_seg_head = seg_head(c) if cfg.pv_seg else None
        self._rng = np.random.default_rng()
        self.head_autocast = False  # False: LSS + decoder + heads in float32 under autocast
        self.init_weights()
        self.set_channels_last(True)

    def set_channels_last(self, enabled: bool = True) -> MapTRv2:
        """Conv weights and activations in NHWC (default) or NCHW. Same values; NHWC trains about
        15% faster on CPU in float32 and runs bf16 convolutions about twice as fast."""
        self.to(memory_format=torch.channels_last if enabled else torch.contiguous_format)
        self.channels_last = enabled
        if self.lss is not None:
            self.lss.channels_last = enabled
        return self

    def init_weights(self):
        """Official init: xavier-uniform on every LSS / decoder / reference matrix, then the
        deformable-attention init (the backbone and the heads keep their own)."""
        for module in (self.lss, self.decoder, self.reference_points):
            for p in module.parameters() if module is not None else ():
                if p.dim() > 1:
                    nn.init.xavier_uniform_(p)
        nn.init.zeros_(self.reference_points.bias)
        for m in self.decoder.modules():
            if isinstance(m, BEVDeformableAttention):  # PVDeformableAttention included
                m.init_weights()

    # ------------------------------------------------------------------------------------------
    def extract_img_feat(self, img: torch.Tensor) -> torch.Tensor:
        """img (B,N,3,Hp,Wp) -> FPN feature (B,N,C,fH,fW); GridMask in training if configured."""
        b, n = img.shape[:2]
        x = img.flatten(0, 1)
        if self.training and self.cfg.use_grid_mask:
            x = grid_mask(x, self._rng)
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        x = self.img_neck(self.img_backbone(x))
        return x.view(b, n, *x.shape[1:])

    def queries(self, num_vec: int):
        """Hierarchical queries: (query (V*P,C), query_pos (V*P,C)), vector-major q = v*P + p;
        query_pos is the first half of the summed instance + point embedding."""
        c = self.cfg.embed_dims
        emb = self.pts_embedding.weight[None] + self.instance_embedding.weight[:num_vec, None]
        emb = emb.flatten(0, 1)
        return emb[:, c:], emb[:, :c]

    def head_precision(self, device_type: str = "cpu"):
        """Context for everything after the image neck: autocast off (float32), as the official
        model runs its head with ``force_fp32`` under mixed precision; ``self.head_autocast = True``
        lets autocast reach the head too."""
        if self.head_autocast:
            return contextlib.nullcontext()
        return torch.autocast(device_type, enabled=False)

    def decode_queries(
        self,
        bev: torch.Tensor | None,
        num_vec: int,
        group_mask: torch.Tensor | None,
        cams: CameraContext | None = None,
    ):
        """bev (B,C,H,W) (None for a BEV-free model), cams (PV / hybrid cross-attention) ->
        (cls (L,B,V,C_cls), pts (L,B,V,P,code))."""
        if bev is not None:
            b, c, h, w = bev.shape
        else:
            b, (h, w) = cams.feats.shape[0], (self.cfg.bev_h, self.cfg.bev_w)
        query, pos = self.queries(num_vec)
        ref0 = torch.sigmoid(self.reference_points(pos))[None].expand(b, -1, -1)  # (B, V*P, code)
        query = query[:, None].expand(-1, b, -1)
        pos = pos[:, None].expand(-1, b, -1)
        value = None
        if bev is not None:
            value = bev.flatten(2).transpose(1, 2)  # (B, H*W, C)
            if torch.is_autocast_enabled(bev.device.type):  # cast once, not in every layer
                value = value.to(torch.get_autocast_dtype(bev.device.type))
        hidden, points = self.decoder(
            query, pos, ref0, value, (h, w), num_vec, list(self.reg_branches), group_mask, cams
        )
        cls = torch.stack(
            [class_scores(h_l, branch, num_vec) for h_l, branch in zip(hidden, self.cls_branches)]
        )
        pts = points.view(points.shape[0], b, num_vec, self.cfg.num_pts, self.cfg.code_size)
        return cls, pts

    def forward(
        self, img, intrinsics, cam2ego, lidar2ego, img_aug, dense: bool | None = None
    ) -> dict[str, torch.Tensor]:
        """Returns a dict:
        ``cls`` (L,B,V,C) logits and ``pts`` (L,B,V,P,code) in [0,1] for the one-to-one queries;
        ``cls_one2many`` / ``pts_one2many`` (L,B,T,·) only in training with one-to-many on;
        ``bev_seg`` (B,1,bev_h,bev_w), ``pv_seg`` (B,N,1,fH,fW) logits when configured and
        ``dense`` (default: in training only; inference skips the seg heads);
        ``depth_logits`` (B,N,D,fH,fW); ``bev`` (B,C,bev_h,bev_w) the BEV feature (these two
        only with a BEV encoder).
        """
        cfg = self.cfg
        check_inputs(img, intrinsics, cam2ego, lidar2ego, img_aug, cfg.feat_down_sample)
        feats = self.extract_img_feat(img)
        with self.head_precision(img.device.type):
            bev = depth = cams = None
            if self.lss is not None:
                bev, depth = self.lss(feats, img.shape[-2:], intrinsics, cam2ego, lidar2ego, img_aug)
            if cfg.cross_attn != "bev":
                cams = self.camera_context(feats, img.shape[-2:], intrinsics, cam2ego, lidar2ego, img_aug)
            return self._decode_all(feats, bev, depth, dense, cams)

    def camera_context(self, feats, img_hw, intrinsics, cam2ego, lidar2ego, img_aug) -> CameraContext:
        """What the PV cross-attention reads (see :class:`CameraContext`)."""
        if not torch.is_autocast_enabled(feats.device.type):  # e.g. bf16 neck, fp32 head
            feats = feats.float()
        l2i = model_lidar2img(intrinsics, cam2ego, lidar2ego, img_aug)
        cfg = self.cfg
        return CameraContext(feats, l2i, (int(img_hw[0]), int(img_hw[1])), cfg.pc_range, cfg.pv_ground_z)

    def _decode_all(self, feats, bev, depth, dense, cams=None):
        """Queries, seg heads and the output dict (see ``forward``)."""
        cfg = self.cfg
        v1 = cfg.num_vec_one2one
        use_many = self.training and cfg.one2many and cfg.num_vec_one2many > 0
        num_vec = cfg.num_vec_total if use_many else v1
        mask = group_attention_mask(v1, num_vec, feats.device) if use_many else None
        cls, pts = self.decode_queries(bev, num_vec, mask, cams)
        out = {"cls": cls[:, :, :v1], "pts": pts[:, :, :v1]}
        if bev is not None:
            out.update(depth_logits=depth, bev=bev)
        if use_many:
            out["cls_one2many"] = cls[:, :, v1:]
            out["pts_one2many"] = pts[:, :, v1:]
        dense = self.training if dense is None else dense
        if dense and self.seg_head is not None:
            out["bev_seg"] = self.seg_head(bev)
        if dense and self.pv_seg_head is not None:
            b, n = feats.shape[:2]
            dtype = self.pv_seg_head[0].weight.dtype if bev is None else bev.dtype
            pv = self.pv_seg_head(feats.flatten(0, 1).to(dtype))
            out["pv_seg"] = pv.view(b, n, *pv.shape[1:])
        return out


def build_model(cfg: ModelConfig) -> MapTRv2:
    """A freshly initialised MapTRv2 for ``cfg``."""
    return MapTRv2(cfg)
