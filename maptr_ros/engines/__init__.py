"""Inference engines: the network from the model batch to the last layer's (cls, pts), on one of
several runtimes. :class:`~maptr_ros.pipeline.MapPipeline` (and so the node and the tools) picks
one with ``backend``; preprocessing and the decode stay the same Python code for all of them.

=============  =============================================================================
backend        what runs the network
=============  =============================================================================
torch          eager PyTorch (default; every precision, CPU or CUDA)
onnxruntime    ONNX Runtime on the CPU (fp32), from the exported ONNX file
openvino       OpenVINO on the CPU, from the ONNX file or an IR; ``bf16`` / ``bf16all`` =
               OpenVINO's bf16 inference precision hint (CPUs with AMX / AVX512-BF16)
tensorrt       TensorRT on a CUDA device; the engine is built from the ONNX file once and
               cached next to it (GPU only, optional, not in requirements.txt)
=============  =============================================================================

Each engine is called as ``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))``, float32 torch
tensors on the pipeline's device, ``batch`` the dict of ``maptr_ros.model.preprocess``.
"""

from __future__ import annotations

from .build import BACKENDS, build_engine
from .layout import EngineFileError, EngineUnavailableError

__all__ = ["BACKENDS", "EngineFileError", "EngineUnavailableError", "build_engine"]
