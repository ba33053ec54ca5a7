"""RefineBlock: 7x7 conv, 3x3 residual block(s), 1x1 conv (the paper's feature refiner).

One instance is shared by the BEV and the satellite features (so both live in one
embedding); a second one is the context network on the BEV branch.

Two styles (``ModelConfig.refine_block``):

- ``light``: 7x7 conv + ReLU, ``res_blocks`` residual blocks with GroupNorm (the residual
  branch ends in a norm, torchvision style), 1x1 conv;
- ``raft``: the block of the authors' code (their ``RefineNet``, RAFT's feature encoder at
  stride 1): 7x7 conv + InstanceNorm + ReLU, ``res_blocks`` RAFT residual blocks with
  InstanceNorm (ReLU on the residual branch before the sum), 1x1 conv; the authors use six.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

RefineStyle = Literal["light", "raft"]


class _Residual(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.conv1 = nn.Conv2d(dim, dim, 3, padding=1)
        self.conv2 = nn.Conv2d(dim, dim, 3, padding=1)
        self.norm1 = nn.GroupNorm(8 if dim % 8 == 0 else 1, dim)
        self.norm2 = nn.GroupNorm(8 if dim % 8 == 0 else 1, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        return torch.relu(x + y)


class _RaftResidual(nn.Module):
    """RAFT's ``ResidualBlock`` at stride 1 with instance norm (no affine parameters)."""

    def __init__(self, dim: int):
        super().__init__()
        self.conv1 = nn.Conv2d(dim, dim, 3, padding=1)
        self.conv2 = nn.Conv2d(dim, dim, 3, padding=1)
        self.norm = nn.InstanceNorm2d(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.norm(self.conv1(x)))
        y = torch.relu(self.norm(self.conv2(y)))
        return torch.relu(x + y)


class RefineBlock(nn.Module):
    """``(B, in_dim, H, W) -> (B, out_dim, H, W)``."""

    def __init__(
        self, in_dim: int, out_dim: int, res_blocks: int = 1, style: RefineStyle = "light"
    ):
        super().__init__()
        head = [nn.Conv2d(in_dim, in_dim, 7, padding=3)]
        if style == "raft":
            head.append(nn.InstanceNorm2d(in_dim))
        self.head = nn.Sequential(*head, nn.ReLU(inplace=True))
        block = _RaftResidual if style == "raft" else _Residual
        self.body = nn.Sequential(*[block(in_dim) for _ in range(res_blocks)])
        self.tail = nn.Conv2d(in_dim, out_dim, 1)
        if style == "raft":  # RAFT's initialisation of its encoders
            for m in self.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.tail(self.body(self.head(x)))
