"""Single-level FPN neck (the official ``FPN(in=[C5], out=256, num_outs=1)``): no norm, no act."""

from __future__ import annotations

import torch
from torch import nn


class ConvUnit(nn.Module):
    """A conv with bias, wrapped like mmcv's ConvModule so the parameter names are ``conv.*``."""

    def __init__(self, cin: int, cout: int, k: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, padding=k // 2, bias=True)
        nn.init.xavier_uniform_(self.conv.weight)
        nn.init.zeros_(self.conv.bias)

    def forward(self, x):
        return self.conv(x)


class FPN1(nn.Module):
    """(B, in_channels, h, w) -> (B, out_channels, h, w): lateral 1x1 then 3x3."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.lateral_convs = nn.ModuleList([ConvUnit(in_channels, out_channels, 1)])
        self.fpn_convs = nn.ModuleList([ConvUnit(out_channels, out_channels, 3)])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fpn_convs[0](self.lateral_convs[0](x))
