"""All-pairs correlation, a 4-level pyramid by 2x2 average pooling, radius-r window lookup.

RAFT's lookup samples the volume with ``grid_sample``; its backward zero-fills and scatters
a gradient the size of the whole volume for every sample point. Here the lookup gathers
the ``(2r+2)^2`` integer neighbours of each query once and blends them bilinearly with
weights computed from the (detached) coordinates: the same values as RAFT's bilinear
sampler with zero padding and ``align_corners=True``, at a fraction of the backward cost.

The volume, its pyramid, the lookup and the soft-argmax run in float32 whatever autocast is
around them (``--precision bf16|fp16``): a bfloat16 dot product of 256 channels keeps about
three significant digits, and the soft-argmax of a 64 x 64 grid would lose a quarter cell.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from .device import full_precision


def all_pairs_correlation(f1: torch.Tensor, f2: torch.Tensor) -> torch.Tensor:
    """``(B, C, H, W) x (B, C, H2, W2) -> (B*H*W, 1, H2, W2)`` dot products / sqrt(C)."""
    B, C, H, W = f1.shape
    H2, W2 = f2.shape[-2:]
    with full_precision(f1.device.type):
        f1, f2 = f1.float(), f2.float()
        corr = torch.bmm(f1.flatten(2).transpose(1, 2), f2.flatten(2)) / math.sqrt(C)
    return corr.reshape(B * H * W, 1, H2, W2)


def window_lookup(
    volume: torch.Tensor, x: torch.Tensor, y: torch.Tensor, radius: int
) -> torch.Tensor:
    """Bilinear values of ``volume (N, 1, h, w)`` on the ``(2r+1)^2`` window around ``(x, y) (N,)``.

    Returns ``(N, (2r+1)^2)``, ordered row-major over (dy, dx) in [-r, r]; outside = 0.
    """
    N, _, h, w = volume.shape
    k = 2 * radius + 2
    x0 = torch.floor(x)
    y0 = torch.floor(y)
    ax = (x - x0).view(N, 1, 1)
    ay = (y - y0).view(N, 1, 1)
    offs = torch.arange(-radius, radius + 2, device=volume.device)
    xs = x0.long().view(N, 1) + offs.view(1, k)  # (N, k)
    ys = y0.long().view(N, 1) + offs.view(1, k)
    valid = ((ys >= 0) & (ys < h)).view(N, k, 1) & ((xs >= 0) & (xs < w)).view(N, 1, k)
    idx = ys.clamp(0, h - 1).view(N, k, 1) * w + xs.clamp(0, w - 1).view(N, 1, k)
    win = torch.gather(volume.view(N, h * w), 1, idx.view(N, k * k)).view(N, k, k)
    win = win * valid.to(win.dtype)
    top = win[:, :-1, :-1] * (1 - ax) + win[:, :-1, 1:] * ax
    bottom = win[:, 1:, :-1] * (1 - ax) + win[:, 1:, 1:] * ax
    out = top * (1 - ay) + bottom * ay
    return out.reshape(N, (k - 1) * (k - 1))


class CorrPyramid:
    """Correlation pyramid of two feature maps; call with coordinates to look it up.

    ``coords (B, 2, H, W)``: (x, y) positions in the level-0 grid of ``f2`` (cell units).
    Returns ``(B, levels * (2r+1)^2, H, W)``.
    """

    def __init__(self, f1: torch.Tensor, f2: torch.Tensor, levels: int, radius: int):
        self.levels = levels
        self.radius = radius
        self.shape = f1.shape
        corr = all_pairs_correlation(f1, f2)
        self.pyramid = [corr]
        with full_precision(corr.device.type):
            for _ in range(levels - 1):
                corr = F.avg_pool2d(corr, 2, stride=2)
                self.pyramid.append(corr)

    def __call__(self, coords: torch.Tensor) -> torch.Tensor:
        B, _, H, W = coords.shape
        with full_precision(coords.device.type):
            x = coords[:, 0].reshape(-1).float()
            y = coords[:, 1].reshape(-1).float()
            out = []
            for lvl, volume in enumerate(self.pyramid):
                # Level l averages 2^l x 2^l cells: cell centre c maps to (c + 0.5) / 2^l - 0.5.
                s = 2.0**lvl
                out.append(
                    window_lookup(volume, (x + 0.5) / s - 0.5, (y + 0.5) / s - 0.5, self.radius)
                )
            feats = torch.cat(out, dim=1)  # (B*H*W, L*(2r+1)^2)
        return feats.view(B, H, W, -1).permute(0, 3, 1, 2).contiguous()

    def soft_argmax(self, cells: torch.Tensor) -> torch.Tensor:
        """``(B, 2, H, W)``: each query's expected position under the softmax of its level-0
        correlation; ``cells (H2*W2, 2)`` the (x, y) of the volume's cells."""
        B, _, H, W = self.shape
        volume = self.pyramid[0]
        with full_precision(volume.device.type):
            prob = torch.softmax(volume.view(B, H * W, -1), dim=-1)
            return (prob @ cells.float()).transpose(1, 2).reshape(B, 2, H, W)
