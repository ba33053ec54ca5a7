"""ConvGRU update block: motion encoder, GRU, flow head, confidence head, convex-upsampling mask.

The sizes are options (``ModelConfig``): the light defaults, or those of the authors' code
(RAFT's ``BasicUpdateBlock``: motion encoder 324 -> 256 -> 192 on the correlation and
2 -> 128 -> 64 on the flow, separable 1x5 + 5x1 GRU, flow head 256 hidden channels, and
their confidence head 128 -> 256 -> 64 -> 1).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class MotionEncoder(nn.Module):
    """Correlation features + current flow -> ``motion_dim`` channels (last 2 = the flow).

    ``corr_dims``: the correlation path's two widths (1x1 then 3x3 conv); ``flow_dims``: the
    flow path's (7x7 then 3x3)."""

    def __init__(
        self,
        corr_channels: int,
        motion_dim: int,
        corr_dims: tuple[int, int],
        flow_dims: tuple[int, int],
    ):
        super().__init__()
        (c1, c2), (f1, f2) = corr_dims, flow_dims
        self.convc1 = nn.Conv2d(corr_channels, c1, 1)
        self.convc2 = nn.Conv2d(c1, c2, 3, padding=1)
        self.convf1 = nn.Conv2d(2, f1, 7, padding=3)
        self.convf2 = nn.Conv2d(f1, f2, 3, padding=1)
        self.conv = nn.Conv2d(c2 + f2, motion_dim - 2, 3, padding=1)

    def forward(self, flow: torch.Tensor, corr: torch.Tensor) -> torch.Tensor:
        c = F.relu(self.convc2(F.relu(self.convc1(corr))))
        f = F.relu(self.convf2(F.relu(self.convf1(flow))))
        return torch.cat((F.relu(self.conv(torch.cat((c, f), 1))), flow), 1)


def _gru_step(convzr, convq, h: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    # The update and reset gates share one convolution (one call, the same parameters as two).
    z, r = torch.sigmoid(convzr(torch.cat((h, x), 1))).chunk(2, dim=1)
    q = torch.tanh(convq(torch.cat((r * h, x), 1)))
    return (1 - z) * h + z * q


class ConvGRU(nn.Module):
    """One 3x3 convolutional GRU step on ``(h, context, motion)``."""

    def __init__(self, hidden_dim: int, context_dim: int, motion_dim: int):
        super().__init__()
        c = hidden_dim + context_dim + motion_dim
        self.convzr = nn.Conv2d(c, 2 * hidden_dim, 3, padding=1)
        self.convq = nn.Conv2d(c, hidden_dim, 3, padding=1)

    def prepare(self, context: torch.Tensor) -> torch.Tensor:
        return context

    def forward(self, h: torch.Tensor, context, motion: torch.Tensor) -> torch.Tensor:
        return _gru_step(self.convzr, self.convq, h, torch.cat((context, motion), 1))


class _ContextSplit:
    """One gate convolution over ``(h, context, motion)`` whose context part, the same at every
    iteration, is convolved once per frame: ``conv(cat(h, c, m)) = conv_hm(cat(h, m)) + conv_c(c)``
    (exact in real arithmetic; zero padding keeps it so at the borders)."""

    def __init__(self, conv: nn.Conv2d, hidden_dim: int, context: torch.Tensor):
        w, cd = conv.weight, context.shape[1]
        self.weight = torch.cat((w[:, :hidden_dim], w[:, hidden_dim + cd :]), 1)
        self.padding = conv.padding
        self.context_part = F.conv2d(
            context, w[:, hidden_dim : hidden_dim + cd], conv.bias, padding=conv.padding
        )

    def __call__(self, hx: torch.Tensor) -> torch.Tensor:
        return F.conv2d(hx, self.weight, padding=self.padding) + self.context_part


class SepConvGRU(nn.Module):
    """RAFT's separable GRU: a 1x5 (horizontal) step, then a 5x1 (vertical) one.

    ``prepare`` convolves the context channels once per frame (a third of each gate's input
    at the paper's widths, so a third of the GRU's multiply-adds after the first iteration)."""

    def __init__(self, hidden_dim: int, context_dim: int, motion_dim: int):
        super().__init__()
        self.hidden_dim = hidden_dim
        c = hidden_dim + context_dim + motion_dim
        self.convzr1 = nn.Conv2d(c, 2 * hidden_dim, (1, 5), padding=(0, 2))
        self.convq1 = nn.Conv2d(c, hidden_dim, (1, 5), padding=(0, 2))
        self.convzr2 = nn.Conv2d(c, 2 * hidden_dim, (5, 1), padding=(2, 0))
        self.convq2 = nn.Conv2d(c, hidden_dim, (5, 1), padding=(2, 0))

    def prepare(self, context: torch.Tensor) -> list[_ContextSplit]:
        convs = (self.convzr1, self.convq1, self.convzr2, self.convq2)
        return [_ContextSplit(c, self.hidden_dim, context) for c in convs]

    def forward(self, h: torch.Tensor, context, motion: torch.Tensor) -> torch.Tensor:
        zr1, q1, zr2, q2 = context
        h = _gru_step(zr1, q1, h, motion)
        return _gru_step(zr2, q2, h, motion)


def _conv_stack(dims: list[int]) -> nn.Sequential:
    """3x3 convs through ``dims`` with a ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        if i:
            layers.append(nn.ReLU(inplace=True))
        layers.append(nn.Conv2d(a, b, 3, padding=1))
    return nn.Sequential(*layers)


class UpdateBlock(nn.Module):
    """One refinement step.

    ``forward(net (B,hid,H,W), inp (B,ctx,H,W), corr (B,corr_ch,H,W), flow (B,2,H,W))`` returns
    ``net``, ``delta_flow (B,2,H,W)``, ``confidence_logit (B,1,H,W)``, ``up_mask (B,9*f*f,H,W)``
    (the last two None where not asked for: an iteration whose outputs nobody reads).
    """

    def __init__(
        self,
        corr_channels: int,
        hidden_dim: int,
        context_dim: int,
        motion_dim: int,
        upsample: int,
        *,
        motion_corr_dims: tuple[int, int],
        motion_flow_dims: tuple[int, int],
        gru: str = "conv3x3",
        flow_head_dim: int,
        conf_head_dims: tuple[int, ...],
    ):
        super().__init__()
        self.encoder = MotionEncoder(corr_channels, motion_dim, motion_corr_dims, motion_flow_dims)
        gru_cls = SepConvGRU if gru == "sep1x5" else ConvGRU
        self.gru = gru_cls(hidden_dim, context_dim, motion_dim)
        self.flow_head = _conv_stack([hidden_dim, flow_head_dim, 2])
        self.conf_head = _conv_stack([hidden_dim, *conf_head_dims, 1])
        self.mask_head = nn.Sequential(
            nn.Conv2d(hidden_dim, 2 * hidden_dim, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(2 * hidden_dim, 9 * upsample * upsample, 1),
        )

    def prepare(self, inp: torch.Tensor):
        """What every iteration's GRU step takes from the context features (once per frame)."""
        return self.gru.prepare(inp)

    def forward(self, net, ctx, corr, flow, with_mask: bool = True, with_confidence: bool = True):
        """``ctx``: ``prepare(inp)``."""
        motion = self.encoder(flow, corr)
        net = self.gru(net, ctx, motion)
        # RAFT scales the mask logits by 0.25 to balance their gradient against the flow's.
        mask = 0.25 * self.mask_head(net) if with_mask else None
        conf = self.conf_head(net) if with_confidence else None
        return net, self.flow_head(net), conf, mask


def convex_upsample(x: torch.Tensor, mask: torch.Tensor, factor: int) -> torch.Tensor:
    """``(B, D, H, W)`` -> ``(B, D, f H, f W)``: each fine pixel a convex mix of its 3x3 coarse
    neighbours (weights = softmax of ``mask (B, 9 f f, H, W)``)."""
    B, D, H, W = x.shape
    m = torch.softmax(mask.view(B, 1, 9, factor, factor, H, W), dim=2)
    # Replicate padding: a zero border would pull edge flows towards zero, biasing the pose.
    up = F.unfold(F.pad(x, (1, 1, 1, 1), mode="replicate"), 3).view(B, D, 9, 1, 1, H, W)
    out = (m * up).sum(dim=2)  # (B, D, f, f, H, W)
    return out.permute(0, 1, 4, 2, 5, 3).reshape(B, D, factor * H, factor * W)
