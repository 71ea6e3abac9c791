"""The PyTorch engines: eager (backend ``torch``, the default) and ``torch.compile`` (backend
``torch_compile``), every precision of :data:`PRECISIONS`."""

from __future__ import annotations

import contextlib
import copy
import logging
from collections.abc import Callable

import torch
from torch import nn

PRECISIONS = {
    "fp32": None,
    "fp16": torch.float16,
    "bf16": torch.bfloat16,
    "bf16all": torch.bfloat16,
    "bf16mixed": torch.bfloat16,
}
"""precision -> autocast dtype. ``fp16`` / ``bf16``: backbone and neck in low precision, LSS,
decoder and heads in float32 (the official mixed-precision policy); ``bf16all``: the whole network
under bf16 autocast (the fastest on CPUs with AMX; sampling locations, BEV pooling, geometry and
point refinement still run in float32); ``bf16mixed``: as ``bf16all`` with the decoder's point
arithmetic in float32 as well (:func:`float32_parts`)."""

HEAD_AUTOCAST = ("bf16all", "bf16mixed")
"""The precisions whose autocast reaches the LSS, the decoder and the heads."""


def float32_parts(model: nn.Module) -> list[str]:
    """The module names (``named_modules``) that ``bf16mixed`` keeps in float32: the linear layers
    whose outputs are positions, in a MapTRv2: the reference-point projection, every deformable
    attention's sampling offsets and attention weights (BEV and PV), the point regression
    branches. The attention, FFN, value / output projections and the class branches stay bf16."""
    names = ["reference_points"] if hasattr(model, "reference_points") else []
    names += [f"reg_branches.{i}" for i in range(len(getattr(model, "reg_branches", ())))]
    for name, m in model.named_modules():
        if hasattr(m, "sampling_offsets") and hasattr(m, "attention_weights"):
            names += [f"{name}.sampling_offsets", f"{name}.attention_weights"]
    return names


class Float32(nn.Module):
    """``inner`` run in float32 with autocast off: forward(x (..., C)) -> inner(x.float())."""

    def __init__(self, inner: nn.Module):
        super().__init__()
        self.inner = inner

    def forward(self, x):
        with torch.autocast(x.device.type, enabled=False):
            return self.inner(x.float())


def _set_module(model: nn.Module, name: str, module: nn.Module) -> None:
    parent, _, leaf = name.rpartition(".")
    owner = model.get_submodule(parent) if parent else model
    if isinstance(owner, nn.ModuleList):
        owner[int(leaf)] = module
    else:
        setattr(owner, leaf, module)


def keep_float32(model: nn.Module, names: list[str], originals: dict[str, nn.Module]) -> nn.Module:
    """Replace each module ``names[i]`` of ``model`` by :class:`Float32` of its float32 original
    (``originals[name]``, taken before the weights were cast). In place; returns ``model``."""
    for name in names:
        _set_module(model, name, Float32(originals[name].float()))
    return model


def prepare_model(model: nn.Module, device: torch.device, precision: str) -> nn.Module:
    """The model as the torch engines run it at ``precision``: ``prepare_for_inference`` (BatchNorm
    folded, channels-last convolutions, matrix weights stored in the autocast dtype) and, for
    ``bf16mixed``, the float32 parts of :func:`float32_parts` back in float32."""
    from maptr_ros.model import prepare_for_inference

    if precision not in PRECISIONS:
        raise ValueError(f"backend 'torch' runs precision {'/'.join(PRECISIONS)}, not '{precision}'")
    model = model.to(device)
    keep = float32_parts(model) if precision == "bf16mixed" else []
    originals = {n: copy.deepcopy(model.get_submodule(n)) for n in keep}
    model = prepare_for_inference(
        model, autocast_dtype=PRECISIONS[precision], head_autocast=precision in HEAD_AUTOCAST
    )
    return keep_float32(model, keep, originals)


class TorchEngine:
    """``prepare_model`` once, then the forward under autocast.
    ``engine(batch) -> (cls (1,V,C), pts (1,V,P,code))`` float32."""

    name = "torch"

    def __init__(self, model, device: torch.device, precision: str):
        self.device, self.precision = torch.device(device), precision
        self.model = prepare_model(model, self.device, precision)
        self.forward = self.run

    def run(self, batch):
        """The model's last-layer (cls, pts) under this precision's autocast (no inference mode:
        the caller's)."""
        dtype = PRECISIONS[self.precision]
        ctx = contextlib.nullcontext() if dtype is None else torch.autocast(self.device.type, dtype=dtype)
        with ctx:
            out = self.model(**batch)
        return out["cls"][-1].float(), out["pts"][-1].float()

    def __call__(self, batch):
        with torch.inference_mode():
            return self.forward(batch)


class CompiledTorchEngine(TorchEngine):
    """:class:`TorchEngine` through ``torch.compile`` (inductor, static shapes; on the CPU with
    weight freezing: constants folded, convolution / matmul weights pre-packed for oneDNN).
    Compiled on the first call; where compilation fails (no C++ compiler, an unsupported op) that
    call and every later one run eager, and ``log`` (default: this module's logger, warning) gets
    one line saying why (``self.compiled`` is then False)."""

    name = "torch_compile"

    def __init__(self, model, device, precision: str, log: Callable[[str], None] | None = None):
        super().__init__(model, device, precision)
        self.log = log or logging.getLogger(__name__).warning
        self.compiled = None  # None: not tried yet
        # the autocast inside the compiled function: traced with the model
        self.forward = torch.compile(self.run, backend="inductor", dynamic=False)

    def _compiled_call(self, batch):
        """One call of the compiled forward; every (re)compilation it triggers freezes weights."""
        import torch._inductor.config as inductor

        with inductor.patch(freezing=self.device.type == "cpu"):
            return super().__call__(batch)

    def __call__(self, batch):
        if self.compiled is None:
            try:
                out = self._compiled_call(batch)
            except Exception as e:  # inductor / dynamo errors have many types
                with torch.inference_mode():
                    out = self.run(batch)  # a bad batch raises here, and compilation is tried again
                first = next((ln for ln in str(e).splitlines() if ln.strip()), type(e).__name__)
                self.log(
                    f"backend 'torch_compile': compilation failed ({type(e).__name__}: {first.strip()[:200]}); "
                    "running eager PyTorch"
                )
                self.forward, self.compiled = self.run, False
                return out
            self.compiled = True
            return out
        return self._compiled_call(batch) if self.compiled else super().__call__(batch)
