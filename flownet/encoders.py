"""Image encoders: torchvision ResNet18 cut after layer2 plus a stride-1 stage (1/8 resolution).

The stage is ``tail_blocks`` BasicBlocks 128 -> ``out_dim`` (the authors' code: two, their
``layer3`` at stride 1; the light default: one).

Weights are never downloaded: ``weights=None``; a user with a local ImageNet ResNet18
``state_dict`` file passes its path (only the layers kept here are loaded).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
from torchvision.models import resnet18
from torchvision.models.resnet import BasicBlock

from sequences.errors import InputError

# ImageNet statistics: the trunk expects normalised inputs whether or not it is pretrained.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
LAYER2_CHANNELS = 128


class ResNetEncoder(nn.Module):
    """ResNet18 conv1..layer2 (stride 8, 128 channels) then ``tail_blocks`` stride-1
    BasicBlocks to ``out_dim``.

    Input ``(B, 3, H, W)`` in [0, 1]; output ``(B, out_dim, H/8, W/8)``.
    """

    def __init__(self, out_dim: int, pretrained_path: str | None = None, tail_blocks: int = 1):
        super().__init__()
        trunk = resnet18(weights=None)
        if pretrained_path is not None:
            load_imagenet_state(trunk, pretrained_path)
        self.stem = nn.Sequential(trunk.conv1, trunk.bn1, trunk.relu, trunk.maxpool)
        self.layer1 = trunk.layer1
        self.layer2 = trunk.layer2
        down = nn.Sequential(
            nn.Conv2d(LAYER2_CHANNELS, out_dim, 1, bias=False), nn.BatchNorm2d(out_dim)
        )
        first = BasicBlock(LAYER2_CHANNELS, out_dim, stride=1, downsample=down)
        # One block keeps its old parameter names (stage.conv1...), so old checkpoints load.
        self.stage = (
            first
            if tail_blocks == 1
            else nn.Sequential(
                first, *[BasicBlock(out_dim, out_dim) for _ in range(tail_blocks - 1)]
            )
        )
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = (image - self.mean) / self.std
        return self.stage(self.layer2(self.layer1(self.stem(x))))


def load_imagenet_state(trunk: nn.Module, path: str | Path) -> None:
    """Load a local torchvision ResNet18 ``state_dict`` (weights_only) into ``trunk``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "pretrained ResNet18 weights file not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is one clear line
        raise InputError(
            path, f"not a loadable torch state_dict ({exc.__class__.__name__})"
        ) from None
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    missing, _unexpected = trunk.load_state_dict(state, strict=False)
    kept = [k for k in missing if k.startswith(("conv1", "bn1", "layer1", "layer2"))]
    if kept:
        raise InputError(path, f"not a ResNet18 state_dict (missing {kept[0]})")
