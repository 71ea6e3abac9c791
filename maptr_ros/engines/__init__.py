"""Inference engines: the network from the model batch to the last layer's (cls, pts), on one of
several runtimes. :class:`~maptr_ros.pipeline.MapPipeline` (and so the node and the tools) picks
one with ``backend`` and ``precision`` (the names and which backend runs which precision:
:mod:`maptr_ros.engines.names`); preprocessing and the decode stay the same Python code for all.

=============  =============================================================================
backend        what runs the network
=============  =============================================================================
torch          eager PyTorch (default; every precision but int8, CPU or CUDA)
torch_compile  the same model through ``torch.compile`` (inductor: fused kernels); eager
               PyTorch with a one-line message where compilation fails
onnxruntime    ONNX Runtime on the CPU (fp32), from the exported ONNX file
openvino       OpenVINO on the CPU, from the ONNX file or an IR; ``bf16`` / ``bf16all`` =
               OpenVINO's bf16 inference precision hint (CPUs with AMX / AVX512-BF16);
               ``int8`` = the NNCF-quantised IR (:mod:`maptr_ros.engines.quantize`)
tensorrt       TensorRT on a CUDA device; the engine is built from the ONNX file once and
               cached next to it (GPU only, optional, not in requirements.txt)
=============  =============================================================================

Each engine is called as ``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))``, float32 torch
tensors on the pipeline's device, ``batch`` the dict of ``maptr_ros.model.preprocess``.
Importing this package loads no torch (``build_engine`` is imported on first use).
"""

from __future__ import annotations

from .layout import EngineFileError, EngineUnavailableError
from .names import BACKENDS, PRECISIONS, ROUTES, check_route

__all__ = [
    "BACKENDS",
    "PRECISIONS",
    "ROUTES",
    "EngineFileError",
    "EngineUnavailableError",
    "build_engine",
    "check_route",
]


def __getattr__(name: str):
    if name == "build_engine":
        from .build import build_engine

        return build_engine
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
