"""BEV projection, ground-truth flow and the synthetic fixture's conventions."""

from __future__ import annotations

import math

import numpy as np
import torch

from flownet.bev import GroundToBEV, grid_points_body, project_ground_points
from flownet.gt_flow import body_to_pixels, gt_flow, pixels_to_body
from sequences.frames import compose, inverse, transform_points


def _K(W=200, H=100, f=100.0):
    return torch.tensor([[[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]]])


def test_grid_points_follow_the_patch_convention():
    pts = grid_points_body(5, 2.0)  # centre cell (2, 2) is the camera
    assert pts[2, 2].tolist() == [0.0, 0.0]
    assert pts[0, 2].tolist() == [4.0, 0.0]  # top row: 4 m ahead
    assert pts[2, 0].tolist() == [0.0, 4.0]  # left column: 4 m to the left
    uv = torch.tensor([[3.0, 1.0]])
    assert torch.allclose(body_to_pixels(pixels_to_body(uv, 5, 2.0), 5, 2.0), uv)


def test_bev_maps_a_known_ground_point_to_the_right_cell():
    # A ground point 10 m ahead and 2 m to the left, camera 1.5 m up: in camera axes
    # (x right, y down, z forward) it is (-2, 1.5, 10) -> pixel (cx - 20, cy + 15).
    W, H = 200, 100
    K = _K(W, H)
    n, m = 41, 0.5  # cell (v, u) = (20 - 10 / 0.5, 20 - 2 / 0.5) = (0, 16)
    pts = grid_points_body(n, m)
    uv, depth = project_ground_points(pts, K, torch.tensor([1.5]))
    assert torch.allclose(uv[0, 0, 16], torch.tensor([99.5 - 20.0, 49.5 + 15.0]))
    assert depth[0, 0, 16] == 10.0
    # A feature map that is 1 only at that pixel lights up exactly that BEV cell.
    feat = torch.zeros(1, 1, H, W)
    feat[0, 0, 64, 79] = 1.0  # rows/cols of pixel (79.5, 64.5) straddle 79/80, 64/65
    feat[0, 0, 65, 80] = 1.0
    feat[0, 0, 64, 80] = 1.0
    feat[0, 0, 65, 79] = 1.0
    bev, mask = GroundToBEV(n, m, min_depth_m=1.0)(feat, K, torch.tensor([1.5]), (W, H))
    assert bev[0, 0, 0, 16] == 1.0
    hot = (bev[0, 0] > 0.5).nonzero().tolist()
    assert hot == [[0, 16]]
    # Cells behind the camera or outside the image are not seen.
    assert mask[0, 0, n - 1].sum() == 0  # the bottom row is 10 m behind
    assert mask[0, 0, 0, 16] == 1


def test_gt_flow_moves_a_known_cell_to_the_right_place():
    n, m = 33, 1.0
    c = (n - 1) / 2
    # Camera 4 m ahead, 3 m left of the prior, turned 90 deg left.
    T = torch.tensor([[4.0, 3.0, math.pi / 2], [0.0, 0.0, 0.0]])
    flow = gt_flow(T, n, m)
    assert flow.shape == (2, 2, n, n)
    assert torch.allclose(flow[1], torch.zeros_like(flow[1]), atol=1e-5)  # identity pose, any batch
    # The camera's own cell (c, c) lands at the camera's position: u = c - 3, v = c - 4.
    assert torch.allclose(flow[0, :, int(c), int(c)], torch.tensor([-3.0, -4.0]), atol=1e-5)
    # A point 2 m ahead of the camera (cell v = c - 2) is, after the 90 deg left turn, 2 m
    # further left in the prior frame: forward 4, left 5 -> pixel (c - 5, c - 4).
    u1 = c + flow[0, 0, int(c) - 2, int(c)]
    v1 = c - 2 + flow[0, 1, int(c) - 2, int(c)]
    assert torch.allclose(torch.stack((u1, v1)), torch.tensor([c - 5.0, c - 4.0]), atol=1e-5)


def test_gt_flow_agrees_with_sequences_frames():
    rng = np.random.default_rng(0)
    T = rng.uniform(-1, 1, (4, 3)) * [20, 20, 0.5]
    n, m = 16, 0.7
    flow = gt_flow(torch.tensor(T, dtype=torch.float32), n, m).numpy()
    pts = grid_points_body(n, m).numpy()
    for b in range(4):
        p_prior = transform_points(T[b], pts)
        uv = body_to_pixels(torch.tensor(p_prior), n, m).numpy()
        v, u = np.mgrid[0:n, 0:n]
        assert np.allclose(uv[..., 0] - u, flow[b, 0], atol=1e-4)
        assert np.allclose(uv[..., 1] - v, flow[b, 1], atol=1e-4)
    # And the offset composes with the prior as DESIGN.md says.
    T_w_prior = np.array([100.0, 50.0, 0.3])
    T_w_cam = compose(T_w_prior, T[0])
    assert np.allclose(compose(inverse(T_w_prior), T_w_cam), T[0])


def test_synthetic_pair_is_consistent_with_the_projection():
    """The ground image warped through BEV + true flow matches the satellite patch best at the
    true pose (the data contract's patch convention, checked end to end)."""
    import torch.nn.functional as F

    from flownet.data import collate
    from flownet.synthetic import SyntheticPairs, SyntheticSpec

    S, m = 256, 0.4
    ds = SyntheticPairs(SyntheticSpec((256, 80), S, m), frames=3, towns=1, seed=3)
    b = collate([ds[i] for i in range(3)])
    bev, mask = GroundToBEV(S, m, 1.0)(b["ground"], b["K"], b["camera_height_m"], (256, 80))

    def ncc(T):
        fl = gt_flow(T, S, m)
        idx = torch.arange(S, dtype=torch.float32)
        v, u = torch.meshgrid(idx, idx, indexing="ij")
        grid = torch.stack((2 * (u + fl[:, 0] + 0.5) / S - 1, 2 * (v + fl[:, 1] + 0.5) / S - 1), -1)
        warped = F.grid_sample(b["satellite"], grid, align_corners=False)
        sel = mask[:, 0] > 0
        out = []
        for i in range(3):
            a, c = bev[i][:, sel[i]].flatten(), warped[i][:, sel[i]].flatten()
            out.append(float(torch.corrcoef(torch.stack([a, c]))[0, 1]))
        return np.array(out)

    truth = ncc(b["T_prior_cam"])
    assert truth.mean() > 0.4
    for delta in ([2.0, 0, 0], [0, 2.0, 0], [0, 0, 0.1], [-2.0, 0, 0], [0, 0, -0.1]):
        off = ncc(b["T_prior_cam"] + torch.tensor(delta))
        assert truth.mean() > off.mean() + 0.01, (delta, truth, off)


# ------------------------------------------------------------ feature-cell centres
def _receptive_field_centre_px(cell: int, size: int = 256) -> tuple[float, float]:
    """Centre of the receptive field of feature cell (cell, cell) of the ResNet encoder: the
    midpoint of the input pixels that can reach it (ReLUs removed, max pooling replaced by the
    same window averaged, positive weights, so every path counts and none cancels)."""
    import copy

    from flownet.encoders import ResNetEncoder

    enc = copy.deepcopy(ResNetEncoder(8)).eval()
    for mod in list(enc.modules()):
        for child_name, child in list(mod.named_children()):
            if isinstance(child, torch.nn.ReLU):
                setattr(mod, child_name, torch.nn.Identity())
            elif isinstance(child, torch.nn.MaxPool2d):
                setattr(
                    mod,
                    child_name,
                    torch.nn.AvgPool2d(child.kernel_size, child.stride, child.padding),
                )
    # torchvision's BasicBlock calls self.relu directly: identity there too.
    with torch.no_grad():
        for mod in enc.modules():
            if isinstance(mod, torch.nn.Conv2d):
                mod.weight.fill_(0.01)
    x = torch.rand(1, 3, size, size, requires_grad=True)
    enc(x)[0, :, cell, cell].sum().backward()
    reach = x.grad[0].abs().sum(0) > 0
    rows = reach.any(1).nonzero()[:, 0]
    cols = reach.any(0).nonzero()[:, 0]
    return float(cols.min() + cols.max()) / 2, float(rows.min() + rows.max()) / 2


def test_resnet_cells_are_centred_where_the_presets_say():
    from flownet.config import ENCODER_STRIDE, load_flownet_config

    u, v = _receptive_field_centre_px(16)
    offset = u - ENCODER_STRIDE * 16
    assert (u, v) == (ENCODER_STRIDE * 16 + offset, ENCODER_STRIDE * 16 + offset)
    assert offset == 0.0  # not 3.5: a strided convolution does not average its cell
    for name in ("cpu-small", "cpu-small-pano", "kitti", "kitti-paper-text", "vigor"):
        assert load_flownet_config(name).model.feature_centre_px == offset, name


def test_grid_centre_puts_the_prior_on_the_patch_centre_pixel():
    from flownet.config import grid_centre

    S, n = 192, 24
    c = grid_centre(S, n, 0.0)
    assert c == 11.9375 and 8 * c + 0.0 == (S - 1) / 2  # cell c centred on pixel 8 c
    assert grid_centre(S, n, 3.5) == (n - 1) / 2  # the legacy convention
    assert grid_centre(S, S, 0.0) == (S - 1) / 2  # the pixel grid
    pts = grid_points_body(n, 4.0, centre=c)
    uv = body_to_pixels(pts, n, 4.0, c)
    assert torch.allclose(pixels_to_body(uv, n, 4.0, c), pts, atol=1e-6)
    assert torch.allclose(body_to_pixels(torch.zeros(2), n, 4.0, c), torch.tensor([c, c]))
    flow = gt_flow(torch.tensor([[3.0, -2.0, 0.0]]), n, 4.0, c)  # a pure shift: same everywhere
    assert torch.allclose(flow[0, 0], torch.full((n, n), 0.5)) and torch.allclose(
        flow[0, 1], torch.full((n, n), -0.75)
    )
    # A rotation turns about the camera, whose cell moves with the centre.
    rot = gt_flow(torch.tensor([[0.0, 0.0, 0.3]]), n, 4.0, c)[0]
    iu = torch.arange(n, dtype=torch.float32)
    still = rot.norm(dim=0) < 1e-5
    assert not still.any() and rot.norm(dim=0).min() < 0.2
    assert abs(float(iu[rot.norm(dim=0).min(0).values.argmin()]) - c) < 0.6


def test_bev_samples_the_feature_cell_that_covers_the_pixel():
    # A feature map whose value is its own (column, row): bilinear sampling returns the
    # feature coordinate at which GroundToBEV looked for each BEV cell.
    W, H, s = 200, 96, 8
    w, h = W // s, H // s
    jj, ii = torch.meshgrid(
        torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij"
    )
    feat = torch.stack((ii, jj), 0)[None]
    K = torch.tensor([[[100.0, 0, (W - 1) / 2], [0, 100.0, (H - 1) / 2], [0, 0, 1]]])
    for o, expect in ((0.0, lambda uv: uv / s), (None, lambda uv: (uv + 0.5) / s - 0.5)):
        proj = GroundToBEV(9, 2.0, min_depth_m=1.0, feature_centre_px=o)
        bev, mask = proj(feat, K, torch.tensor([1.5]), (W, H))
        uv, _ = proj.geometry(K, torch.tensor([1.5]), (W, H))
        want = expect(uv[0])  # (n, n, 2)
        inner = (
            (mask[0, 0] > 0)
            & (want[..., 0] > 0)
            & (want[..., 0] < w - 1)
            & (want[..., 1] > 0)
            & (want[..., 1] < h - 1)
        )
        assert int(inner.sum()) > 5
        got = bev[0].permute(1, 2, 0)
        assert torch.allclose(got[inner], want[inner], atol=1e-4), o
