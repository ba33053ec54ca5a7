"""The network on a tiny configuration: shapes, bad input, checkpoints, one training step."""

from __future__ import annotations

import pytest
import torch

from flownet.checkpoint import (
    build_model_from_checkpoint,
    check_same_config,
    load_checkpoint,
    save_checkpoint,
)
from flownet.config import FlownetConfig, load_flownet_config, tiny_config
from flownet.corr import CorrPyramid, window_lookup
from flownet.data import collate, open_split
from flownet.errors import CheckpointError, FlownetInputError
from flownet.losses import total_loss
from flownet.model import DenseFlowNet, count_parameters
from flownet.update import convex_upsample
from sequences.config import parse_config
from sequences.errors import ConfigError

# The authors' network at the paper's KITTI sizes (their models_kitti.BEV_corr: ResNet18
# encoders, RAFT refine/context/update blocks): the parameters of the modules its forward
# pass calls, counted with forward hooks (torchvision's unused layer3, layer4 and fc, and an
# unused LM damping parameter, left out). docs/flownet.md gives the command.
OFFICIAL_KITTI_FORWARD_PARAMETERS = 29_846_339


def _batch(cfg, n=2, seed=0, noise=0.5):
    ds = open_split("synthetic:2", "train", cfg.model, noise_scale=noise, seed=seed)
    return collate([ds[i] for i in range(n)])


def _loss(model, cfg, b, iters=None):
    out = model(b["ground"], b["K"], b["camera_height_m"], b["satellite"], iters=iters)
    t = cfg.train
    return out, total_loss(
        out,
        b["T_prior_cam"],
        sat_size_px=cfg.model.sat_size_px,
        m_per_px=cfg.model.m_per_px,
        gamma=t.gamma,
        kappa=t.kappa_initial,
        alpha=t.alpha,
        beta=t.beta_initial,
        yaw_loss_per_deg=t.yaw_loss_per_deg,
        corr_ce_weight=t.corr_ce_weight,
    )


def test_presets_load():
    for name in ("kitti", "cpu-small"):
        cfg = load_flownet_config(name)
        assert cfg.name == name
    k = load_flownet_config("kitti").model
    assert (k.ground_width_px, k.ground_height_px, k.sat_size_px, k.grid_cells) == (
        1024,
        256,
        512,
        64,
    )
    assert (k.feature_dim, k.iters, k.m_per_px) == (256, 12, 0.1958)


def test_forward_returns_named_predictions():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = DenseFlowNet(cfg.model)
    b = _batch(cfg)
    out = model(b["ground"], b["K"], b["camera_height_m"], b["satellite"])
    S, n, it = cfg.model.sat_size_px, cfg.model.grid_cells, cfg.model.iters
    assert len(out["flows"]) == it and len(out["confidences"]) == it
    assert out["flows"][-1].shape == (2, 2, S, S)  # the last one is upsampled
    assert out["flows"][0].shape == (2, 2, n, n)
    assert out["poses"].shape == (2, it, 3) and out["poses"].dtype == torch.float64
    assert out["mask"].shape == (2, 1, S, S) and out["mask_cells"].shape == (2, 1, n, n)
    c = out["confidences"][-1]
    assert (c >= 0).all() and (c <= 1).all()


def test_bad_inputs_give_one_clear_line():
    cfg = tiny_config()
    model = DenseFlowNet(cfg.model)
    b = _batch(cfg)
    g, K, h, s = b["ground"], b["K"], b["camera_height_m"], b["satellite"]
    with pytest.raises(FlownetInputError, match="ground image has shape"):
        model(g[:, :, :16], K, h, s)
    with pytest.raises(FlownetInputError, match="ground image has shape"):
        model(g[:, :1], K, h, s)
    with pytest.raises(FlownetInputError, match="satellite patch has shape"):
        model(g, K, h, s[:, :, :32, :32])
    bad = s.clone()
    bad[0, 0, 0, 0] = float("nan")
    with pytest.raises(FlownetInputError, match="satellite contains NaN"):
        model(g, K, h, bad)
    with pytest.raises(FlownetInputError, match="camera_height_m"):
        model(g, K, -h, s)


def test_lookup_matches_bilinear_grid_sample():
    import torch.nn.functional as F

    torch.manual_seed(1)
    vol = torch.randn(5, 1, 9, 11)
    x = torch.rand(5) * 14 - 2
    y = torch.rand(5) * 12 - 2
    r = 2
    got = window_lookup(vol, x, y, r)
    d = torch.arange(-r, r + 1, dtype=torch.float32)
    dy, dx = torch.meshgrid(d, d, indexing="ij")
    gx = (x.view(5, 1, 1) + dx) / (11 - 1) * 2 - 1
    gy = (y.view(5, 1, 1) + dy) / (9 - 1) * 2 - 1
    ref = F.grid_sample(vol, torch.stack((gx, gy), -1), align_corners=True, padding_mode="zeros")
    assert torch.allclose(got, ref.view(5, -1), atol=1e-5)


def test_pyramid_levels_are_pooled_correlations():
    torch.manual_seed(2)
    f1, f2 = torch.randn(1, 4, 4, 4), torch.randn(1, 4, 8, 8)
    pyr = CorrPyramid(f1, f2, levels=3, radius=1)
    assert [p.shape[-1] for p in pyr.pyramid] == [8, 4, 2]
    direct = (
        torch.einsum("c,chw->hw", f1[0, :, 0, 0], torch.nn.functional.avg_pool2d(f2, 2)[0]) / 2.0
    )
    assert torch.allclose(pyr.pyramid[1][0, 0], direct, atol=1e-5)


def test_convex_upsampling_keeps_a_constant_field():
    x = torch.full((1, 2, 3, 3), 1.5)
    up = convex_upsample(x, torch.randn(1, 9 * 16, 3, 3), 4)
    assert up.shape == (1, 2, 12, 12) and torch.allclose(up, torch.full_like(up, 1.5))


def test_checkpoint_round_trip_and_refusals(tmp_path):
    cfg = tiny_config()
    model = DenseFlowNet(cfg.model)
    path = tmp_path / "ck.pt"
    save_checkpoint(path, cfg, model, step=3, epoch=0.5)
    m2, cfg2, state = build_model_from_checkpoint(path)
    assert cfg2 == cfg and state["step"] == 3
    for k, v in model.state_dict().items():
        assert torch.equal(v, m2.state_dict()[k])
    with pytest.raises(CheckpointError, match="refusing to resume under a different config"):
        check_same_config(state, tiny_config(feature_dim=8), path)
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a loadable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    state = torch.load(path, weights_only=True)
    state["version"] = 999
    torch.save(state, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 999"):
        load_checkpoint(tmp_path / "v.pt")


def test_one_training_step_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = DenseFlowNet(cfg.model)
    b = _batch(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    _, before = _loss(model, cfg, b)
    opt.zero_grad()
    before["total"].backward()
    opt.step()
    with torch.no_grad():
        _, after = _loss(model, cfg, b)
    assert float(after["total"]) < float(before["total"].detach())


@pytest.mark.slow
def test_overfitting_two_samples_reaches_sub_cell_error():
    torch.manual_seed(0)
    cfg = tiny_config()
    model = DenseFlowNet(cfg.model)
    b = _batch(cfg, n=2, noise=0.5)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    for _ in range(150):
        out, losses = _loss(model, cfg, b)
        opt.zero_grad()
        losses["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    err = (out["pose"][:, :2].float() - b["T_prior_cam"][:, :2]).norm(dim=1)
    cell = cfg.model.m_per_cell
    start = b["T_prior_cam"][:, :2].norm(dim=1)
    assert (err < cell).all(), (err, start, cell)
    assert (err < 0.5 * start).all()


def test_correlation_initialised_flow_starts_at_the_soft_argmax():
    from flownet.config import model_config_hash

    torch.manual_seed(0)
    cfg = tiny_config(init_flow_from_correlation=True)
    model = DenseFlowNet(cfg.model)
    b = _batch(cfg)
    out = model(b["ground"], b["K"], b["camera_height_m"], b["satellite"], iters=1)
    assert all(torch.isfinite(f).all() for f in out["flows"])
    # An option left at its default does not change the hash (old checkpoints stay valid).
    assert model_config_hash(tiny_config().model) == model_config_hash(
        tiny_config(init_flow_from_correlation=False).model
    )
    assert model_config_hash(cfg.model) != model_config_hash(tiny_config().model)


def test_kitti_preset_is_the_official_network_by_parameter_count():
    model = DenseFlowNet(load_flownet_config("kitti").model)
    n = count_parameters(model)
    assert abs(n - OFFICIAL_KITTI_FORWARD_PARAMETERS) <= 0.02 * OFFICIAL_KITTI_FORWARD_PARAMETERS
    text = DenseFlowNet(load_flownet_config("kitti-paper-text").model)
    assert count_parameters(text) < 0.6 * n  # the paper's text: one light residual block


BLOCK_OPTIONS = {
    "raft-refine": dict(refine_block="raft", refine_res_blocks=2),
    "no-residual": dict(refine_res_blocks=0),
    "sep-gru": dict(gru="sep1x5"),
    "encoder-tail": dict(encoder_tail_blocks=2),
    "widths": dict(
        motion_corr_dims=(24, 12), motion_flow_dims=(8, 4), flow_head_dim=24, conf_head_dims=(24, 8)
    ),
    "official-like": dict(
        refine_block="raft",
        refine_res_blocks=6,
        encoder_tail_blocks=2,
        gru="sep1x5",
        motion_corr_dims=(32, 24),
        motion_flow_dims=(16, 8),
        flow_head_dim=32,
        conf_head_dims=(32, 8),
        upsample_every_iter=True,
        pose_from_full_res=True,
    ),
}


@pytest.fixture(scope="module")
def tiny_batch_and_shapes():
    """One tiny batch and the light network's parameter shapes, shared by the option tests."""
    light = DenseFlowNet(tiny_config().model)
    return _batch(tiny_config()), {k: v.shape for k, v in light.state_dict().items()}


@pytest.mark.parametrize("name", sorted(BLOCK_OPTIONS))
def test_each_block_option_builds_and_trains(name, tiny_batch_and_shapes):
    b, light = tiny_batch_and_shapes
    torch.manual_seed(0)
    cfg = tiny_config(**BLOCK_OPTIONS[name])
    model = DenseFlowNet(cfg.model)
    # the option took effect: other parameters than the light network's
    assert {k: v.shape for k, v in model.state_dict().items()} != light
    out, losses = _loss(model, cfg, b)
    S, it = cfg.model.sat_size_px, cfg.model.iters
    assert len(out["flows"]) == it and out["flows"][-1].shape == (2, 2, S, S)
    assert torch.isfinite(out["pose"]).all() and torch.isfinite(losses["total"])
    losses["total"].backward()
    grads = [p.grad for p in model.update.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


def test_block_options_are_typed_and_strict():
    k = load_flownet_config("kitti").model
    assert (k.refine_block, k.gru, k.encoder_tail_blocks) == ("raft", "sep1x5", 2)
    assert k.motion_corr_dims == (256, 192) and k.conf_head_widths == (256, 64)
    small = load_flownet_config("cpu-small").model
    assert small.motion_corr_widths == (96, 48) and small.flow_head_width == 48
    base = load_flownet_config("kitti").model_dump(mode="json")
    for key, value in (("gru", "lstm"), ("conf_head_dims", [0]), ("refine_block", "big")):
        data = {**base, "model": {**base["model"], key: value}}
        with pytest.raises(ConfigError, match=key):
            parse_config(data, FlownetConfig, source="kitti.yaml")


def test_inference_solves_the_pose_only_at_the_last_iteration(tiny_batch_and_shapes):
    b, _ = tiny_batch_and_shapes
    torch.manual_seed(0)
    cfg = tiny_config(upsample_every_iter=True, pose_from_full_res=True, gru="sep1x5")
    model = DenseFlowNet(cfg.model).eval()
    args = (b["ground"], b["K"], b["camera_height_m"], b["satellite"])
    solves = []
    solve = model.solve_pose
    model.solve_pose = lambda *a: solves.append(1) or solve(*a)
    with torch.no_grad():
        last = model(*args)
        n_last = len(solves)
        every = model(*args, every_iteration=True)
    it = cfg.model.iters
    assert n_last == 1 and len(solves) == 1 + it
    assert last["poses"].shape == (2, 1, 3) and every["poses"].shape == (2, it, 3)
    assert len(last["flows"]) == len(last["confidences"]) == 1 and len(every["flows"]) == it
    for key in ("pose", "cov_raw", "n_eff", "weight_sum", "confidence_cells"):
        assert torch.equal(last[key], every[key]), key
    assert torch.equal(last["poses"][:, -1], every["poses"][:, -1])
    assert torch.equal(last["pose_valid"][:, -1], every["pose_valid"][:, -1])
    assert torch.equal(last["flows"][-1], every["flows"][-1])
    model.train()  # training (the loss reads every iteration) makes them all
    assert model(*args)["poses"].shape == (2, it, 3)


def test_separable_gru_convolves_the_context_once_with_the_same_result():
    from flownet.update import SepConvGRU

    torch.manual_seed(3)
    gru = SepConvGRU(8, 6, 5)
    h, ctx, motion = torch.randn(2, 8, 7, 9), torch.randn(2, 6, 7, 9), torch.randn(2, 5, 7, 9)

    def step(convzr, convq, h):  # RAFT's gate equations on the whole input
        x = torch.cat((ctx, motion), 1)
        z, r = torch.sigmoid(convzr(torch.cat((h, x), 1))).chunk(2, dim=1)
        q = torch.tanh(convq(torch.cat((r * h, x), 1)))
        return (1 - z) * h + z * q

    ref = step(gru.convzr2, gru.convq2, step(gru.convzr1, gru.convq1, h))
    assert torch.allclose(gru(h, gru.prepare(ctx), motion), ref, atol=1e-5)
