"""Mirroring and photometric augmentation keep image, intrinsics, patch and pose consistent."""

from __future__ import annotations

import torch

from flownet.augment import augment_batch, mirror_batch
from flownet.bev import GroundToBEV
from flownet.gt_flow import gt_flow


def _batch(b=3, W=64, H=32, S=40, seed=0):
    g = torch.Generator().manual_seed(seed)
    K = torch.tensor([[60.0, 0, 30.2], [0, 60.0, 14.0], [0, 0, 1]]).repeat(b, 1, 1)
    return {
        "ground": torch.rand(b, 3, H, W, generator=g),
        "satellite": torch.rand(b, 3, S, S, generator=g),
        "K": K,
        "camera_height_m": torch.full((b,), 1.65),
        "T_prior_cam": torch.tensor([[3.0, -2.0, 0.1], [-5.0, 4.0, -0.05], [1.0, 1.0, 0.0]])[:b],
    }


def test_mirrored_image_with_mirrored_K_projects_to_the_mirrored_bev():
    batch = _batch()
    m = mirror_batch(batch, torch.ones(3, dtype=torch.bool))
    bev = GroundToBEV(n_cells=21, m_per_cell=1.0, min_depth_m=0.5)
    W, H = batch["ground"].shape[-1], batch["ground"].shape[-2]
    a, mask_a = bev(batch["ground"], batch["K"], batch["camera_height_m"], (W, H))
    b, mask_b = bev(m["ground"], m["K"], m["camera_height_m"], (W, H))
    assert mask_a.sum() > 50  # the camera sees part of the grid
    assert torch.allclose(mask_b, mask_a.flip(-1))
    assert torch.allclose(b, a.flip(-1), atol=1e-5)


def test_mirrored_pose_has_the_mirrored_ground_truth_flow():
    batch = _batch()
    m = mirror_batch(batch, torch.tensor([True, True, False]))
    f = gt_flow(batch["T_prior_cam"], 24, 2.0)  # (B, 2, n, n): channel 0 columns, 1 rows
    fm = gt_flow(m["T_prior_cam"], 24, 2.0)
    want = f.flip(-1).clone()
    want[:, 0] = -want[:, 0]
    assert torch.allclose(fm[:2], want[:2], atol=1e-4)
    assert torch.equal(fm[2], f[2])  # the third item was not mirrored
    assert torch.equal(m["ground"][2], batch["ground"][2])
    assert torch.equal(m["satellite"][0], batch["satellite"][0].flip(-1))
    assert abs(float(m["K"][0, 0, 2]) - (63 - 30.2)) < 1e-5
    assert torch.equal(m["K"][2], batch["K"][2])


def test_augmentation_is_reproducible_bounded_and_off_by_default():
    batch = _batch()
    assert augment_batch(batch, 0.0, 0.0, seed=1) is batch
    a = augment_batch(batch, 0.5, 0.2, seed=7)
    b = augment_batch(batch, 0.5, 0.2, seed=7)
    c = augment_batch(batch, 0.5, 0.2, seed=8)
    for k in ("ground", "satellite", "K", "T_prior_cam"):
        assert torch.equal(a[k], b[k])
    assert not torch.equal(a["ground"], c["ground"])
    assert float(a["ground"].min()) >= 0.0 and float(a["ground"].max()) <= 1.0
    # Jitter changes colours but not geometry: the pose and K only change when mirrored.
    mirrored = a["T_prior_cam"][:, 1] != batch["T_prior_cam"][:, 1]
    assert torch.equal(a["K"][~mirrored], batch["K"][~mirrored])
