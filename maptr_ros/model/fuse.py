"""Inference-time preparation: BatchNorm folding and channels-last convolutions (same outputs).

Channels-last (NHWC, the model's default layout) matters most for bf16 on CPUs with AMX, where
oneDNN's bf16 convolutions run about twice as fast in NHWC.
"""
from __future__ import annotations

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


def prepare_for_inference(model: nn.Module, channels_last: bool = True) -> nn.Module:
    """Eval mode, BatchNorm folded, convolutions in channels-last layout. In place; returns ``model``.

    Only for inference: the folded model has no BatchNorm parameters, so its ``state_dict`` no
    longer fits a model file (keep the original model for saving or training).
    """
    model.eval()
    fold_batchnorm(model)
    return model.set_channels_last(channels_last)
