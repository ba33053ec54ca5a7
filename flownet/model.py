"""The dense-flow cross-view network (Song et al., NeurIPS 2023), CPU-friendly and typed.

Pipeline: ground image -> ResNet18/8 -> BEV (through the ground plane) -> RefineBlock;
satellite -> ResNet18/8 -> the same RefineBlock; context = a second RefineBlock on the BEV;
all-pairs correlation pyramid; ``iters`` ConvGRU steps, each predicting a flow increment,
a per-cell confidence (sigmoid) and a convex-upsampling mask; at every step the flow and
confidence feed a weighted Procrustes solve (weights = visibility x confidence), giving the
camera's offset ``T_prior_cam`` (forward m, left m, yaw rad ccw) in the patch.

Config switches beyond the paper (all default to the paper's behaviour): ``upsample_every_iter``
and ``pose_from_full_res`` (cost: upsample / solve on pixels only at the last step, or on the
1/8 cells) and ``init_flow_from_correlation`` (start at the soft-argmax of the level-0
correlation instead of zero flow). The blocks' styles and widths are options too
(``refine_block``, ``gru``, ``encoder_tail_blocks``, ``motion_*_dims``, ``*_head_dim(s)``):
the light defaults, or the authors' code (configs/flownet/kitti.yaml).

At inference (the model in eval mode with no gradient recorded) only the last iteration's
outputs are made: the earlier iterations run the recurrence (lookup, motion encoder, GRU,
flow head) and skip the confidence and mask heads, the upsampling and the pose solve, which
only the training loss reads. ``forward(..., every_iteration=True)`` makes them all.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .bev import GroundToBEV, grid_points_body
from .config import ENCODER_STRIDE, ModelConfig, grid_centre
from .corr import CorrPyramid
from .encoders import ResNetEncoder
from .errors import FlownetInputError
from .gt_flow import pixels_to_body
from .procrustes import weighted_procrustes_2d
from .refine import RefineBlock
from .update import UpdateBlock, convex_upsample


class DenseFlowNet(nn.Module):
    """``forward(ground, K, camera_height_m, satellite)`` -> dict of named predictions:

    - ``flows``: list (one per iteration made, see below) of flows in satellite pixels, BEV ->
      satellite (channel 0 = column, 1 = row): ``(B, 2, S, S)`` where upsampled, else
      ``(B, 2, S/8, S/8)`` on the cells (see ``upsample_every_iter``; the last one is always
      ``S x S``);
    - ``confidences``: list of ``(B, 1, *, *)`` in [0, 1], same sizes as the flows;
    - ``mask``: ``(B, 1, S, S)`` BEV pixels seen by the camera; ``mask_cells`` at 1/8;
    - ``poses``: ``(B, I, 3)`` float64 ``T_prior_cam`` per iteration made; ``pose``: the last;
    - ``pose_valid``: ``(B, I)`` bool (False where the Procrustes weights were degenerate);

    The lists hold every iteration (I = ``iters``) in training, whenever gradients are
    recorded, or with ``every_iteration=True``; else (inference) only the last (I = 1).
    - ``cov_raw``: ``(B, 3, 3)`` float64 uncalibrated covariance of the last pose.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        C = cfg.feature_dim
        tail = cfg.encoder_tail_blocks
        self.ground_encoder = ResNetEncoder(C, cfg.pretrained_resnet_path, tail)
        self.sat_encoder = ResNetEncoder(C, cfg.pretrained_resnet_path, tail)
        cam = cfg.camera_model
        self.projector = GroundToBEV(
            cfg.grid_cells,
            cfg.m_per_cell,
            cfg.min_depth_m,
            cam,
            cfg.grid_centre_cells,
            cfg.feature_centre_px,
        )
        self.full_projector = GroundToBEV(cfg.sat_size_px, cfg.m_per_px, cfg.min_depth_m, cam)
        res, style = cfg.refine_res_blocks, cfg.refine_block
        self.refine = RefineBlock(C, C, res, style) if cfg.use_refine_block else None
        self.context = RefineBlock(C, cfg.hidden_dim + cfg.context_dim, res, style)
        self.update = UpdateBlock(
            cfg.corr_channels,
            cfg.hidden_dim,
            cfg.context_dim,
            cfg.motion_dim,
            ENCODER_STRIDE,
            motion_corr_dims=cfg.motion_corr_widths,
            motion_flow_dims=cfg.motion_flow_widths,
            gru=cfg.gru,
            flow_head_dim=cfg.flow_head_width,
            conf_head_dims=cfg.conf_head_widths,
        )
        n = cfg.grid_cells
        idx = torch.arange(n, dtype=torch.float32)
        v, u = torch.meshgrid(idx, idx, indexing="ij")
        self.register_buffer("coords0", torch.stack((u, v), 0)[None], persistent=False)
        self.ground_frozen = False

    def freeze_ground_encoder(self) -> None:
        """Fix the ground encoder, weights and batch-norm statistics: a refinement stage
        (flownet/two_stage.py) then shares the first stage's ground features, computed once."""
        self.ground_frozen = True
        for p in self.ground_encoder.parameters():
            p.requires_grad_(False)
        self.ground_encoder.eval()

    def train(self, mode: bool = True):
        super().train(mode)
        if self.ground_frozen:  # its batch-norm statistics stay those of the first stage
            self.ground_encoder.eval()
        return self

    def encode_ground(self, ground: torch.Tensor) -> torch.Tensor:
        """``(B, C, H/8, W/8)`` ground features (no gradient where the encoder is frozen)."""
        if self.ground_frozen:
            with torch.no_grad():
                return self.ground_encoder(ground)
        return self.ground_encoder(ground)

    def check_inputs(self, ground, K, camera_height_m, satellite) -> None:
        """One clear line for a wrong size, channel count or non-finite value."""
        cfg = self.cfg
        want_g = (3, cfg.ground_height_px, cfg.ground_width_px)
        want_s = (3, cfg.sat_size_px, cfg.sat_size_px)
        if ground.dim() != 4 or tuple(ground.shape[1:]) != want_g:
            raise FlownetInputError(
                f"ground image has shape {tuple(ground.shape)}, expected (B, {want_g[0]}, "
                f"{want_g[1]}, {want_g[2]}) (channels, height, width)"
            )
        if satellite.dim() != 4 or tuple(satellite.shape[1:]) != want_s:
            raise FlownetInputError(
                f"satellite patch has shape {tuple(satellite.shape)}, expected (B, 3, "
                f"{cfg.sat_size_px}, {cfg.sat_size_px})"
            )
        B = ground.shape[0]
        if satellite.shape[0] != B or K.shape != (B, 3, 3) or camera_height_m.shape != (B,):
            raise FlownetInputError(
                f"batch mismatch: ground {B}, satellite {satellite.shape[0]}, "
                f"K {tuple(K.shape)} (want ({B}, 3, 3)), camera_height_m {tuple(camera_height_m.shape)}"
            )
        for name, t in (("ground", ground), ("satellite", satellite), ("K", K)):
            if not bool(torch.isfinite(t).all()):
                raise FlownetInputError(f"{name} contains NaN or infinite values")
        if not bool((torch.isfinite(camera_height_m) & (camera_height_m > 0)).all()):
            raise FlownetInputError("camera_height_m must be finite and > 0")

    def forward(
        self,
        ground,
        K,
        camera_height_m,
        satellite,
        iters: int | None = None,
        ground_features: torch.Tensor | None = None,
        every_iteration: bool | None = None,
    ) -> dict:
        """``ground_features``: this model's ``encode_ground(ground)`` computed before (a
        refinement stage reusing the first stage's), else computed here. ``every_iteration``:
        make every iteration's outputs (None: in training or where gradients are recorded)."""
        cfg = self.cfg
        self.check_inputs(ground, K, camera_height_m, satellite)
        iters = cfg.iters if iters is None else iters
        if every_iteration is None:
            every_iteration = self.training or torch.is_grad_enabled()
        B = ground.shape[0]
        image_wh = (cfg.ground_width_px, cfg.ground_height_px)
        K = K.to(ground.dtype)
        h = camera_height_m.to(ground.dtype)

        g = self.encode_ground(ground) if ground_features is None else ground_features
        want = (
            B,
            cfg.feature_dim,
            cfg.ground_height_px // ENCODER_STRIDE,
            cfg.ground_width_px // ENCODER_STRIDE,
        )
        if tuple(g.shape) != want:
            raise FlownetInputError(f"ground features have shape {tuple(g.shape)}, expected {want}")
        s = self.sat_encoder(satellite)
        if cfg.use_ground_projection:
            bev, mask_cells = self.projector(g, K, h, image_wh)
        else:  # ablation: the image features stretched onto the grid, no geometry
            n = cfg.grid_cells
            bev = F.interpolate(g, size=(n, n), mode="bilinear", align_corners=False)
            _, mask_cells = self.projector.geometry(K, h, image_wh)
        _, mask_full = self.full_projector.geometry(K, h, image_wh)

        f1 = self.refine(bev) if self.refine is not None else bev
        f2 = self.refine(s) if self.refine is not None else s
        net, inp = self.context(bev).split((cfg.hidden_dim, cfg.context_dim), dim=1)
        net, inp = torch.tanh(net), torch.relu(inp)

        ctx = self.update.prepare(inp)
        corr_fn = CorrPyramid(f1, f2, cfg.corr_levels, cfg.corr_radius)
        coords0 = self.coords0.expand(B, -1, -1, -1)
        coords1 = coords0.clone()
        if cfg.init_flow_from_correlation:
            cells = self.coords0[0].flatten(1).t()  # (n*n, 2) as (u, v)
            coords1 = corr_fn.soft_argmax(cells).detach()
        stride = ENCODER_STRIDE
        flows, confs, poses, valids = [], [], [], []
        result = None
        for it in range(iters):
            last = it == iters - 1
            made = last or every_iteration
            upsample = last or (made and cfg.upsample_every_iter)
            coords1 = coords1.detach()  # RAFT: each step learns its own increment
            corr = corr_fn(coords1)
            net, delta, conf_logit, up_mask = self.update(
                net, ctx, corr, coords1 - coords0, with_mask=upsample, with_confidence=made
            )
            coords1 = coords1 + delta
            if not made:
                continue
            flow_cells = stride * (coords1 - coords0)  # in satellite pixels
            conf_cells = torch.sigmoid(conf_logit)
            if upsample:
                flow = convex_upsample(flow_cells, up_mask, stride)
                conf = convex_upsample(conf_cells, up_mask, stride)
            else:
                flow, conf = flow_cells, conf_cells
            flows.append(flow)
            confs.append(conf)
            if cfg.pose_from_full_res and upsample:
                pf, cf, mk = flow, conf, mask_full
            else:
                pf, cf, mk = flow_cells, conf_cells, mask_cells
            w = mk.reshape(B, -1) * (cf.reshape(B, -1) if cfg.use_confidence else 1.0)
            result = self.solve_pose(pf, w)
            poses.append(result.pose)
            valids.append(result.valid)
        return {
            "flows": flows,
            "confidences": confs,
            "mask": mask_full,
            "mask_cells": mask_cells,
            "poses": torch.stack(poses, 1),
            "pose": poses[-1],
            "pose_valid": torch.stack(valids, 1),
            "cov_raw": result.cov_raw,
            "weight_sum": result.weight_sum,
            "n_eff": result.n_eff,
            "confidence_cells": conf_cells,
            "corr0": corr_fn.pyramid[0],
            "ground_features": g,
        }

    def solve_pose(self, flow: torch.Tensor, weights: torch.Tensor):
        """Weighted Procrustes between BEV points (camera frame) and their matches (prior frame).

        ``flow (B, 2, n, n)`` in satellite pixels on an ``n`` grid (the pixels or the cells);
        ``weights (B, n*n)``.
        """
        cfg = self.cfg
        B, _, n, _ = flow.shape
        m = cfg.m_per_px * cfg.sat_size_px / n
        c = grid_centre(cfg.sat_size_px, n, cfg.feature_centre_px)
        p = grid_points_body(n, m, flow.device, flow.dtype, c).reshape(1, -1, 2).expand(B, -1, -1)
        idx = torch.arange(n, device=flow.device, dtype=flow.dtype)
        v, u = torch.meshgrid(idx, idx, indexing="ij")
        step = cfg.sat_size_px / n  # satellite pixels per grid step
        uv = torch.stack((u + flow[:, 0] / step, v + flow[:, 1] / step), -1).reshape(B, -1, 2)
        q = pixels_to_body(uv, n, m, c)  # prior frame, metres
        return weighted_procrustes_2d(p, q, weights, raise_on_degenerate=False)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
