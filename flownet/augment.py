"""Training-time augmentation of a collated batch (pure functions of the batch and a seed).

Mirroring: the world mirrored about the prior's forward axis is another valid scene. The
camera at ``(forward, left, yaw)`` in the prior frame becomes ``(forward, -left, -yaw)``; its
image is the original mirrored about the principal point's column, so the array flipped left to
right is that image once ``cx`` becomes ``W - 1 - cx`` (pixel centres at integer coordinates,
as everywhere in satfuse). The heading-up satellite patch mirrors its columns (the left axis);
its centre, the prior, is on the mirror line. Only level cameras are mirrored exactly (the
synthetic towns'; KITTI's small roll and pitch are ignored by the flat-ground projection too).

Photometric jitter: brightness, contrast and per-channel gain drawn independently for the
ground image and the satellite patch, so the network cannot rely on the two views' colours
agreeing (real satellite imagery never matches the camera's).
"""

from __future__ import annotations

import torch


def mirror_views(ground: torch.Tensor, K: torch.Tensor, satellite: torch.Tensor):
    """``(ground, K, satellite)`` of every item of a batch mirrored about the prior's forward axis."""
    K_m = K.clone()
    K_m[:, 0, 2] = (ground.shape[-1] - 1) - K[:, 0, 2]
    return ground.flip(-1), K_m, satellite.flip(-1)


def mirror_batch(batch: dict, which: torch.Tensor) -> dict:
    """Mirror the items where ``which`` (bool, shape (B,)) is true; returns a new dict."""
    if not bool(which.any()):
        return batch
    out = dict(batch)
    ground_m, K_m, satellite_m = mirror_views(batch["ground"], batch["K"], batch["satellite"])
    w = which.view(-1, 1, 1, 1)
    out["ground"] = torch.where(w, ground_m, batch["ground"])
    out["satellite"] = torch.where(w, satellite_m, batch["satellite"])
    out["K"] = torch.where(which.view(-1, 1, 1), K_m, batch["K"])
    T = batch["T_prior_cam"].clone()
    T[which, 1] = -T[which, 1]
    T[which, 2] = -T[which, 2]
    out["T_prior_cam"] = T
    return out


def _jitter(img: torch.Tensor, amount: float, gen: torch.Generator) -> torch.Tensor:
    b, c = img.shape[:2]

    def u(*shape):
        return 1.0 + amount * (2.0 * torch.rand(*shape, generator=gen) - 1.0)

    mean = img.mean(dim=(1, 2, 3), keepdim=True)
    out = (img - mean) * u(b, 1, 1, 1) + mean  # contrast about the image's mean
    out = out * u(b, 1, 1, 1) * u(b, c, 1, 1)  # brightness, then channel gains
    return out.clamp(0.0, 1.0)


def augment_batch(batch: dict, mirror_prob: float, photometric: float, seed: int) -> dict:
    """Both augmentations, reproducible from ``seed`` (the training step fixes it)."""
    if mirror_prob <= 0.0 and photometric <= 0.0:
        return batch
    gen = torch.Generator().manual_seed(int(seed))
    b = batch["ground"].shape[0]
    which = torch.rand(b, generator=gen) < mirror_prob
    out = mirror_batch(batch, which) if mirror_prob > 0.0 else dict(batch)
    if photometric > 0.0:
        out["ground"] = _jitter(out["ground"], photometric, gen)
        out["satellite"] = _jitter(out["satellite"], photometric, gen)
    return out
