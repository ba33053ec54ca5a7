"""Coarse to fine: a second network run on a satellite patch re-cut at the first one's estimate.

The first stage (``cpu-small``: 4 m feature cells over a 96 m patch) finds the camera within
the +-20 m prior; its along-track error is what is left (docs/flownet.md). The refinement stage
(``cpu-small-fine``: 2 m cells over a 40 m patch, trained at +-7 m / +-3.5 deg) starts from
that estimate: the caller re-cuts the patch centred and turned on it, the refinement returns
the offset of the camera from it, and the two compose. The refinement was trained with the
first stage's ground encoder frozen, so where both hold the same ground-encoder weights the
ground image is encoded once (:func:`load_refiner` checks it).

    refiner = load_refiner("checkpoints/cpu-small-fine.pt", coarse_model)
    out = coarse_model(ground, K, h, sat)                 # T_prior_cam of the first stage
    res = refine(refiner, out, ground, K, h,               # res["T_prior_cam"], ["cov_shape"]
                 recut=lambda j, centre: fine_ds.satellite_at(indices[j], centre))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from sequences.frames import compose

from .checkpoint import CheckpointError, load_model
from .noise_model import Calibration, shaped_covariance, to_world


@dataclass
class Refiner:
    """The refinement network, its preset, and whether it reuses the first stage's ground
    features (identical ground-encoder weights)."""

    model: torch.nn.Module
    cfg: object  # FlownetConfig
    shares_ground: bool
    calibration: Calibration | None
    path: str


def load_refiner(checkpoint, coarse_model) -> Refiner:
    """Load a refinement checkpoint for ``coarse_model`` (a :func:`flownet.inference.load_model`
    result); one line if the two cannot work together (other ground image or feature size)."""
    # on the first stage's device and in its precision: it reads that stage's ground features
    fine = load_model(
        checkpoint,
        device=getattr(coarse_model, "device", "cpu"),
        precision=getattr(coarse_model, "precision", "fp32"),
    )
    a, b = coarse_model.cfg, fine.cfg
    for key in ("ground_width_px", "ground_height_px", "camera_model"):
        if getattr(a, key) != getattr(b, key):
            raise CheckpointError(
                f"{checkpoint}: refinement {key} {getattr(b, key)} does not match the first "
                f"stage's {getattr(a, key)}"
            )
    ga, gb = coarse_model.ground_encoder.state_dict(), fine.ground_encoder.state_dict()
    shares = a.feature_dim == b.feature_dim and all(torch.equal(ga[k], gb[k]) for k in ga)
    return Refiner(fine, fine.flownet_config, shares, fine.calibration, str(checkpoint))


def compose_refined(T_prior_centre: np.ndarray, T_centre_cam: np.ndarray, cov_centre: np.ndarray):
    """The refined pose and covariance in the original prior's frame: ``T_prior_cam =
    T_prior_centre * T_centre_cam``; the covariance (refinement frame) turned by the centre's
    yaw (the first stage's estimate is taken as exact: it only chose where to look)."""
    centre = np.asarray(T_prior_centre, float)
    return compose(centre, T_centre_cam), to_world(cov_centre, centre[:, 2])


@torch.no_grad()
def refine(
    refiner: Refiner, coarse_out: dict, ground, K, camera_height_m, recut, iters: int | None = None
) -> dict:
    """Run the refinement on the patches ``recut(i, T_prior_centre)`` (frame ``i``'s patch at
    the refinement's size and resolution, ``(3, S, S)`` in [0, 1], centred and turned on a pose
    in its prior's frame) around :func:`refine_centres` of ``coarse_out``; returns the
    refinement's own outputs plus, in the original prior's frame, ``T_prior_cam`` ``(B, 3)``,
    ``cov_shape`` ``(B, 3, 3)`` (uncalibrated, :func:`shaped_covariance`) and ``valid``;
    ``refined`` says where the refinement's own solve was usable."""
    centre = refine_centres(coarse_out)
    satellite = torch.stack(
        [torch.as_tensor(recut(i, c), dtype=torch.float32) for i, c in enumerate(centre)]
    )
    feats = coarse_out.get("ground_features") if refiner.shares_ground else None
    out = refiner.model(ground, K, camera_height_m, satellite, iters=iters, ground_features=feats)
    shaped = shaped_covariance(out["cov_raw"].numpy(), out["n_eff"].numpy())
    T, cov = compose_refined(centre, out["pose"].double().numpy(), shaped)
    # Where the refinement's solve is degenerate (too few confident cells in the small patch)
    # the first stage's answer stands.
    fine_ok = out["pose_valid"][:, -1].numpy().astype(bool)
    coarse_ok = coarse_out["pose_valid"][:, -1].numpy().astype(bool)
    keep = ~fine_ok & coarse_ok
    if keep.any():
        T[keep] = coarse_out["pose"].double().numpy()[keep]
        first = shaped_covariance(coarse_out["cov_raw"].numpy(), coarse_out["n_eff"].numpy())
        cov[keep] = first[keep]
    out["T_prior_cam"], out["cov_shape"], out["T_prior_centre"] = T, cov, centre
    out["valid"] = fine_ok | coarse_ok
    out["refined"] = fine_ok
    return out


def refine_centres(coarse_out: dict) -> np.ndarray:
    """Where the refinement looks, per frame (prior frame): the first stage's pose, or the
    prior itself where that solve was degenerate."""
    pose = coarse_out["pose"].detach().double().numpy().copy()
    ok = coarse_out["pose_valid"][:, -1].numpy().astype(bool) & np.isfinite(pose).all(1)
    pose[~ok] = 0.0
    return pose
