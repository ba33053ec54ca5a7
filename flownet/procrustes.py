"""Differentiable weighted 2-D Procrustes (the paper's appendix), in float64.

Find the proper rotation ``R`` (det +1) and translation ``t`` minimising
``sum_i w_i |q_i - (R p_i + t)|^2`` (Umeyama 1991, without scale):

    p_bar = sum w p / sum w,  q_bar likewise            (weighted centroids)
    H = sum_i w_i (p_i - p_bar)(q_i - q_bar)^T          (2x2 cross-covariance)
    H = U S V^T,  R = V diag(1, det(V U^T)) U^T         (the reflection case flips the last axis)
    t = q_bar - R p_bar

In 2-D the maximiser of ``tr(R H)`` over rotations is also, in closed form,
``yaw = atan2(H01 - H10, H00 + H11)``; it equals the reflection-corrected SVD answer and,
unlike the SVD's backward, stays finite when the two singular values coincide, so
``solver="atan2"`` is the default used in training; ``solver="svd"`` is the textbook path.

Degenerate inputs raise :class:`DegenerateWeightsError` (or, with ``raise_on_degenerate=False``,
come back flagged ``valid=False`` with an identity pose, so one bad frame does not stop a batch):
all weights zero or negative, or weighted points with no 2-D spread (one point or collinear).

The numpy fit of the same problem (no gradients, one point set) is
:func:`sequences.frames.rigid_fit_2d_yaw`; this one stays separate because it is batched,
differentiable and carries the degeneracy flags and covariance a training step needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sequences.errors import SatfuseError

# Relative thresholds of degeneracy (float64).
_MIN_WEIGHT_SUM = 1e-9
_MIN_SPREAD_RATIO = 1e-9


class DegenerateWeightsError(SatfuseError):
    """The weighted point sets do not determine a planar pose."""


@dataclass
class ProcrustesResult:
    """``pose (B, 3)`` = (t_x, t_y, yaw_rad) with q = R(yaw) p + t; float64 tensors.

    ``cov_raw (B, 3, 3)``: the Gauss-Newton covariance of (t_x, t_y, yaw) from the weighted
    residuals, with weights normalised to sum 1 (an uncalibrated shape; see noise_model).
    ``sigma2 (B,)``: weighted mean squared residual per axis. ``valid (B,)`` bool.
    """

    pose: torch.Tensor
    cov_raw: torch.Tensor
    sigma2: torch.Tensor
    valid: torch.Tensor
    weight_sum: torch.Tensor
    n_eff: torch.Tensor  # (sum w)^2 / sum w^2: the effective number of weighted points


def weighted_procrustes_2d(
    p: torch.Tensor,
    q: torch.Tensor,
    w: torch.Tensor,
    solver: str = "atan2",
    raise_on_degenerate: bool = True,
) -> ProcrustesResult:
    """Solve ``q ~ R p + t`` per batch element.

    Args:
        p: ``(B, N, 2)`` source points; q: ``(B, N, 2)`` target points; w: ``(B, N)`` weights >= 0.
    """
    if solver not in ("atan2", "svd"):
        raise ValueError(f"unknown solver {solver!r}")
    with torch.autocast(device_type=p.device.type, enabled=False):
        p = p.to(torch.float64)
        q = q.to(torch.float64)
        w = w.to(torch.float64).clamp(min=0.0)
        W = w.sum(dim=1)  # (B,)
        scale = p.abs().amax(dim=(1, 2)).clamp(min=1.0)
        ok_weight = W > _MIN_WEIGHT_SUM * w.shape[1]
        Ws = torch.where(ok_weight, W, torch.ones_like(W))
        wn = w / Ws[:, None]
        p_bar = (wn[..., None] * p).sum(1)
        q_bar = (wn[..., None] * q).sum(1)
        P = p - p_bar[:, None]
        Q = q - q_bar[:, None]
        Cp = torch.einsum("bn,bni,bnj->bij", wn, P, P)
        H = torch.einsum("bn,bni,bnj->bij", wn, P, Q)
        eig = torch.linalg.eigvalsh(Cp.detach())  # ascending
        ok_spread = eig[:, 0] > _MIN_SPREAD_RATIO * scale**2
        valid = ok_weight & ok_spread
        if raise_on_degenerate and not bool(valid.all()):
            bad = int((~valid).nonzero()[0, 0])
            why = (
                "all weights are zero"
                if not bool(ok_weight[bad])
                else "weighted points are collinear"
            )
            raise DegenerateWeightsError(f"Procrustes: batch element {bad}: {why}")
        # Keep degenerate elements finite (their result is flagged, never used).
        eye = torch.eye(2, dtype=H.dtype, device=H.device).expand_as(H)
        H = torch.where(valid[:, None, None], H, eye)
        if solver == "atan2":
            yaw = torch.atan2(H[:, 0, 1] - H[:, 1, 0], H[:, 0, 0] + H[:, 1, 1])
            c, s = torch.cos(yaw), torch.sin(yaw)
            R = torch.stack((torch.stack((c, -s), -1), torch.stack((s, c), -1)), -2)
        else:
            U, _S, Vh = torch.linalg.svd(H)
            V = Vh.transpose(-1, -2)
            d = torch.sign(torch.linalg.det(V @ U.transpose(-1, -2)))
            D = torch.diag_embed(torch.stack((torch.ones_like(d), d), -1))
            R = V @ D @ U.transpose(-1, -2)
            yaw = torch.atan2(R[:, 1, 0], R[:, 0, 0])
        t = q_bar - torch.einsum("bij,bj->bi", R, p_bar)
        pose = torch.cat((t, yaw[:, None]), dim=1)
        pose = torch.where(valid[:, None], pose, torch.zeros_like(pose))

        # Residuals and the Gauss-Newton covariance (no gradient: it is a measurement model).
        with torch.no_grad():
            r = q - (torch.einsum("bij,bnj->bni", R, p) + t[:, None])
            sigma2 = (wn * (r**2).sum(-1)).sum(1) / 2.0
            dR = torch.stack(
                (
                    torch.stack((-R[:, 1, 0], -R[:, 0, 0]), -1),
                    torch.stack((R[:, 0, 0], -R[:, 1, 0]), -1),
                ),
                -2,
            )  # d(R p)/d(yaw) = dR p
            Jyaw = torch.einsum("bij,bnj->bni", dR, p)  # (B, N, 2)
            A = torch.zeros(p.shape[0], 3, 3, dtype=p.dtype, device=p.device)
            A[:, 0, 0] = 1.0
            A[:, 1, 1] = 1.0
            A[:, :2, 2] = (wn[..., None] * Jyaw).sum(1)
            A[:, 2, :2] = A[:, :2, 2]
            A[:, 2, 2] = (wn * (Jyaw**2).sum(-1)).sum(1)
            A = torch.where(
                valid[:, None, None], A, torch.eye(3, dtype=A.dtype, device=A.device).expand_as(A)
            )
            cov_raw = sigma2[:, None, None] * torch.linalg.inv(A)
            n_eff = 1.0 / (wn**2).sum(1).clamp(min=1e-300)
    return ProcrustesResult(
        pose=pose, cov_raw=cov_raw, sigma2=sigma2, valid=valid, weight_sum=W, n_eff=n_eff
    )
