"""build_engine: the backend name -> an engine object (see the package docstring)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from maptr_ros.model.config import ModelConfig

from .layout import EngineFileError, EngineUnavailableError, file_sha256, state_sha256

BACKENDS = ("torch", "onnxruntime", "openvino", "tensorrt")
INSTALL_HINTS = {
    "onnxruntime": "pip install onnxruntime onnx (at the versions pinned in requirements.txt)",
    "openvino": "pip install openvino onnx (at the versions pinned in requirements.txt)",
    "tensorrt": "pip install tensorrt (NVIDIA GPU only, see README 'Inference engines')",
}
"""What to install per backend; the versions have one home, requirements.txt."""


def require_module(backend: str, module: str):
    """Import ``module`` for ``backend`` or raise one clear line naming what to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise EngineUnavailableError(
            f"backend '{backend}' is not installed ({module}: {e}); {INSTALL_HINTS[backend]}"
        ) from e


def cache_dir() -> Path:
    """Where exported files are cached: ``$MAPTR_ENGINE_CACHE``, else
    ``${XDG_CACHE_HOME:-~/.cache}/maptr_ros/engines``."""
    env = os.environ.get("MAPTR_ENGINE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "maptr_ros" / "engines"


def onnx_file_for(
    model, cfg: ModelConfig, model_file, engine_file, log: Callable[[str], None] | None = None
) -> tuple[Path, str]:
    """-> (ONNX file, model sha256). ``engine_file`` given: that file (it must exist). Otherwise
    the cached export of this model file (by content hash), exported now when missing."""
    sha = file_sha256(model_file) if model_file else state_sha256(model)
    if engine_file:
        path = Path(engine_file)
        if not path.is_file():
            raise FileNotFoundError(f"engine file not found: {path}")
        return path, sha
    stem = Path(model_file).stem if model_file else cfg.name
    path = cache_dir() / f"{stem}-{sha[:16]}.onnx"
    stale = path.is_file() and _stale_export(path, cfg, sha)
    if stale and log:
        log(f"re-exporting {stem} to {path}: the cached export is stale ({stale})")
    if not path.is_file() or stale:
        from .export import export_onnx

        if log and not stale:
            log(f"exporting {stem} to {path} (once per model file)")
        try:
            export_onnx(model, cfg, path, model_sha256=sha)
        except OSError:  # an unwritable cache: export into a temporary folder for this run
            path = Path(tempfile.mkdtemp(prefix="maptr_engine_")) / path.name
            export_onnx(model, cfg, path, model_sha256=sha)
    return path, sha


def _stale_export(path: Path, cfg: ModelConfig, sha: str) -> str:
    """Why a cached export no longer fits this model (another export version or config layout,
    e.g. after an upgrade of maptr_ros, or an unreadable file); "" when it fits."""
    from .layout import check_metadata, read_onnx_metadata

    try:
        check_metadata(read_onnx_metadata(path), cfg, sha, path)
    except EngineFileError as e:
        return str(e).removeprefix(f"{path}: ")
    return ""


def build_engine(
    backend: str,
    model,
    cfg: ModelConfig,
    device: str | torch.device = "cpu",
    precision: str = "fp32",
    model_file=None,
    engine_file=None,
    log: Callable[[str], None] | None = None,
):
    """An engine for ``backend`` running ``model`` (a loaded MapTRv2 of ``cfg``).

    ``model_file``: the file ``model`` came from (its hash keys the export cache and is checked
    against an exported file's metadata); ``engine_file``: an exported ``.onnx`` (onnxruntime,
    openvino, tensorrt) or ``.xml`` (openvino) to use instead of the cached export; it must have
    been exported from this model file. Raises :class:`EngineUnavailableError` (backend not
    installed or not usable here), :class:`~maptr_ros.engines.layout.EngineFileError` (an engine
    file from another model) or ValueError (unknown backend or precision).
    """
    device = torch.device(device)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if backend == "torch":
        if engine_file:
            raise ValueError("backend 'torch' runs the model file itself; engine_file is for the others")
        from .torch_engine import TorchEngine

        return TorchEngine(model, device, precision)
    if backend in ("onnxruntime", "openvino") and device.type != "cpu":
        raise EngineUnavailableError(f"backend '{backend}' runs on the CPU only (device '{device}')")
    if backend == "tensorrt" and device.type != "cuda":
        raise EngineUnavailableError(f"backend 'tensorrt' needs a CUDA device (device '{device}')")
    require_module(
        backend, {"onnxruntime": "onnxruntime", "openvino": "openvino", "tensorrt": "tensorrt"}[backend]
    )
    require_module(backend, "onnx")
    if backend == "onnxruntime":
        from .onnxruntime_engine import OnnxRuntimeEngine

        path, sha = onnx_file_for(model, cfg, model_file, engine_file, log)
        return OnnxRuntimeEngine(path, cfg, sha, precision)
    if backend == "openvino":
        from .openvino_engine import OpenVinoEngine

        if engine_file and Path(engine_file).suffix == ".xml":
            path, sha = Path(engine_file), (file_sha256(model_file) if model_file else state_sha256(model))
            if not path.is_file():
                raise FileNotFoundError(f"engine file not found: {path}")
        else:
            path, sha = onnx_file_for(model, cfg, model_file, engine_file, log)
        return OpenVinoEngine(path, cfg, sha, precision)
    from .tensorrt_engine import TensorRTEngine

    path, sha = onnx_file_for(model, cfg, model_file, engine_file, log)
    return TensorRTEngine(path, cfg, sha, device, precision, log)


__all__ = ["BACKENDS", "EngineFileError", "EngineUnavailableError", "build_engine", "cache_dir"]
