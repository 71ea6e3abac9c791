"""Post-training int8 quantisation of an exported graph for OpenVINO (NNCF), calibrated on
synthetic frames, and the int8 IR's metadata.

What is quantised: the convolutions and the matrix products of the backbone, the neck, the depth
net's first convolution, residual blocks and ASPP output projection, the BEV convolutions, the
decoder's attention, FFN, value and output projections and the class branches. What stays float
(:data:`IGNORED_PATTERNS`): every layer whose output is a position (the reference-point
projection, the deformable attentions' sampling offsets and attention weights, the last layer of
each point regression branch; its hidden layers are quantised, which cost the shipped ``tiny``
weights 0.04 mAP on the val split and makes ``r18_realtime`` about 4 % faster), and the rest of
the LSS view transform before the BEV convolutions: the frustum geometry, the depth net's camera
gating (MLPs, SE), its ASPP branches, its last convolution (the depth logits) and its context
convolution. The depth distribution places every image feature in the BEV: the whole depth net
quantised cost the shipped ``tiny`` weights 1.5 mAP on the val split; its first convolution,
residual blocks and ASPP projection alone 0.13 mAP, for 1.5-2.3 ms of the ``r18_realtime`` image
part. The sampling itself (GridSample), the BEV pooling and the refinement are not matrix
products and run in float32 anyway.

The calibration set (:class:`Calibration`): a fixed set of frames of the synthetic world's
``train`` split (never the ``val`` frames the accuracy is measured on), preprocessed as the
pipeline preprocesses them. The IR carries the export metadata of its ONNX file (config, layout,
model file sha256) plus ``maptr.precision = int8`` and ``maptr.calibration`` (the calibration
set and the NNCF settings, JSON), so an int8 engine file is bound to its weights and says how it
was made.

    xml = quantize_openvino("tiny.onnx", cfg, "tiny.int8.xml")
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .layout import INPUT_NAMES, EngineFileError, check_metadata, read_onnx_metadata, read_openvino_metadata

IGNORED_PATTERNS = (
    r".*/reference_points/.*",
    r".*/sampling_offsets/.*",
    r".*/attention_weights/.*",
    r".*/reg_branches\.\d+/reg_branches\.\d+\.4/.*",
    # the LSS view transform, but for the BEV convolutions and the depth net's first convolution,
    # residual blocks (conv1 / conv2) and ASPP output projection (the ASPP's conv1)
    r"/model/lss/(?!downsample/|depth_net/reduce_conv/|depth_net/depth_conv/depth_conv\.\d+/conv[12]/).*",
)
"""ONNX node names (regular expressions, full match) that NNCF leaves in float: see the module doc."""


@dataclass(frozen=True)
class Calibration:
    """The calibration set: ``scenes`` x ``frames_per_scene`` frames of the synthetic world's
    ``split`` (seed ``seed``, rendered at ``image_scale``), and the NNCF settings."""

    split: str = "train"
    scenes: int = 8
    frames_per_scene: int = 2
    seed: int = 0
    image_scale: float = 0.5
    preset: str = "mixed"  # nncf.QuantizationPreset: symmetric weights, asymmetric activations
    model_type: str = "transformer"  # nncf.ModelType: the attention's matrix products quantised too

    @property
    def frames(self) -> int:
        return self.scenes * self.frames_per_scene

    def record(self) -> dict:
        """What ``maptr.calibration`` holds: these fields, the dataset, the ignored patterns and
        the NNCF version."""
        import nncf

        return {
            "dataset": "maptr_ros.data.synthetic",
            **asdict(self),
            "frames": self.frames,
            "ignored": list(IGNORED_PATTERNS),
            "nncf": nncf.__version__,
        }


def calibration_inputs(cfg, calib: Calibration) -> list[dict[str, np.ndarray]]:
    """The calibration frames as graph inputs: [{input name: float32 array}] (``calib.frames``)."""
    from maptr_ros.data.synthetic import SyntheticDataset
    from maptr_ros.model import preprocess

    data = SyntheticDataset(
        calib.split,
        num_scenes=calib.scenes,
        frames_per_scene=calib.frames_per_scene,
        seed=calib.seed,
        image_scale=calib.image_scale,
        with_depth=False,
    )
    out = []
    for i in range(len(data)):
        s = data[i]
        images = s["images"][: cfg.num_cams]
        if len(images) != cfg.num_cams:
            raise ValueError(f"the synthetic rig has {len(images)} cameras, the model {cfg.num_cams}")
        calib_i = {k: s[k] for k in ("intrinsics", "cam2ego", "lidar2ego")}
        batch = preprocess([images], [calib_i], cfg)
        out.append({k: np.ascontiguousarray(batch[k].numpy(), np.float32) for k in INPUT_NAMES})
    return out


def quantize_openvino(onnx_path, cfg, xml_path, calib: Calibration | None = None, model_sha256=None) -> Path:
    """ONNX file from ``export_onnx`` -> int8 OpenVINO IR at ``xml_path`` (``.xml`` + ``.bin``),
    quantised with NNCF on ``calib`` (default :class:`Calibration`); the ONNX file's metadata
    (checked against ``cfg`` and ``model_sha256`` first) plus the int8 entries in its ``rt_info``.
    """
    import logging

    import nncf
    import openvino as ov

    nncf.set_log_level(logging.WARNING)  # its INFO lines name every layer it leaves out
    calib = calib or Calibration()
    onnx_path, xml_path = Path(onnx_path), Path(xml_path)
    meta = read_onnx_metadata(onnx_path)
    check_metadata(meta, cfg, model_sha256, onnx_path)
    ov_model = ov.Core().read_model(str(onnx_path))
    dataset = nncf.Dataset(calibration_inputs(cfg, calib))
    quantized = nncf.quantize(
        ov_model,
        dataset,
        preset=nncf.QuantizationPreset(calib.preset),
        model_type=nncf.ModelType(calib.model_type),
        subset_size=calib.frames,
        ignored_scope=nncf.IgnoredScope(patterns=list(IGNORED_PATTERNS), validate=False),
    )
    entries = {
        **meta,
        "maptr.precision": "int8",
        "maptr.calibration": json.dumps(calib.record(), sort_keys=True),
    }
    for key, value in entries.items():
        quantized.set_rt_info(value, ["maptr", key.removeprefix("maptr.")])
    xml_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = xml_path.with_name(xml_path.stem + ".part.xml")
    ov.save_model(quantized, str(tmp), compress_to_fp16=False)
    tmp.with_suffix(".bin").replace(xml_path.with_suffix(".bin"))
    tmp.replace(xml_path)
    return xml_path


def int8_file_problem(xml_path, cfg, model_sha256, calib: Calibration | None = None) -> str:
    """Why an int8 IR does not fit this model file and calibration ("" when it fits): missing,
    unreadable, another export or weights (:func:`check_metadata`), not int8, or quantised on
    another calibration set / NNCF version."""
    import openvino as ov

    xml_path = Path(xml_path)
    if not xml_path.is_file():
        return "missing"
    try:
        meta = read_openvino_metadata(ov.Core().read_model(str(xml_path)))
        check_metadata(meta, cfg, model_sha256, xml_path)
    except (RuntimeError, EngineFileError) as e:
        return str(e).removeprefix(f"{xml_path}: ")
    if meta.get("maptr.precision") != "int8":
        return "not an int8 file"
    want = json.dumps((calib or Calibration()).record(), sort_keys=True)
    if meta.get("maptr.calibration") != want:
        return "quantised on another calibration set or NNCF version"
    return ""
