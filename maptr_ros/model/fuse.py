"""Inference-time preparation: BatchNorm folding, channels-last convolutions and, for autocast
inference, matrix weights stored in the autocast dtype (same outputs).

Channels-last (NHWC, the model's default layout) matters most for bf16 on CPUs with AMX, where
oneDNN's bf16 convolutions run about twice as fast in NHWC. Under autocast every convolution and
linear layer casts its float32 weight to bf16 on every call: for ``r18_realtime`` that is 26 M
parameters, about 11 ms per frame on 2 cores, spent before any arithmetic. Storing those weights
in bf16 once gives autocast nothing to cast and the same numbers.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval


def fold_batchnorm(model: nn.Module) -> nn.Module:
    """Fold every BatchNorm2d that directly follows a Conv2d in its parent (the registration order
    of every block in this package: conv1/bn1, atrous_conv/bn, Sequential conv/BN) into that conv,
    replacing the BN by Identity. In place; the model must be in eval mode. Returns ``model``."""
    if model.training:
        raise ValueError("fold_batchnorm: call model.eval() first (running statistics are folded)")
    for parent in list(model.modules()):
        names = list(parent._modules)
        for prev, name in zip(names, names[1:]):
            conv, bn = parent._modules[prev], parent._modules[name]
            if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                parent._modules[prev] = fuse_conv_bn_eval(conv, bn)
                parent._modules[name] = nn.Identity()
    return model


def cast_matrix_weights(module: nn.Module, dtype: torch.dtype) -> nn.Module:
    """Store the weights and biases of every Conv2d, Linear and MultiheadAttention input
    projection under ``module`` in ``dtype`` (what autocast would cast them to on each call);
    norms, embeddings and buffers stay float32. In place; returns ``module``."""
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, (nn.Conv2d, nn.Linear)):
                names = ("weight", "bias")
            elif isinstance(m, nn.MultiheadAttention):
                names = ("in_proj_weight", "in_proj_bias")
            else:
                continue
            for name in names:
                p = getattr(m, name, None)
                if p is not None:
                    p.data = p.data.to(dtype)
    return module


def prepare_for_inference(
    model: nn.Module,
    channels_last: bool = True,
    autocast_dtype: torch.dtype | None = None,
    head_autocast: bool | None = None,
) -> nn.Module:
    """Eval mode, BatchNorm folded, convolutions in channels-last layout. In place; returns ``model``.

    ``autocast_dtype`` (e.g. ``torch.bfloat16``): the model will run under autocast of that dtype;
    the matrix weights of the parts autocast reaches are stored in it (see
    :func:`cast_matrix_weights`): the backbone and neck, and with ``head_autocast`` (default: the
    model's current ``head_autocast``) the LSS, decoder and heads too. Such a model must then run
    under that autocast (with autocast off, float32 inputs would meet bf16 weights).

    Only for inference: the folded model has no BatchNorm parameters, so its ``state_dict`` no
    longer fits a model file (keep the original model for saving or training).
    """
    model.eval()
    fold_batchnorm(model)
    model = model.set_channels_last(channels_last)
    if head_autocast is not None:
        model.head_autocast = head_autocast
    if autocast_dtype is not None:
        low = (model,) if model.head_autocast else (model.img_backbone, model.img_neck)
        for part in low:
            cast_matrix_weights(part, autocast_dtype)
    return model
