"""Model configurations as dataclasses: the single source of truth for every model dimension.

A :class:`ModelConfig` travels inside every model file (see ``checkpoint.py``), so a loaded
model always knows its classes, point count, perception range, image normalisation, input size
and camera count.

Named configurations (``get_config(name)``):

``r50_nusc``
    The official ``maptrv2_nusc_r50_24ep.py`` (ResNet-50 C5, FPN 256, LSS with 68 depth bins,
    BEV 200x100, 6 decoupled decoder layers, 50 + 300 queries, K = 6), value for value.
``r50_nusc_centerline``
    The official ``..._w_centerline.py``: 4 classes and 70 one-to-one queries.
``r50_nusc_pv`` / ``r50_nusc_hybrid`` / ``r50_nusc_bevfree``
    The paper's cross-attention ablation on ``r50_nusc`` (the released code has BEV
    cross-attention only, so these are our reading of the paper): PV-based cross-attention (map
    queries' reference points on the ground plane ``pv_ground_z`` = -1.6 m in the lidar frame,
    projected into every camera, deformable sampling with the BEV attention's 8 heads x 4 points
    on the FPN feature, averaged over the cameras that see the point), hybrid (BEV then PV in
    every layer) and BEV-free (PV only, no LSS module, so no depth and no BEV-seg loss).
``r50_av2_3d`` / ``r50_av2_3d_hybrid``
    The official ``maptrv2_av2_3d_r50_6ep.py`` (7 ring cameras, each padded to 2048x2048
    (``pad_square``: the portrait front camera gets black columns on the right) and scaled by 0.3: 614x614 padded to 640x640, stride-32 feature 20x20; pc_range
    [-30, -15, -5, 30, 15, 3] with x forward, voxel z 8 m, BEV 100 x 200, ``code_size`` 3 with the
    height predicted and supervised; every other value as ``r50_nusc``), and its hybrid
    cross-attention variant (our choice, as above; PV references use the predicted height).
    ``r50_av2_3d_centerline`` is the official ``..._w_centerline.py`` (4 classes, 70 queries).
``r18_realtime``
    Our choice (no official MapTRv2-R18 config exists): the MapTRv2 head on ResNet-18 C5 at image
    scale 0.2 (1600x900 -> 320x180, padded 320x192), FPN/embedding 256, 8 heads, BEV 100x50
    pooled directly on 0.6 m cells (no stride-2 downsample block: at 256 channels its three 3x3
    convs on a 0.3 m grid would cost ~18 GMAC per frame, more than the backbone), 40 depth bins of
    0.85 m, ASPP mid 96, 6 decoupled decoder layers, 50 + 300 queries (K = 6): the MapTR-nano
    image scale and backbone with the full v2 head, as the paper's "MapTRv2-R18" row describes.
``tiny``
    Trained from scratch on the synthetic world on 2 CPU cores. Input 1600x900 x 0.16 = 256x144
    (padded 256x160); a ResNet-18-layout backbone of base width 32 with three stages only, so the
    feature stride is 16 (10x16 feature per camera: more LSS rays than stride 32); embeddings 64,
    4 heads, FFN 128, 3 decoder layers; depth bins 1..35 m step 1 (34); LSS pooled on a 0.3 m grid
    (200x100) then downsampled by 2 -> BEV 100x50 (0.6 m cells); 40 one-to-one queries and a
    one-to-many group of 120 (T = 3x, K = 3); ASPP mid 32, two depth BasicBlocks; no GridMask and
    no dropout (small data, short schedule); BN trainable, nothing frozen (no pretrained weights).
    Forward + backward of one 6-camera sample is about 0.3 s on 2 idle CPU cores.
``tiny_pv`` / ``tiny_hybrid`` / ``tiny_bevfree``
    ``tiny`` with the other cross-attention kinds (the synthetic-world ablation).
``tiny_3d`` / ``tiny_3d_hybrid``
    ``tiny`` for 3-D maps on the synthetic world's 7-camera ring rig (AV2 camera names, 2048x1550
    x 0.125 = 256x194, padded 256x224): ``code_size`` 3, z range [-5, 3] m in the lidar frame
    (the ground is at about -1.84 m, tilted by the body's pitch and roll), BEV or hybrid
    cross-attention.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..vocabulary import AV2_CAM_NAMES, CAM_NAMES, CLASS_NAMES, PC_RANGE, PV_GROUND_Z

SELF_ATTN_MODES = ("decoupled", "inter", "vanilla")
CROSS_ATTN_KINDS = ("bev", "pv", "hybrid")


@dataclass(frozen=True)
class ModelConfig:
    """Every dimension of a MapTRv2 model. Sizes are (width, height) for images, metres for space."""

    name: str = "custom"
    class_names: tuple[str, ...] = CLASS_NAMES[:3]
    cam_names: tuple[str, ...] = CAM_NAMES
    # --- images -------------------------------------------------------------------------------
    img_scale: float = 0.5  # network size = img_scale * nominal camera size
    input_size: tuple[int, int] = (800, 450)  # (W, H) after resize, before padding
    pad_divisor: int = 32  # pad bottom/right to a multiple of this
    pad_square: bool = False  # first pad each raw image bottom/right with 0 to a square (AV2)
    img_mean: tuple[float, float, float] = (123.675, 116.28, 103.53)  # RGB order
    img_std: tuple[float, float, float] = (58.395, 57.12, 57.375)
    to_rgb: bool = True  # incoming images are BGR
    # --- space --------------------------------------------------------------------------------
    pc_range: tuple[float, ...] = PC_RANGE
    voxel_size: tuple[float, float, float] = (0.15, 0.15, 20.0)  # LSS pooling grid
    dbound: tuple[float, float, float] = (1.0, 35.0, 0.5)  # depth bins (start, stop, step)
    lss_downsample: int = 2  # BEV downsample block stride (1 = none)
    bev_h: int = 200  # rows (y)
    bev_w: int = 100  # cols (x)
    # --- image backbone / neck ----------------------------------------------------------------
    backbone_depth: int = 50  # 18, 34 or 50
    backbone_width: int = 64  # torchvision base width (64)
    frozen_stages: int = 1  # -1: none; 0: stem; k: stem + layer1..k
    norm_eval: bool = True  # keep backbone BN in eval mode when training
    feat_down_sample: int = 32  # 32: C5 (layer4); 16: C4 (layer4 not built)
    use_grid_mask: bool = True  # GridMask on the images in training
    # --- LSS depth net ------------------------------------------------------------------------
    depth_mid_channels: int = 256
    depth_num_blocks: int = 3
    aspp_mid_channels: int = 96
    # --- transformer --------------------------------------------------------------------------
    embed_dims: int = 256
    num_heads: int = 8
    ffn_dims: int = 512
    num_layers: int = 6
    dropout: float = 0.1
    num_points_deform: int = 4  # sampling points per head of the BEV cross-attn
    self_attn_mode: str = "decoupled"  # "decoupled" | "inter" | "vanilla"
    cross_attn: str = "bev"  # "bev" | "pv" (camera features) | "hybrid" (BEV then PV per layer)
    bev_encoder: bool = True  # False: BEV-free (no LSS, no depth / BEV-seg heads; cross_attn "pv")
    pv_ground_z: float = PV_GROUND_Z  # 2-D maps: height (lidar frame) PV references are lifted to
    # --- queries / head -----------------------------------------------------------------------
    num_vec_one2one: int = 50
    num_vec_one2many: int = 300
    k_one2many: int = 6  # GT repeats for the one-to-many group
    one2many: bool = True  # use the one-to-many group in training
    num_pts: int = 20
    code_size: int = 2  # 2: (x, y); 3: (x, y, z)
    num_reg_fcs: int = 2
    bev_seg: bool = True
    pv_seg: bool = True
    max_num: int = 50  # decode: top-k over (query, class) scores

    # ------------------------------------------------------------------------------------------
    def __post_init__(self):
        for key in (
            "class_names",
            "cam_names",
            "input_size",
            "img_mean",
            "img_std",
            "pc_range",
            "voxel_size",
            "dbound",
        ):
            object.__setattr__(self, key, tuple(getattr(self, key)))
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first inconsistent field."""

        def bad(msg):
            raise ValueError(f"ModelConfig '{self.name}': {msg}")

        if self.self_attn_mode not in SELF_ATTN_MODES:
            bad(f"self_attn_mode={self.self_attn_mode!r}, expected one of {SELF_ATTN_MODES}")
        if self.cross_attn not in CROSS_ATTN_KINDS:
            bad(f"cross_attn={self.cross_attn!r}, expected one of {CROSS_ATTN_KINDS}")
        if not self.bev_encoder and self.cross_attn != "pv":
            bad(f"a BEV-free model (bev_encoder=False) needs cross_attn 'pv', got {self.cross_attn!r}")
        if not self.bev_encoder and self.bev_seg:
            bad("a BEV-free model (bev_encoder=False) has no BEV to segment: set bev_seg=False")
        if self.backbone_depth not in (18, 34, 50):
            bad(f"backbone_depth={self.backbone_depth}, expected 18, 34 or 50")
        if self.feat_down_sample not in (16, 32):
            bad(f"feat_down_sample={self.feat_down_sample}, expected 16 or 32")
        if self.pad_divisor % self.feat_down_sample:
            bad(
                f"pad_divisor {self.pad_divisor} is not a multiple of feat_down_sample "
                f"{self.feat_down_sample}"
            )
        if self.code_size not in (2, 3):
            bad(f"code_size={self.code_size}, expected 2 or 3")
        if self.embed_dims % self.num_heads:
            bad(f"embed_dims {self.embed_dims} not divisible by num_heads {self.num_heads}")
        if len(self.pc_range) != 6 or len(self.voxel_size) != 3 or len(self.dbound) != 3:
            bad("pc_range needs 6 values, voxel_size and dbound 3")
        if self.lss_downsample not in (1, 2):
            bad(f"lss_downsample={self.lss_downsample}, expected 1 or 2")
        nx, ny, nz = self.lss_grid
        if nz != 1:
            bad(f"the LSS grid must have one z cell, got {nz} (voxel_size[2] must equal the z range)")
        d = self.lss_downsample  # a stride-2 conv with padding 1 gives ceil(n / 2)
        if (-(-ny // d), -(-nx // d)) != (self.bev_h, self.bev_w):
            bad(
                f"bev (h={self.bev_h}, w={self.bev_w}) does not match the LSS grid {ny}x{nx} / "
                f"downsample {self.lss_downsample}"
            )
        if (
            not 1 <= len(self.class_names) <= len(CLASS_NAMES)
            or tuple(self.class_names) != CLASS_NAMES[: len(self.class_names)]
        ):
            bad(f"class_names {self.class_names} must be a prefix of {CLASS_NAMES}")
        if self.one2many and self.num_vec_one2many <= 0:
            bad("one2many is on but num_vec_one2many is 0")
        if self.max_num > self.num_vec_one2one * self.num_classes:
            bad(f"max_num {self.max_num} exceeds queries x classes")

    # ------------------------------------------------------------------------------------------
    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def num_cams(self) -> int:
        return len(self.cam_names)

    @property
    def padded_size(self) -> tuple[int, int]:
        """(W, H) of the network input after padding."""
        w, h = self.input_size
        d = self.pad_divisor
        return (-(-w // d) * d, -(-h // d) * d)

    @property
    def feat_size(self) -> tuple[int, int]:
        """(W, H) of the image feature map."""
        w, h = self.padded_size
        return (w // self.feat_down_sample, h // self.feat_down_sample)

    @property
    def num_depth_bins(self) -> int:
        start, stop, step = self.dbound
        return len(_arange(start, stop, step))

    @property
    def depth_bins(self) -> tuple[float, ...]:
        return tuple(_arange(*self.dbound))

    @property
    def lss_grid(self) -> tuple[int, int, int]:
        """(nx, ny, nz) cells of the LSS pooling grid."""
        r, v = self.pc_range, self.voxel_size
        return tuple(int(round((r[i + 3] - r[i]) / v[i])) for i in range(3))

    @property
    def num_vec_total(self) -> int:
        """Rows of the instance embedding (one-to-one + one-to-many)."""
        return self.num_vec_one2one + self.num_vec_one2many

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict, source: str = "config", version: int | None = None) -> ModelConfig:
        """Build from ``to_dict`` output written at config ``version`` (default: the current
        :data:`CONFIG_VERSION`). An older version is first upgraded in memory
        (:func:`upgrade_config_dict`); a key this version does not know, or one it needs and the
        dict lacks, is an error naming ``source``."""
        d = upgrade_config_dict(d, CONFIG_VERSION if version is None else version, source)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        missing = sorted(names - set(d))
        if unknown or missing:
            raise ValueError(
                f"{source}: model config keys do not fit config version {CONFIG_VERSION} of this "
                f"maptr_ros (unknown: {unknown}, missing: {missing})"
            )
        return cls(**d)

    def replace(self, **changes) -> ModelConfig:
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------------------ config versions
CONFIG_VERSION = 2
"""Version of the :class:`ModelConfig` key set. Model files and training checkpoints store it
next to the config; bump it whenever a field is added, renamed or removed, and append the step
that upgrades the previous version to :data:`CONFIG_UPGRADES`."""

ConfigUpgrade = Callable[[dict], dict]


def _v1_to_v2(d: dict) -> dict:
    """Version 2 added the cross-attention kind, the BEV-free switch, the PV ground height and
    square padding: a version 1 file is a BEV cross-attention model with an LSS encoder whose
    images are resized as they come."""
    return {"cross_attn": "bev", "bev_encoder": True, "pv_ground_z": PV_GROUND_Z, "pad_square": False, **d}


CONFIG_UPGRADES: tuple[ConfigUpgrade, ...] = (_v1_to_v2,)
"""``CONFIG_UPGRADES[i]`` turns a version ``i + 1`` config dict into version ``i + 2`` (so
``len(CONFIG_UPGRADES) == CONFIG_VERSION - 1``). A step gives every new field the value that
reproduces the old behaviour, so a file written before the field existed keeps its meaning.
Version 1 is the first versioned key set (the fields as of the first model files); version 2
added ``cross_attn``, ``bev_encoder``, ``pv_ground_z`` and ``pad_square``."""


def upgrade_config_dict(
    d: dict, version: int, source: str = "config", steps: Sequence[ConfigUpgrade] | None = None
) -> dict:
    """A config dict written at ``version`` -> the same config at the newest version ``steps``
    reach (default :data:`CONFIG_UPGRADES`: :data:`CONFIG_VERSION`). The input is not changed.

    Raises ValueError naming ``source`` for a version that is not a positive integer or that is
    newer than this maptr_ros reads."""
    steps = CONFIG_UPGRADES if steps is None else tuple(steps)
    newest = len(steps) + 1
    if isinstance(version, bool) or not isinstance(version, int) or version < 1:
        raise ValueError(f"{source}: model config version {version!r} is not a positive integer")
    if version > newest:
        raise ValueError(
            f"{source}: model config version {version} is newer than this maptr_ros reads "
            f"(up to {newest}); update maptr_ros"
        )
    d = dict(d)
    for step in steps[version - 1 :]:
        d = step(d)
    return d


def _arange(start, stop, step):
    """Like torch.arange(start, stop, step) on floats (the official frustum's depth values)."""
    n = int(-(-round((stop - start) / step, 9) // 1))
    return [start + i * step for i in range(n)]


def _r50_nusc() -> ModelConfig:
    return ModelConfig(name="r50_nusc")


def _r50_nusc_centerline() -> ModelConfig:
    return ModelConfig(name="r50_nusc_centerline", class_names=CLASS_NAMES, num_vec_one2one=70, max_num=50)


def _r18_realtime() -> ModelConfig:
    return ModelConfig(
        name="r18_realtime",
        img_scale=0.2,
        input_size=(320, 180),
        voxel_size=(0.6, 0.6, 20.0),
        dbound=(1.0, 35.0, 0.85),
        lss_downsample=1,
        bev_h=100,
        bev_w=50,
        backbone_depth=18,
        frozen_stages=-1,
        norm_eval=False,
    )


def _tiny() -> ModelConfig:
    return ModelConfig(
        name="tiny",
        img_scale=0.16,
        input_size=(256, 144),
        voxel_size=(0.3, 0.3, 20.0),
        dbound=(1.0, 35.0, 1.0),
        lss_downsample=2,
        bev_h=100,
        bev_w=50,
        backbone_depth=18,
        backbone_width=32,
        frozen_stages=-1,
        norm_eval=False,
        feat_down_sample=16,
        use_grid_mask=False,
        depth_mid_channels=64,
        depth_num_blocks=2,
        aspp_mid_channels=32,
        embed_dims=64,
        num_heads=4,
        ffn_dims=128,
        num_layers=3,
        dropout=0.0,
        num_vec_one2one=40,
        num_vec_one2many=120,
        k_one2many=3,
        max_num=40,
    )


def _r50_nusc_pv() -> ModelConfig:
    return ModelConfig(name="r50_nusc_pv", cross_attn="pv")


def _r50_nusc_hybrid() -> ModelConfig:
    return ModelConfig(name="r50_nusc_hybrid", cross_attn="hybrid")


def _r50_nusc_bevfree() -> ModelConfig:
    return ModelConfig(name="r50_nusc_bevfree", cross_attn="pv", bev_encoder=False, bev_seg=False)


def _r50_av2_3d() -> ModelConfig:
    """``maptrv2_av2_3d_r50_6ep.py``: 7 ring cameras padded to 2048x2048 and scaled by 0.3
    (614x614, padded 640x640), x forward 60 m x y 30 m x z [-5, 3], BEV 100 x 200, 3-D points."""
    return ModelConfig(
        name="r50_av2_3d",
        cam_names=AV2_CAM_NAMES,
        pad_square=True,
        img_scale=0.3,
        input_size=(614, 614),
        pc_range=(-30.0, -15.0, -5.0, 30.0, 15.0, 3.0),
        voxel_size=(0.15, 0.15, 8.0),
        bev_h=100,
        bev_w=200,
        code_size=3,
    )


def _r50_av2_3d_centerline() -> ModelConfig:
    """``maptrv2_av2_3d_r50_6ep_w_centerline.py``: 4 classes and 70 one-to-one queries."""
    return _r50_av2_3d().replace(name="r50_av2_3d_centerline", class_names=CLASS_NAMES, num_vec_one2one=70)


def _r50_av2_3d_hybrid() -> ModelConfig:
    return _r50_av2_3d().replace(name="r50_av2_3d_hybrid", cross_attn="hybrid")


def _tiny_3d() -> ModelConfig:
    return _tiny().replace(
        name="tiny_3d",
        cam_names=AV2_CAM_NAMES,
        img_scale=0.125,
        input_size=(256, 194),
        pc_range=(-15.0, -30.0, -5.0, 15.0, 30.0, 3.0),
        voxel_size=(0.3, 0.3, 8.0),
        code_size=3,
    )


def _tiny_variant(name: str, **changes) -> Callable[[], ModelConfig]:
    return lambda: _tiny().replace(name=name, **changes)


_CONFIGS = {
    "r50_nusc": _r50_nusc,
    "r50_nusc_centerline": _r50_nusc_centerline,
    "r50_nusc_pv": _r50_nusc_pv,
    "r50_nusc_hybrid": _r50_nusc_hybrid,
    "r50_nusc_bevfree": _r50_nusc_bevfree,
    "r50_av2_3d": _r50_av2_3d,
    "r50_av2_3d_centerline": _r50_av2_3d_centerline,
    "r50_av2_3d_hybrid": _r50_av2_3d_hybrid,
    "r18_realtime": _r18_realtime,
    "tiny": _tiny,
    "tiny_pv": _tiny_variant("tiny_pv", cross_attn="pv"),
    "tiny_hybrid": _tiny_variant("tiny_hybrid", cross_attn="hybrid"),
    "tiny_bevfree": _tiny_variant("tiny_bevfree", cross_attn="pv", bev_encoder=False, bev_seg=False),
    "tiny_3d": _tiny_3d,
    "tiny_3d_hybrid": lambda: _tiny_3d().replace(name="tiny_3d_hybrid", cross_attn="hybrid"),
}
CONFIG_NAMES = tuple(_CONFIGS)


def get_config(name: str, **overrides) -> ModelConfig:
    """A named configuration, optionally with fields replaced (e.g. ``class_names=CLASS_NAMES``)."""
    if name not in _CONFIGS:
        raise KeyError(f"unknown model config {name!r}; known: {', '.join(CONFIG_NAMES)}")
    cfg = _CONFIGS[name]()
    return cfg.replace(**overrides) if overrides else cfg
