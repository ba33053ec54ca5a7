"""Panorama front end: ground-to-BEV for north-aligned equirectangular panoramas, the heading
search for unknown orientation, and the paper's tables."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from flownet.bev import (
    GroundToBEV,
    grid_points_body,
    project_ground_points_panorama,
    sample_panorama,
)
from flownet.config import ModelConfig, model_config_hash, tiny_config
from flownet.evaluate import (
    eval_runs,
    heading_search,
    hypothesis_rolls,
    roll_columns,
    roll_to_yaw_rad,
)
from flownet.gt_flow import body_to_pixels, transform_points_2d
from flownet.inference import matched_correlation
from flownet.metrics import format_paper_table, summary_table
from flownet.model import DenseFlowNet

W, H = 64, 32


def _uv(fwd, left, h=2.0):
    pts = torch.tensor([[[fwd, left]]], dtype=torch.float64)
    uv, r = project_ground_points_panorama(pts, (W, H), torch.tensor([h], dtype=torch.float64))
    return uv[0, 0, 0].numpy(), float(r[0, 0, 0])


def test_known_ground_points_map_to_the_right_pixels():
    c = (W - 1) / 2
    dep = math.atan2(2.0, 10.0)
    # straight ahead (north, when north-aligned): the centre column, below the horizon
    np.testing.assert_allclose(_uv(10.0, 0.0)[0], [c, (H - 1) / 2 + dep * H / math.pi])
    # to the right (east): a quarter turn clockwise; to the left: a quarter turn back
    np.testing.assert_allclose(_uv(0.0, -10.0)[0][0], c + W / 4)
    np.testing.assert_allclose(_uv(0.0, 10.0)[0][0], c - W / 4)
    # 45 deg right, 20 m away
    uv, r = _uv(20 / math.sqrt(2), -20 / math.sqrt(2))
    assert r == pytest.approx(20.0)
    np.testing.assert_allclose(uv, [c + W / 8, (H - 1) / 2 + math.atan2(2, 20) * H / math.pi])


def test_projection_agrees_with_the_synthetic_renderer():
    """The renderer's own column bearings and slope-to-row map give the same pixels."""
    from sequences.synth.camera import Camera, _rays, _row_from_slope

    cam = Camera("panorama", W, H, 1.65, None)
    rays = _rays(cam)
    pts = grid_points_body(9, 3.0, dtype=torch.float64)
    uv, r = project_ground_points_panorama(pts, (W, H), torch.tensor([1.65], dtype=torch.float64))
    uv, r = uv[0].numpy(), r[0].numpy()
    f, l = pts[..., 0].numpy(), pts[..., 1].numpy()
    ok = r > 0.5
    # renderer: column u looks at bearing (u + 0.5) / W * 2 pi - pi (clockwise from north)
    bearing = (uv[..., 0] + 0.5) / W * 2 * np.pi - np.pi
    expect = np.arctan2(-l, f)
    d = np.angle(np.exp(1j * (bearing - expect)))
    assert np.abs(d[ok]).max() < 1e-9
    # renderer: a ray of slope Q = -h / r (ground hit at range r) is row _row_from_slope(Q)
    Q = (-1.65 / r[ok]).astype(np.float32)[None, :]
    rows = _row_from_slope(cam, rays, Q)[0]
    np.testing.assert_allclose(uv[..., 1][ok], rows, atol=1e-4)


def test_mask_below_horizon_beyond_min_depth():
    proj = GroundToBEV(9, 1.0, min_depth_m=1.5, camera_model="panorama")
    K = torch.eye(3)[None]
    _, mask = proj.geometry(K, torch.tensor([1.65]), (W, H))
    m = mask[0, 0].numpy()
    pts = grid_points_body(9, 1.0).numpy()
    r = np.hypot(pts[..., 0], pts[..., 1])
    assert np.array_equal(m > 0, r > 1.5)  # all around: behind the camera too
    assert m[4, 4] == 0 and m[0, 4] == 1 and m[8, 4] == 1  # camera cell; ahead; behind
    # a camera below the ground sees no ground
    _, under = proj.geometry(K, torch.tensor([-1.0]), (W, H))
    assert float(under.sum()) == 0.0
    with pytest.raises(ValueError, match="camera_model"):
        GroundToBEV(9, 1.0, 1.0, camera_model="fisheye")


def test_sampling_wraps_around_the_seam():
    feat = torch.arange(W, dtype=torch.float64).view(1, 1, 1, W).expand(1, 1, H, W).contiguous()
    uv = torch.tensor(
        [[[[W - 0.5, 20.0], [-0.5, 20.0], [W - 0.75, 20.0], [3.0, 20.0]]]], dtype=torch.float64
    )
    out = sample_panorama(feat, uv, (W, H))[0, 0, 0].numpy()
    # half-way between the last column (W-1) and the first (0); a quarter of the way; inside
    np.testing.assert_allclose(out, [(W - 1) / 2, (W - 1) / 2, 0.75 * (W - 1), 3.0])
    # at stride 8 (features of W/8 columns) the seam blends too
    f8 = torch.tensor([10.0, 0, 0, 0, 0, 0, 0, 30.0], dtype=torch.float64).view(1, 1, 1, 8)
    seam = sample_panorama(f8.expand(1, 1, 4, 8), uv[:, :, :1], (W, H))
    assert float(seam) == pytest.approx(20.0)


def test_rolling_the_panorama_rotates_the_bev():
    """Rolled right by W/4 columns, the camera's heading turns 90 deg counter-clockwise: the
    BEV of the rolled image at (f, l) is the original's at (-l, f)."""
    n = 9
    proj = GroundToBEV(n, 2.0, min_depth_m=0.5, camera_model="panorama")
    g = torch.Generator().manual_seed(0)
    img = torch.rand(1, 3, H, W, generator=g, dtype=torch.float64)
    K, h = torch.eye(3, dtype=torch.float64)[None], torch.tensor([1.65], dtype=torch.float64)
    bev0, m0 = proj(img, K, h, (W, H))
    bev1, m1 = proj(torch.roll(img, W // 4, dims=-1), K, h, (W, H))
    assert roll_to_yaw_rad(W // 4, W) == pytest.approx(math.pi / 2)
    for v in range(n):
        for u in range(n):
            if m1[0, 0, v, u] > 0:  # new[v, u] = old[n - 1 - u, v]
                torch.testing.assert_close(bev1[0, :, v, u], bev0[0, :, n - 1 - u, v])
    assert torch.equal(m0, m1)


def test_panorama_network_runs_and_pinhole_hash_is_unchanged():
    cfg = tiny_config(camera_model="panorama", ground_width_px=64, ground_height_px=32).model
    torch.manual_seed(0)
    net = DenseFlowNet(cfg).eval()
    out = net(
        torch.rand(2, 3, 32, 64),
        torch.eye(3).expand(2, 3, 3),
        torch.full((2,), 1.65),
        torch.rand(2, 3, 64, 64),
    )
    assert out["pose"].shape == (2, 3) and out["mask_cells"].shape == (2, 1, 8, 8)
    assert float(out["mask_cells"].mean()) > 0.9  # a panorama sees all around
    pin = tiny_config().model
    explicit = ModelConfig(**{**pin.model_dump(), "camera_model": "pinhole"})
    assert model_config_hash(explicit) == model_config_hash(pin)
    assert model_config_hash(cfg) != model_config_hash(
        ModelConfig(**{**cfg.model_dump(), "camera_model": "pinhole"})
    )


# ---------------------------------------------------------------------- heading search
class _FakeNet:
    """Reads the heading from a bright column marking the camera's yaw relative to the prior:
    like a network, it answers well only within +-30 deg of the aligned heading."""

    def __call__(self, ground, K, h, sat, iters=None):
        B, _, _, w = ground.shape
        col = ground[:, 0, 0, :].argmax(-1).to(torch.float64)
        # the marked column is where the prior's forward axis appears: theta clockwise of the
        # centre column when the camera has turned theta counter-clockwise from the prior
        yaw = 2 * math.pi * (col - (w - 1) / 2) / w
        near = yaw.abs() < math.radians(30)
        pose = torch.stack(
            [
                torch.full((B,), 3.0, dtype=torch.float64),
                torch.full((B,), -2.0, dtype=torch.float64),
                torch.where(near, yaw, torch.zeros_like(yaw)),
            ],
            -1,
        )
        score = torch.where(near, 1.0 - yaw.abs(), torch.full_like(yaw, 0.1))
        n = 4
        return {
            "pose": pose,
            "pose_valid": torch.ones(B, 1, dtype=torch.bool),
            "cov_raw": torch.eye(3, dtype=torch.float64).expand(B, 3, 3).clone(),
            "n_eff": torch.ones(B, dtype=torch.float64),
            "confidence_cells": score.view(B, 1, 1, 1).expand(B, 1, n, n).float(),
            "mask_cells": torch.ones(B, 1, n, n),
        }


def test_heading_search_recovers_the_yaw_over_the_full_circle():
    Wp = 72
    assert hypothesis_rolls(Wp, 8) == [0, -9, -18, -27, -36, -45, -54, -63]
    yaws_deg = [0.0, 100.0, -170.0, 175.0, -45.0]
    ground = torch.zeros(len(yaws_deg), 3, 8, Wp)
    for i, y in enumerate(yaws_deg):
        # camera turned y deg ccw: the prior's forward axis appears y deg to the right
        ground[i, 0, :, round((Wp - 1) / 2 + y / 360 * Wp) % Wp] = 1.0
    args = (ground, torch.eye(3).expand(5, 3, 3), torch.ones(5), torch.zeros(5, 3, 8, 8))
    res = heading_search(_FakeNet(), *args, n_hypotheses=8, select="score")
    # without the refinement pass: the chosen hypothesis's own answer, the same here (the fake
    # answers exactly within its range)
    plain = heading_search(_FakeNet(), *args, n_hypotheses=8, select="score", refine=0)
    np.testing.assert_allclose(plain["pose"], plain["pose_search"])
    np.testing.assert_allclose(res["pose_search"], plain["pose"])
    got = np.degrees(res["pose"][:, 2])
    err = np.abs((got - np.array(yaws_deg) + 180) % 360 - 180)
    assert err.max() <= 360 / Wp / 2 + 1e-6  # within half a column (rounding of the marker)
    np.testing.assert_allclose(res["pose"][:, :2], [[3.0, -2.0]] * 5)  # position unchanged
    # the chosen hypothesis is the one whose roll brought the heading nearest to aligned
    expect = [round((y % 360) / 45) % 8 for y in yaws_deg]
    assert list(res["best"]) == expect
    assert res["scores"].shape == (5, 8) and res["yaws_rad"].shape == (5, 8)
    with pytest.raises(ValueError):
        hypothesis_rolls(Wp, 0)


def test_heading_search_on_the_real_network_shapes():
    cfg = tiny_config(camera_model="panorama", ground_width_px=64, ground_height_px=32).model
    torch.manual_seed(1)
    net = DenseFlowNet(cfg).eval()
    res = heading_search(
        net,
        torch.rand(2, 3, 32, 64),
        torch.eye(3).expand(2, 3, 3),
        torch.full((2,), 1.65),
        torch.rand(2, 3, 64, 64),
        n_hypotheses=4,
        refine=0,
    )
    assert res["pose"].shape == (2, 3) and res["best"].shape == (2,)
    k = res["best"]
    np.testing.assert_allclose(res["pose"][:, 2], res["yaws_rad"][np.arange(2), k])
    np.testing.assert_array_equal(k, np.argmax(res["merits"], 1))
    # refined: the answer comes from one of the 2 best hypotheses, re-run aligned to it
    ref = heading_search(
        net,
        torch.rand(2, 3, 32, 64),
        torch.eye(3).expand(2, 3, 3),
        torch.full((2,), 1.65),
        torch.rand(2, 3, 64, 64),
        n_hypotheses=4,
        refine=2,
    )
    top2 = np.argsort(-ref["merits"], 1)[:, :2]
    assert all(ref["best"][i] in top2[i] for i in range(2))
    assert ref["pose"].shape == (2, 3) and np.isfinite(ref["pose"]).all()
    with pytest.raises(ValueError, match="select"):
        heading_search(
            net,
            torch.rand(1, 3, 32, 64),
            torch.eye(3)[None],
            torch.ones(1),
            torch.rand(1, 3, 64, 64),
            n_hypotheses=2,
            select="bogus",
        )


def test_roll_columns_rolls_each_frame_by_its_own_amount():
    x = torch.rand(3, 2, 4, 10)
    out = roll_columns(x, [0, 3, -4])
    for b, r in enumerate([0, 3, -4]):
        torch.testing.assert_close(out[b], torch.roll(x[b], r, dims=-1))


def test_matched_correlation_prefers_the_pose_whose_matches_the_volume_peaks_at():
    cfg = tiny_config().model
    n, m, c = cfg.grid_cells, cfg.m_per_cell, cfg.grid_centre_cells
    T_true = torch.tensor([[1.5 * m, -0.7 * m, 0.15]])
    p = grid_points_body(n, m, None, torch.float32, c)
    uv = body_to_pixels(transform_points_2d(T_true, p), n, m, c).reshape(-1, 2)  # (n*n, 2)
    jj, ii = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="xy")
    d2 = (jj.reshape(1, n, n) - uv[:, 0, None, None]) ** 2 + (
        ii.reshape(1, n, n) - uv[:, 1, None, None]
    ) ** 2
    volume = torch.exp(-d2 / 2.0).reshape(n * n, 1, n, n)  # each cell's match peaks at uv
    mask = torch.ones(1, 1, n, n)
    mask[..., : n // 4, :] = 0.0  # unseen cells do not count

    def score(T):
        return matched_correlation({"pose": T, "corr0": volume, "mask_cells": mask}, cfg)[0]

    s_true = score(T_true)
    assert s_true > 0.6  # bilinear samples of a unit peak, seen cells inside the patch
    assert score(T_true + torch.tensor([[2.0 * m, 0.0, 0.0]])) < 0.5 * s_true
    assert score(T_true + torch.tensor([[0.0, 0.0, 0.5]])) < 0.7 * s_true


def test_eval_runs_bookkeeping():
    runs = eval_runs("cross-test", "both", 8, 180.0, "panorama")
    assert [r["name"] for r in runs] == ["cross-test aligned", "cross-test unknown"]
    assert runs[0]["heading_hypotheses"] == 0 and runs[1]["rotation_range_deg"] == 180.0
    assert [r["name"] for r in eval_runs("test1,test2", "aligned", 8, 180.0, "pinhole")] == [
        "test1",
        "test2",
    ]
    from sequences.errors import ConfigError

    with pytest.raises(ConfigError, match="panorama"):
        eval_runs("test2", "unknown", 8, 180.0, "pinhole")


# ---------------------------------------------------------------------- the paper's tables
def _row(scale):
    rng = np.random.default_rng(0)
    e = {k: rng.random(20) * scale for k in ("location_m", "lateral_m", "longitudinal_m")}
    e["yaw_deg"] = rng.random(20) * scale
    return summary_table(e)


def test_paper_tables_have_the_papers_columns():
    kitti = format_paper_table("kitti", {"test1": _row(2), "test2": _row(4)})
    assert "Table 1" in kitti and "lat@1" in kitti and "lon@5" in kitti and "yaw@3" in kitti
    assert "| test2 | 20 |" in kitti
    ford = format_paper_table("ford", {"log1-test": _row(2), "log2-test": _row(3)})
    assert "Table 2" in ford and "log2-test" in ford and "lat@3" in ford
    vig = format_paper_table(
        "vigor", {"cross-test aligned": _row(2), "cross-test unknown": _row(3)}
    )
    lines = vig.splitlines()
    assert "mean m" in lines[2] and "yaw median deg" in lines[2] and "lat@1" not in vig
    aligned = next(x for x in lines if x.startswith("| cross-test aligned"))
    unknown = next(x for x in lines if x.startswith("| cross-test unknown"))
    assert aligned.rstrip(" |").endswith("| -") and "-" not in unknown.split("|")[-2]
    r = _row(2)
    assert f"{r['location_median_m']:.2f}" in aligned
    ox = format_paper_table("oxford", {"test1": _row(1), "test3": _row(5)})
    head, _, vals = ox.splitlines()[2:5]
    assert head.count("mean m") == 3 and vals.split("|")[3].strip() == "-"  # test2 missing
    assert vals.split("|")[1].strip() == f"{_row(1)['location_mean_m']:.2f}"
    with pytest.raises(ValueError, match="no paper table"):
        format_paper_table("cityscapes", {})


@pytest.mark.slow
def test_eval_on_a_vigor_folder_runs_the_shipped_panorama_weights(tmp_path, capsys):
    """``satfuse eval --data VIGOR_ROOT --split same-test`` without ``--checkpoint``: the
    shipped panorama weights are found for the panorama data set and run on it."""
    import cv2

    from flownet.checkpoint import shipped_checkpoint
    from fusion.cli import main
    from sequences.datasets.layout import dataset_camera_model
    from tests.test_dataset_readers import _write_vigor

    root = _write_vigor(tmp_path / "VIGOR")
    rng = np.random.default_rng(0)
    for p in root.rglob("*.png"):  # images of the layout's real sizes (1:2 panoramas, 640 px tiles)
        shape = (32, 64, 3) if "panorama" in p.parts else (640, 640, 3)
        cv2.imwrite(str(p), rng.integers(0, 255, shape, dtype=np.uint8))
    assert dataset_camera_model(root) == "panorama"
    rc = main(["eval", "--data", str(root), "--split", "same-test", "--limit", "2",
               "--calibrate-on", "", "--batch-size", "2", "--threads", "1"])  # fmt: skip
    out = capsys.readouterr()
    assert rc == 0
    assert str(shipped_checkpoint("panorama")) in out.err
    assert "same-test aligned" in out.out  # the paper's Table 3 row
