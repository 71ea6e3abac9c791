"""The eager PyTorch engine (the default backend)."""

from __future__ import annotations

import contextlib

import torch

PRECISIONS = {"fp32": None, "fp16": torch.float16, "bf16": torch.bfloat16, "bf16all": torch.bfloat16}
"""precision -> autocast dtype. ``fp16`` / ``bf16``: backbone and neck in low precision, LSS,
decoder and heads in float32 (the official mixed-precision policy); ``bf16all``: the whole network
under bf16 autocast (the fastest on CPUs with AMX; sampling locations, BEV pooling, geometry and
point refinement still run in float32)."""


class TorchEngine:
    """``prepare_for_inference`` once (BatchNorm folded, channels-last convolutions, matrix weights
    stored in the autocast dtype), then the forward under autocast.
    ``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))`` float32."""

    name = "torch"

    def __init__(self, model, device: torch.device, precision: str):
        from maptr_ros.model import prepare_for_inference

        self.device, self.precision = device, precision
        self.model = prepare_for_inference(
            model.to(device), autocast_dtype=PRECISIONS[precision], head_autocast=precision == "bf16all"
        )

    def _autocast(self):
        dtype = PRECISIONS[self.precision]
        if dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=dtype)

    def __call__(self, batch):
        with torch.inference_mode(), self._autocast():
            out = self.model(**batch)
        return out["cls"][-1].float(), out["pts"][-1].float()
