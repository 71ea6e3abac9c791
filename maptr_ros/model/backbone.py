"""ResNet image backbone with torchvision parameter names (so torchvision / official weights load).

Only the last stage's feature is returned (MapTRv2 uses C5, ``out_indices=(3,)``); with
``num_stages=3`` layer4 is not built and the output has stride 16.
"""

from __future__ import annotations

import torch
from torch import nn


def _bn(c):
    return nn.BatchNorm2d(c)


class BasicBlock(nn.Module):
    """ResNet-18/34 block (torchvision layout: conv1, bn1, conv2, bn2, downsample.{0,1})."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = _bn(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = _bn(planes)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _downsample(inplanes, planes, stride)

    def forward(self, x):
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class Bottleneck(nn.Module):
    """ResNet-50 block, stride on the 3x3 conv (torchvision / mmdet ``style='pytorch'``)."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int = 1):
        super().__init__()
        out = planes * self.expansion
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = _bn(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)
        self.bn2 = _bn(planes)
        self.conv3 = nn.Conv2d(planes, out, 1, bias=False)
        self.bn3 = _bn(out)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = _downsample(inplanes, out, stride)

    def forward(self, x):
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + identity)


def _downsample(inplanes, out, stride):
    if stride == 1 and inplanes == out:
        return None
    return nn.Sequential(nn.Conv2d(inplanes, out, 1, stride, bias=False), _bn(out))


_LAYOUT = {18: (BasicBlock, (2, 2, 2, 2)), 34: (BasicBlock, (3, 4, 6, 3)), 50: (Bottleneck, (3, 4, 6, 3))}


class ResNet(nn.Module):
    """ResNet trunk: (B, 3, H, W) -> (B, out_channels, H / stride, W / stride).

    ``frozen_stages``: -1 none, 0 the stem, k the stem and layer1..k (no gradients, BN eval).
    ``norm_eval``: every BatchNorm stays in eval mode during training (running stats frozen).
    """

    def __init__(
        self,
        depth: int = 50,
        width: int = 64,
        num_stages: int = 4,
        frozen_stages: int = -1,
        norm_eval: bool = False,
    ):
        super().__init__()
        block, counts = _LAYOUT[depth]
        self.frozen_stages = frozen_stages
        self.norm_eval = norm_eval
        self.conv1 = nn.Conv2d(3, width, 7, 2, 3, bias=False)
        self.bn1 = _bn(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        inplanes = width
        self.num_stages = num_stages
        for i in range(num_stages):
            planes = width * 2**i
            blocks = []
            for j in range(counts[i]):
                stride = 2 if (j == 0 and i > 0) else 1
                blocks.append(block(inplanes, planes, stride))
                inplanes = planes * block.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*blocks))
        self.out_channels = inplanes
        self.stride = 4 * 2 ** (num_stages - 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        self._freeze()

    def _frozen_modules(self):
        if self.frozen_stages >= 0:
            yield from (self.conv1, self.bn1)
        for i in range(1, self.frozen_stages + 1):
            yield getattr(self, f"layer{i}")

    def _freeze(self):
        for m in self._frozen_modules():
            for p in m.parameters():
                p.requires_grad_(False)

    def train(self, mode: bool = True):
        super().train(mode)
        if mode:
            for m in self._frozen_modules():
                m.eval()
            if self.norm_eval:
                for m in self.modules():
                    if isinstance(m, nn.BatchNorm2d):
                        m.eval()
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        for i in range(self.num_stages):
            x = getattr(self, f"layer{i + 1}")(x)
        return x


def build_backbone(cfg) -> ResNet:
    return ResNet(
        cfg.backbone_depth,
        cfg.backbone_width,
        num_stages=4 if cfg.feat_down_sample == 32 else 3,
        frozen_stages=cfg.frozen_stages,
        norm_eval=cfg.norm_eval,
    )
