"""Convert an official MapTRv2 checkpoint (mmcv format) into a maptr_ros model file
(:func:`import_checkpoint`; the command ``maptr-import-checkpoint`` is
:mod:`maptr_ros.tools.import_checkpoint`).

Official nuScenes (``r50_nusc``, ``r50_nusc_centerline``) and Argoverse 2 3-D checkpoints
(``r50_av2_3d``, ``r50_av2_3d_centerline``; detected from the class count and the point size)
convert. The PV / hybrid / BEV-free configs have no official checkpoint (the released code has
BEV cross-attention only): importing into them is refused by the key check (PV keys missing).

Every official key is either renamed onto our model or on :data:`DROPPED` (parameters that
exist in the official module tree but are dead in the MapTRv2 LSS configs, plus loss buffers).
A key that is neither, a key our model needs that the checkpoint lacks, or a shape that differs
is an error that names it. The converted weights are then loaded strictly.
"""

from __future__ import annotations

import re
from pathlib import Path

import torch

from ..vocabulary import AV2_CAM_NAMES, MODEL_LIDAR_POSE_KEY
from .checkpoint import (
    ModelFileError,
    disallowed_global,
    load_error_summary,
    load_state_strict,
    save_model_file,
)
from .config import ModelConfig, get_config
from .maptrv2 import build_model

HEAD = "pts_bbox_head."
DROPPED = (
    r"pts_bbox_head\.code_weights",
    r"pts_bbox_head\.positional_encoding\..*",
    r"pts_bbox_head\.transformer\.level_embeds",
    r"pts_bbox_head\.transformer\.cams_embeds",
    r"pts_bbox_head\.transformer\.can_bus_mlp\..*",
    r"pts_bbox_head\.transformer\.encoder\.(dx|bx|nx)",
    r"pts_bbox_head\.loss_(seg|pv_seg)\.loss_fn\.pos_weight",
)
"""Official keys without a counterpart (unused with the LSS encoder, or loss constants)."""

_NORMS = {"0": "norm_inst", "1": "norm_pts", "2": "norm_cross", "3": "norm_ffn"}
_ATTNS = {"0": "attn_inst.attn", "1": "attn_pts.attn", "2": "cross_attn"}
_RULES: list[tuple[str, object]] = [
    (r"img_backbone\.(.*)", r"img_backbone.\1"),
    (r"img_neck\.(.*)", r"img_neck.\1"),
    (r"pts_bbox_head\.transformer\.encoder\.(depth_net|downsample)\.(.*)", r"lss.\1.\2"),
    (r"pts_bbox_head\.transformer\.reference_points\.(.*)", r"reference_points.\1"),
    (
        r"pts_bbox_head\.transformer\.decoder\.layers\.(\d+)\.attentions\.(\d)\.(?:attn\.)?(.*)",
        lambda m: f"decoder.layers.{m[1]}.{_ATTNS[m[2]]}.{m[3]}" if m[2] in _ATTNS else None,
    ),
    (r"pts_bbox_head\.transformer\.decoder\.layers\.(\d+)\.ffns\.0\.(.*)", r"decoder.layers.\1.ffn.\2"),
    (
        r"pts_bbox_head\.transformer\.decoder\.layers\.(\d+)\.norms\.(\d)\.(.*)",
        lambda m: f"decoder.layers.{m[1]}.{_NORMS[m[2]]}.{m[3]}" if m[2] in _NORMS else None,
    ),
    (
        r"pts_bbox_head\.(cls_branches|reg_branches|seg_head|pv_seg_head|instance_embedding|"
        r"pts_embedding)\.(.*)",
        r"\1.\2",
    ),
]


_INVERSE_ATTNS = {v: k for k, v in _ATTNS.items()}
_INVERSE_NORMS = {v: k for k, v in _NORMS.items()}
_INVERSE_RULES: list[tuple[str, object]] = [
    (r"(img_backbone|img_neck)\.(.*)", r"\1.\2"),
    (r"lss\.(depth_net|downsample)\.(.*)", r"pts_bbox_head.transformer.encoder.\1.\2"),
    (r"reference_points\.(.*)", r"pts_bbox_head.transformer.reference_points.\1"),
    (
        r"decoder\.layers\.(\d+)\.(attn_inst\.attn|attn_pts\.attn|cross_attn)\.(.*)",
        lambda m: (
            f"pts_bbox_head.transformer.decoder.layers.{m[1]}.attentions.{_INVERSE_ATTNS[m[2]]}."
            + ("attn." if m[2].endswith(".attn") else "")
            + m[3]
        ),
    ),
    (r"decoder\.layers\.(\d+)\.ffn\.(.*)", r"pts_bbox_head.transformer.decoder.layers.\1.ffns.0.\2"),
    (
        r"decoder\.layers\.(\d+)\.(norm_inst|norm_pts|norm_cross|norm_ffn)\.(.*)",
        lambda m: f"pts_bbox_head.transformer.decoder.layers.{m[1]}.norms.{_INVERSE_NORMS[m[2]]}.{m[3]}",
    ),
    (
        r"(cls_branches|reg_branches|seg_head|pv_seg_head|instance_embedding|pts_embedding)\.(.*)",
        r"pts_bbox_head.\1.\2",
    ),
]


def ours_to_official(key: str) -> str | None:
    """The official key that :func:`official_to_ours` maps onto our parameter ``key`` (None if none)."""
    for pattern, repl in _INVERSE_RULES:
        m = re.fullmatch(pattern, key)
        if m:
            return repl(m) if callable(repl) else m.expand(repl)
    return None


def _official_name(ours: str) -> str:
    """``official.key (ours: our.key)`` for messages about keys the official file lacks."""
    official = ours_to_official(ours)
    return f"{official} (ours: {ours})" if official else ours


class CheckpointImportError(ModelFileError):
    """An official checkpoint that does not convert; the message names the file and the keys."""


def is_dropped(key: str) -> bool:
    return any(re.fullmatch(p, key) for p in DROPPED)


def official_to_ours(key: str) -> str | None:
    """Our parameter name for an official key, or None if no rule applies."""
    for pattern, repl in _RULES:
        m = re.fullmatch(pattern, key)
        if m:
            return repl(m) if callable(repl) else m.expand(repl)
    return None


def detect_config(state: dict[str, torch.Tensor]) -> ModelConfig:
    """The official config a state dict was trained with: 3-D points (a 3-row reference-point
    layer) -> the AV2 3-D configs, else nuScenes; 3 classes -> the plain config, 4 -> centerline."""
    w = state.get(HEAD + "cls_branches.0.6.weight")
    if w is None:
        raise KeyError("no 'pts_bbox_head.cls_branches.0.6.weight': not a MapTRv2 checkpoint")
    ref = state.get(HEAD + "transformer.reference_points.weight")
    base = "r50_av2_3d" if ref is not None and ref.shape[0] == 3 else "r50_nusc"
    return get_config(base + ("_centerline" if w.shape[0] == 4 else ""))


def convert_state_dict(
    state: dict[str, torch.Tensor], cfg: ModelConfig, source: str = "checkpoint"
) -> dict[str, torch.Tensor]:
    """Official state dict -> our state dict for ``cfg``; every problem is raised at once."""
    state = {k[len("module.") :] if k.startswith("module.") else k: v for k, v in state.items()}
    own = build_model(cfg).state_dict()
    out, unknown, shapes = {}, [], []
    for key, value in state.items():
        if is_dropped(key):
            continue
        ours = official_to_ours(key)
        if ours is None or ours not in own:
            unknown.append(key)
            continue
        if tuple(value.shape) != tuple(own[ours].shape):
            shapes.append(f"{key}: checkpoint {tuple(value.shape)} vs {cfg.name} {tuple(own[ours].shape)}")
            continue
        out[ours] = value.to(own[ours].dtype)
    missing = [_official_name(k) for k in sorted(set(own) - set(out) - {official_to_ours(k) for k in state})]
    problems = []
    for name, items in (("unexpected", unknown), ("mis-shaped", shapes), ("missing", missing)):
        if items:
            problems.append(
                f"{len(items)} {name}: " + ", ".join(items[:10]) + (", ..." if len(items) > 10 else "")
            )
    if problems:
        raise CheckpointImportError(
            f"{source}: official keys do not fit config '{cfg.name}': " + "; ".join(problems)
        )
    return out


def read_official(path, trust_pickle: bool = False) -> dict[str, torch.Tensor]:
    """The ``state_dict`` of an mmcv checkpoint file (or a bare state dict)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"official checkpoint {path} does not exist")
    try:
        blob = torch.load(str(path), map_location="cpu", weights_only=not trust_pickle)
    except Exception as e:
        obj = None if trust_pickle else disallowed_global(e)
        if obj is not None:  # a genuine checkpoint whose metadata holds arbitrary Python objects
            raise CheckpointImportError(
                f"{path}: the checkpoint's metadata holds the Python object {obj}, which only full "
                "unpickling can build (it can run code): pass --trust-pickle if you trust the file"
            ) from e
        raise CheckpointImportError(
            f"{path}: not a readable PyTorch checkpoint ({load_error_summary(e)})"
        ) from e
    state = blob.get("state_dict", blob) if isinstance(blob, dict) else None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise CheckpointImportError(f"{path}: no tensor 'state_dict' in the checkpoint")
    return state


def import_checkpoint(src, dst, config: str | None = None, trust_pickle: bool = False) -> Path:
    """Convert ``src`` (official .pth) to the model file ``dst``; returns ``dst``."""
    state = read_official(src, trust_pickle)
    try:
        cfg = get_config(config) if config else detect_config(state)
    except KeyError as e:
        raise CheckpointImportError(f"{src}: {e.args[0]}") from None
    converted = convert_state_dict(state, cfg, str(src))
    model = build_model(cfg)
    load_state_strict(model, converted, str(src))
    meta = {"source": "official MapTRv2 checkpoint", "source_file": Path(src).name}
    if tuple(cfg.cam_names) == AV2_CAM_NAMES:  # the official AV2 models work in the ego frame
        meta[MODEL_LIDAR_POSE_KEY] = [[float(i == j) for j in range(4)] for i in range(4)]
    return save_model_file(dst, model, cfg, meta=meta)
