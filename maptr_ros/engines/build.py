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
from .names import BACKENDS, PRECISIONS, ROUTES, check_route, unsupported

INSTALL_HINTS = {
    "onnxruntime": "pip install onnxruntime onnx (at the versions pinned in requirements.txt)",
    "openvino": "pip install openvino onnx (at the versions pinned in requirements.txt)",
    "nncf": "pip install nncf (at the version pinned in requirements.txt)",
    "tensorrt": "pip install tensorrt (NVIDIA GPU only, see README 'Inference engines')",
}
"""What to install per backend; the versions have one home, requirements.txt."""


def require_module(backend: str, module: str):
    """Import ``module`` for ``backend`` or raise one clear line naming what to install."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        hint = INSTALL_HINTS.get(module, INSTALL_HINTS[backend])
        raise EngineUnavailableError(f"backend '{backend}' is not installed ({module}: {e}); {hint}") from e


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


def int8_file_for(
    onnx_path: Path, cfg: ModelConfig, sha: str, log: Callable[[str], None] | None = None
) -> Path:
    """The int8 IR of an ONNX file: ``<stem>.int8.xml`` next to it, quantised now (NNCF, the
    default calibration set) when missing or made from other weights / calibration."""
    require_module("openvino", "nncf")
    from .quantize import int8_file_problem, quantize_openvino

    path = onnx_path.with_name(f"{onnx_path.stem}.int8.xml")
    problem = int8_file_problem(path, cfg, sha)
    if problem and log:
        log(f"quantising {onnx_path.name} to int8 ({path}; {problem}): once per model file")
    if problem:
        try:
            quantize_openvino(onnx_path, cfg, path, model_sha256=sha)
        except OSError:  # an unwritable folder: quantise into a temporary one for this run
            path = Path(tempfile.mkdtemp(prefix="maptr_engine_")) / path.name
            quantize_openvino(onnx_path, cfg, path, model_sha256=sha)
    return path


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
    file from another model) or ValueError (unknown backend or precision
    name). A precision the backend does not run (:data:`~maptr_ros.engines.names.ROUTES`):
    :class:`EngineUnavailableError`.

    ``openvino`` ``int8``: ``engine_file`` an int8 IR (made by
    :func:`~maptr_ros.engines.quantize.quantize_openvino`), or else the IR quantised from the ONNX
    file (given or cached) once and cached next to it as ``<onnx stem>.int8.xml``.
    """
    device = torch.device(device)
    if backend in ROUTES and precision in PRECISIONS and precision not in ROUTES[backend]:
        raise EngineUnavailableError(unsupported(backend, precision))
    check_route(backend, precision)
    if backend in ("torch", "torch_compile"):
        if engine_file:
            raise ValueError(f"backend '{backend}' runs the model file itself; engine_file is for the others")
        from .torch_engine import CompiledTorchEngine, TorchEngine

        if backend == "torch_compile":
            return CompiledTorchEngine(model, device, precision, log)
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
            if precision == "int8":
                path = int8_file_for(path, cfg, sha, log)
        return OpenVinoEngine(path, cfg, sha, precision)
    from .tensorrt_engine import TensorRTEngine

    path, sha = onnx_file_for(model, cfg, model_file, engine_file, log)
    return TensorRTEngine(path, cfg, sha, device, precision, log)


__all__ = ["BACKENDS", "EngineFileError", "EngineUnavailableError", "build_engine", "cache_dir"]
