"""The exported graph's contract: input and output names, shapes, dtypes, and the metadata an
exported file carries (the model file's config and weights hash), checked when it is loaded.

Inputs (batch 1, float32, static shapes of the model config):
``img`` (1, N, 3, Hp, Wp) normalised images, ``intrinsics`` (1, N, 3, 3) K at the nominal camera
size, ``cam2ego`` (1, N, 4, 4), ``lidar2ego`` (1, 4, 4), ``img_aug`` (1, N, 4, 4): what
``maptr_ros.model.preprocess`` produces. Outputs (the last decoder layer, one-to-one queries):
``cls`` (1, V, C) class logits, ``pts`` (1, V, P, code) normalised points in [0, 1].
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from maptr_ros.model.config import ModelConfig

EXPORT_FORMAT = "maptr_ros.export"
EXPORT_VERSION = 3
INPUT_NAMES = ("img", "intrinsics", "cam2ego", "lidar2ego", "img_aug")
CALIBRATION_INPUTS = INPUT_NAMES[1:]
"""The inputs that describe the rig (the same frame after frame), not the images."""
OUTPUT_NAMES = ("cls", "pts")
METADATA_KEYS = ("format", "version", "config", "model_sha256", "inputs", "outputs")
OPTIONAL_KEYS = ("precision", "calibration")
"""Entries only some files carry: ``precision`` (``int8`` for a quantised IR; absent = float
weights) and ``calibration`` (JSON: the calibration set and quantiser settings of an int8 IR,
:mod:`maptr_ros.engines.quantize`)."""


class EngineFileError(ValueError):
    """An exported file that does not fit the model file (or is not one); names the file."""


class EngineUnavailableError(RuntimeError):
    """The backend is not installed or cannot run here (device, precision, CPU features)."""


def input_shapes(cfg: ModelConfig) -> dict[str, tuple[int, ...]]:
    """{input name: shape} of the exported graph for ``cfg`` (batch 1)."""
    n = cfg.num_cams
    wp, hp = cfg.padded_size
    return {
        "img": (1, n, 3, hp, wp),
        "intrinsics": (1, n, 3, 3),
        "cam2ego": (1, n, 4, 4),
        "lidar2ego": (1, 4, 4),
        "img_aug": (1, n, 4, 4),
    }


def output_shapes(cfg: ModelConfig) -> dict[str, tuple[int, ...]]:
    """{output name: shape}: ``cls`` (1, V, C), ``pts`` (1, V, P, code)."""
    v = cfg.num_vec_one2one
    return {"cls": (1, v, cfg.num_classes), "pts": (1, v, cfg.num_pts, cfg.code_size)}


def file_sha256(path) -> str:
    """The sha256 of a file's bytes (a model file's hash, carried by its exports)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def state_sha256(model) -> str:
    """A hash of an in-memory model's weights (``torch.nn.Module``; for models without a file)."""
    h = hashlib.sha256()
    for key, value in model.state_dict().items():
        h.update(key.encode())
        h.update(value.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def export_metadata(cfg: ModelConfig, model_sha256: str) -> dict[str, str]:
    """String metadata (ONNX ``metadata_props`` / OpenVINO ``rt_info``), keys ``maptr.<key>``."""
    layout = [{"name": k, "shape": list(s), "dtype": "float32"} for k, s in input_shapes(cfg).items()]
    outputs = [{"name": k, "shape": list(s), "dtype": "float32"} for k, s in output_shapes(cfg).items()]
    meta = {
        "format": EXPORT_FORMAT,
        "version": str(EXPORT_VERSION),
        "config": json.dumps(cfg.to_dict(), sort_keys=True),
        "model_sha256": model_sha256,
        "inputs": json.dumps(layout),
        "outputs": json.dumps(outputs),
    }
    return {f"maptr.{k}": v for k, v in meta.items()}


def check_metadata(meta: dict[str, str], cfg: ModelConfig, model_sha256: str | None, path) -> None:
    """Refuse an exported file that was not made from this model file: missing metadata, another
    export version, another config (the differing fields are named), another input layout or
    (when ``model_sha256`` is given) other weights. Raises :class:`EngineFileError`."""
    path = Path(path)
    if meta.get("maptr.format") != EXPORT_FORMAT:
        raise EngineFileError(f"{path}: not a maptr-export file (no '{EXPORT_FORMAT}' metadata)")
    if meta.get("maptr.version") != str(EXPORT_VERSION):
        raise EngineFileError(
            f"{path}: export version {meta.get('maptr.version')}, this maptr_ros reads {EXPORT_VERSION}"
        )
    want = export_metadata(cfg, model_sha256 or "")
    try:
        theirs = json.loads(meta.get("maptr.config", ""))
    except json.JSONDecodeError as e:
        raise EngineFileError(f"{path}: unreadable config metadata ({e})") from e
    ours = json.loads(want["maptr.config"])
    diff = sorted(k for k in set(ours) | set(theirs) if ours.get(k) != theirs.get(k))
    if diff:
        shown = ", ".join(f"{k}: file {theirs.get(k)!r} vs model {ours.get(k)!r}" for k in diff[:4])
        raise EngineFileError(
            f"{path}: exported from another model config ({len(diff)} fields differ: {shown}); "
            "export it again with maptr-export"
        )
    for key in ("maptr.inputs", "maptr.outputs"):
        if json.loads(meta.get(key, "null")) != json.loads(want[key]):
            raise EngineFileError(f"{path}: {key[6:]} layout {meta.get(key)} does not fit the model")
    if model_sha256 and meta.get("maptr.model_sha256") != model_sha256:
        raise EngineFileError(
            f"{path}: exported from other weights (model file sha256 {meta.get('maptr.model_sha256', '')[:12]}"
            f", this model file {model_sha256[:12]}); export it again with maptr-export"
        )


def read_onnx_metadata(path) -> dict[str, str]:
    """The ``maptr.*`` metadata_props of an ONNX file."""
    import onnx

    try:
        proto = onnx.load(str(path), load_external_data=False)
    except Exception as e:  # protobuf DecodeError and friends
        raise EngineFileError(f"{path}: not a readable ONNX file ({type(e).__name__}: {e})") from e
    return {p.key: p.value for p in proto.metadata_props if p.key.startswith("maptr.")}


def read_openvino_metadata(ov_model) -> dict[str, str]:
    """The ``maptr`` rt_info section of an OpenVINO model as ``maptr.<key>`` strings."""
    if not ov_model.has_rt_info(["maptr"]):
        return {}
    out = {}
    for key in METADATA_KEYS + OPTIONAL_KEYS:
        if ov_model.has_rt_info(["maptr", key]):
            out[f"maptr.{key}"] = str(ov_model.get_rt_info(["maptr", key]).astype(str))
    return out
