"""TensorRT on a CUDA device: the engine is built from the exported ONNX file once and cached
next to it (``<onnx stem>.<precision>.trt<version>.<gpu>.plan``). GPU only and optional:
``tensorrt`` is not in requirements.txt. Untested in this project's CI (no GPU there)."""

from __future__ import annotations

import re
from pathlib import Path

import torch

from .layout import INPUT_NAMES, OUTPUT_NAMES, check_metadata, output_shapes, read_onnx_metadata


def plan_path(onnx_path: Path, precision: str, trt_version: str, device: torch.device) -> Path:
    gpu = re.sub(r"[^A-Za-z0-9]+", "_", torch.cuda.get_device_name(device)).strip("_")
    return onnx_path.with_name(f"{onnx_path.stem}.{precision}.trt{trt_version}.{gpu}.plan")


def build_plan(trt, onnx_path: Path, precision: str, logger) -> bytes:
    """ONNX -> serialized engine (fp32; ``fp16`` / ``bf16`` allow those kernels too)."""
    builder = trt.Builder(logger)
    network = builder.create_network(0)
    parser = trt.OnnxParser(network, logger)
    if not parser.parse(onnx_path.read_bytes()):
        errors = "; ".join(str(parser.get_error(i)) for i in range(parser.num_errors))
        raise RuntimeError(f"{onnx_path}: TensorRT cannot parse it: {errors}")
    config = builder.create_builder_config()
    if precision == "fp16":
        config.set_flag(trt.BuilderFlag.FP16)
    elif precision in ("bf16", "bf16all"):
        config.set_flag(trt.BuilderFlag.BF16)
    plan = builder.build_serialized_network(network, config)
    if plan is None:
        raise RuntimeError(f"{onnx_path}: TensorRT engine build failed")
    return bytes(plan)


class TensorRTEngine:
    """``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))`` float32 CUDA tensors."""

    name = "tensorrt"

    def __init__(self, onnx_path, cfg, model_sha256: str, device, precision: str = "fp32", log=None):
        import tensorrt as trt

        onnx_path = Path(onnx_path)
        check_metadata(read_onnx_metadata(onnx_path), cfg, model_sha256, onnx_path)
        self.device, self.precision = torch.device(device), precision
        logger = trt.Logger(trt.Logger.WARNING)
        plan_file = plan_path(onnx_path, precision, trt.__version__, self.device)
        if not plan_file.is_file():
            if log:
                log(f"building the TensorRT engine {plan_file} (once)")
            tmp = plan_file.with_name(plan_file.name + ".part")
            tmp.write_bytes(build_plan(trt, onnx_path, precision, logger))
            tmp.replace(plan_file)
        self.plan_file = plan_file
        self.engine = trt.Runtime(logger).deserialize_cuda_engine(plan_file.read_bytes())
        if self.engine is None:
            raise RuntimeError(f"{plan_file}: TensorRT cannot load it (delete it to rebuild)")
        self.context = self.engine.create_execution_context()
        self.out_shapes = output_shapes(cfg)

    def __call__(self, batch):
        dev = self.device
        ins = {k: batch[k].to(dev, torch.float32).contiguous() for k in INPUT_NAMES}
        outs = {k: torch.empty(self.out_shapes[k], dtype=torch.float32, device=dev) for k in OUTPUT_NAMES}
        for name, t in (*ins.items(), *outs.items()):
            self.context.set_tensor_address(name, t.data_ptr())
        stream = torch.cuda.current_stream(dev)
        if not self.context.execute_async_v3(stream.cuda_stream):
            raise RuntimeError(f"{self.plan_file}: TensorRT execution failed")
        stream.synchronize()
        return outs["cls"], outs["pts"]
