"""ONNX Runtime on the CPU (float32) from an exported ONNX file."""

from __future__ import annotations

import numpy as np
import torch

from .layout import INPUT_NAMES, EngineUnavailableError, check_metadata, read_onnx_metadata


class OnnxRuntimeEngine:
    """``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))`` float32 CPU tensors.
    Threads: torch's current thread count (the node's ``torch_threads``)."""

    name = "onnxruntime"

    def __init__(self, path, cfg, model_sha256: str, precision: str = "fp32"):
        import onnxruntime as ort

        if precision != "fp32":
            raise EngineUnavailableError(
                f"backend 'onnxruntime' runs fp32 only (precision '{precision}'; "
                "bf16 on the CPU: backend openvino or torch)"
            )
        check_metadata(read_onnx_metadata(path), cfg, model_sha256, path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = torch.get_num_threads()
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        self.path, self.precision = path, precision
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])

    def __call__(self, batch):
        feed = {k: np.ascontiguousarray(batch[k].detach().cpu().numpy(), np.float32) for k in INPUT_NAMES}
        cls, pts = self.session.run(None, feed)
        return torch.from_numpy(cls), torch.from_numpy(pts)
