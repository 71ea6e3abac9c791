"""Export of the whole network (normalised images + camera parameters -> last-layer class logits
and points) to ONNX, and from ONNX to an OpenVINO IR. The decode (top-k, metres) stays in Python.

Standard ONNX ops only (opset 17): the grid sampling is ``GridSample``, the BEV sum pooling a
``ScatterND`` with reduction ``add``, the 3x3 inverses of the frustum geometry the closed-form
adjugate (``lss.inverse``), the attention plain MatMul / Softmax. Shapes are static per model
file; the file carries the model config, the input layout and the model file's sha256 as metadata
(:mod:`maptr_ros.engines.layout`), so an engine refuses a file exported from another model.

    graph = export_onnx(model, cfg, "model.onnx", model_sha256=file_sha256("model.pt"))
    export_openvino("model.onnx", "model.xml")
"""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import torch
from torch import nn

from maptr_ros.model.config import ModelConfig
from maptr_ros.model.fuse import prepare_for_inference

from .layout import INPUT_NAMES, OUTPUT_NAMES, export_metadata, input_shapes, read_onnx_metadata, state_sha256

OPSET = 17


class ExportGraph(nn.Module):
    """forward(img (1,N,3,Hp,Wp), intrinsics (1,N,3,3), cam2ego (1,N,4,4), lidar2ego (1,4,4),
    img_aug (1,N,4,4)) -> (cls (1,V,C) logits, pts (1,V,P,code) normalised) of the last layer."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, img, intrinsics, cam2ego, lidar2ego, img_aug):
        out = self.model(img, intrinsics, cam2ego, lidar2ego, img_aug)
        return out["cls"][-1], out["pts"][-1].float()


def example_inputs(cfg: ModelConfig) -> tuple[torch.Tensor, ...]:
    """Trace inputs of the static shapes (values only need to be finite: a plausible K, identity
    extrinsics, the config's image scale)."""
    shapes = input_shapes(cfg)
    n = cfg.num_cams
    wi, hi = cfg.input_size
    s = cfg.img_scale
    k = torch.tensor([[1000.0, 0.0, wi / s / 2], [0.0, 1000.0, hi / s / 2], [0.0, 0.0, 1.0]])
    return (
        torch.zeros(shapes["img"]),
        k.expand(1, n, 3, 3).clone(),
        torch.eye(4).expand(1, n, 4, 4).clone(),
        torch.eye(4)[None].clone(),
        torch.diag(torch.tensor([s, s, 1.0, 1.0])).expand(1, n, 4, 4).clone(),
    )


def export_graph(model: nn.Module) -> ExportGraph:
    """A float32 copy of ``model`` as it is exported: eval, BatchNorm folded, NCHW (ONNX's layout),
    head in float32; ``model`` itself is left as it is."""
    m = prepare_for_inference(copy.deepcopy(model).float(), channels_last=False, head_autocast=False)
    return ExportGraph(m).eval()


def export_onnx(model: nn.Module, cfg: ModelConfig, path, model_sha256: str | None = None) -> Path:
    """Write the ONNX graph of ``model`` (see :class:`ExportGraph`) with the export metadata;
    ``model_sha256``: the model file's (None: a hash of the in-memory weights, what
    ``build_engine`` checks for a model without a file)."""
    import onnx

    if model_sha256 is None:
        model_sha256 = state_sha256(model)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    graph = export_graph(model)
    tmp = path.with_name(path.name + ".part")
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings on the static-shape Python branches
        torch.onnx.export(
            graph,
            example_inputs(cfg),
            str(tmp),
            opset_version=OPSET,
            dynamo=False,
            input_names=list(INPUT_NAMES),
            output_names=list(OUTPUT_NAMES),
            do_constant_folding=True,
        )
    proto = onnx.load(str(tmp))
    for key, value in export_metadata(cfg, model_sha256).items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    proto.producer_name = "maptr_ros"
    onnx.save(proto, str(tmp))
    tmp.replace(path)
    return path


def export_openvino(onnx_path, xml_path) -> Path:
    """ONNX file from :func:`export_onnx` -> OpenVINO IR (``.xml`` + ``.bin``, float32 weights),
    the export metadata copied into the IR's ``rt_info`` (section ``maptr``)."""
    import openvino as ov

    xml_path = Path(xml_path)
    xml_path.parent.mkdir(parents=True, exist_ok=True)
    meta = read_onnx_metadata(onnx_path)
    ov_model = ov.convert_model(str(onnx_path))
    for key, value in meta.items():
        ov_model.set_rt_info(value, ["maptr", key.removeprefix("maptr.")])
    ov.save_model(ov_model, str(xml_path), compress_to_fp16=False)
    return xml_path
