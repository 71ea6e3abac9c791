"""The route names: every backend, every precision, and which precisions each backend runs.

The one home of these names: ``MapPipeline``, the tools, the benchmarks and the node's parameter
validation read them from here. No torch or runtime import (the node's parameters load without
torch).

=============  ===================================================================================
precision      what runs in reduced precision
=============  ===================================================================================
fp32           nothing
fp16           backbone + neck in float16 autocast (CUDA only)
bf16           backbone + neck in bf16 (the official mixed-precision policy: head in float32)
bf16all        the whole network under bf16 (sampling, BEV pooling, geometry, refinement float32)
bf16mixed      as bf16all, and the decoder's point arithmetic float32 too: the reference-point
               projection, the sampling-offset and attention-weight projections and the point
               regression branches (attention, FFN, value / output projections stay bf16)
int8           post-training quantised convolutions and matrix products (OpenVINO + NNCF, on
               synthetic calibration frames); the point / sampling arithmetic stays float
=============  ===================================================================================
"""

from __future__ import annotations

BACKENDS = ("torch", "torch_compile", "onnxruntime", "openvino", "tensorrt")
"""``torch``: eager PyTorch; ``torch_compile``: the same model through ``torch.compile``
(inductor); ``onnxruntime`` / ``openvino``: the exported ONNX graph on the CPU; ``tensorrt``: the
exported graph on a CUDA device."""

PRECISIONS = ("fp32", "fp16", "bf16", "bf16all", "bf16mixed", "int8")
"""Every precision name (see the module docstring); which backend runs which: :data:`ROUTES`."""

ROUTES = {
    "torch": ("fp32", "fp16", "bf16", "bf16all", "bf16mixed"),
    "torch_compile": ("fp32", "fp16", "bf16", "bf16all", "bf16mixed"),
    "onnxruntime": ("fp32",),
    "openvino": ("fp32", "bf16", "bf16all", "int8"),
    "tensorrt": ("fp32", "fp16", "bf16", "bf16all"),
}
"""backend -> the precisions it runs."""


def check_route(backend: str, precision: str) -> None:
    """Raise ValueError (one line) for an unknown backend, an unknown precision or a precision
    the backend does not run."""
    if backend not in ROUTES:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {list(PRECISIONS)}, got {precision!r}")
    if precision not in ROUTES[backend]:
        raise ValueError(unsupported(backend, precision))


def unsupported(backend: str, precision: str) -> str:
    """The one line for a precision that ``backend`` does not run."""
    return f"backend '{backend}' runs {'/'.join(ROUTES[backend])} only (precision '{precision}')"
