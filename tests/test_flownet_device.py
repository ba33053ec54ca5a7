"""Device and precision: resolution, one-line refusals, autocast around the network with the
correlation and pose solve kept wide, checkpoints that open anywhere, bf16 training on the CPU."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch
import yaml

import flownet.device as fd
from flownet.checkpoint import (
    build_model_from_checkpoint,
    load_checkpoint,
    load_model,
    save_checkpoint,
)
from flownet.config import config_hash, tiny_config
from flownet.corr import CorrPyramid, all_pairs_correlation
from flownet.data import collate, open_split
from flownet.device import DeviceError, OnDevice, autocast, check_precision, resolve_device
from flownet.inference import predict
from flownet.model import DenseFlowNet
from flownet.procrustes import weighted_procrustes_2d
from flownet.train import StepBatches, train
from fusion.cli import main
from sequences.errors import ConfigError

CPU = torch.device("cpu")


@pytest.fixture
def no_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


@pytest.fixture
def bf16_cpu(monkeypatch):
    """A CPU with native bfloat16 (this one may emulate it: same numbers, slower)."""
    monkeypatch.setattr(fd, "cpu_has_bf16", lambda: True)


def _tiny_checkpoint(path, seed=0):
    torch.manual_seed(seed)
    cfg = tiny_config()
    model = DenseFlowNet(cfg.model)
    save_checkpoint(path, cfg, model, torch.optim.Adam(model.parameters()), step=1)
    return cfg, model


def test_device_names_resolve_and_a_missing_gpu_is_one_line(no_cuda, monkeypatch):
    assert resolve_device("auto") == CPU
    assert resolve_device(None) == CPU
    assert resolve_device("CPU") == CPU
    for name in ("cuda", "cuda:1"):
        with pytest.raises(DeviceError, match=f"--device {name}: CUDA is not available"):
            resolve_device(name)
    with pytest.raises(DeviceError, match="unknown device 'tpu'"):
        resolve_device("tpu")
    with pytest.raises(DeviceError, match="unknown device 'cuda:x'"):
        resolve_device("cuda:x")
    # a machine with one GPU
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("auto") == torch.device("cuda", 0)
    assert resolve_device("cuda") == torch.device("cuda", 0)
    with pytest.raises(DeviceError, match=r"has 1 GPU\(s\) \(cuda:0..0\)"):
        resolve_device("cuda:2")


def test_precisions_the_device_lacks_are_one_line(monkeypatch):
    monkeypatch.setattr(fd, "cpu_has_bf16", lambda: False)
    assert check_precision("fp32", CPU) is None
    with pytest.raises(DeviceError, match="fp16 runs on GPUs only"):
        check_precision("fp16", CPU)
    with pytest.raises(DeviceError, match="this CPU has no native bfloat16"):
        check_precision("bf16", CPU)
    with pytest.raises(DeviceError, match="unknown precision 'fp8'"):
        check_precision("fp8", CPU)
    monkeypatch.setattr(fd, "cpu_has_bf16", lambda: True)
    assert check_precision("bf16", CPU) is torch.bfloat16
    # a GPU before Ampere
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: False)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda *a: "Tesla V100")
    with pytest.raises(DeviceError, match="Tesla V100 has no bfloat16"):
        check_precision("bf16", torch.device("cuda", 0))
    assert check_precision("fp16", torch.device("cuda", 0)) is torch.float16


@pytest.mark.parametrize(
    "argv",
    [
        ["localize", "--drive", "nowhere", "--device", "cuda"],
        ["eval", "--checkpoint", "missing.pt", "--data", "synthetic", "--device", "cuda:0"],
        ["eval", "--checkpoint", "missing.pt", "--data", "synthetic", "--precision", "fp16"],
        ["localize", "--drive", "nowhere", "--precision", "bf16"],
    ],
)
def test_the_commands_refuse_a_device_in_one_line(no_cuda, argv, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(fd, "cpu_has_bf16", lambda: False)
    ckpt = tmp_path / "ck.pt"
    _tiny_checkpoint(ckpt)
    argv = [str(ckpt) if a == "missing.pt" else a for a in argv]
    if argv[0] == "localize":
        argv += ["--checkpoint", str(ckpt)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    why = ("CUDA is not available", "fp16 runs on GPUs only", "no native bfloat16")
    assert len(err) == 1 and any(w in err[0] for w in why), err


def test_train_refuses_a_missing_gpu_and_an_uneven_world(no_cuda, tmp_path, capsys, monkeypatch):
    cfg = tiny_config()
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    argv = ["train", "--config", str(path), "--data", "synthetic:1", "--out", str(tmp_path / "r")]
    assert main([*argv, "--device", "cuda"]) == 2
    assert "CUDA is not available" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    # torchrun with 3 processes for a batch of 2: refused before any process group
    monkeypatch.setenv("WORLD_SIZE", "3")
    monkeypatch.setenv("RANK", "0")
    with pytest.raises(ConfigError, match="batch_size 2 is not divisible by the 3 processes"):
        train(cfg, "synthetic:1", tmp_path / "r", max_steps=1, progress=False)


def test_correlation_lookup_and_soft_argmax_stay_float32_under_autocast(bf16_cpu):
    torch.manual_seed(0)
    f1, f2 = torch.randn(1, 32, 6, 6), torch.randn(1, 32, 6, 6)
    coords = torch.rand(1, 2, 6, 6) * 5
    cells = torch.stack(torch.meshgrid(torch.arange(6.0), torch.arange(6.0), indexing="xy"), -1)
    cells = cells.reshape(-1, 2)
    plain = CorrPyramid(f1, f2, 2, 2)
    with autocast(CPU, "bf16"):
        assert torch.mm(f1[0, :, 0], f1[0, :, 0].t()).dtype == torch.bfloat16  # autocast is on
        corr = all_pairs_correlation(f1, f2)
        pyr = CorrPyramid(f1, f2, 2, 2)
        looked, soft = pyr(coords), pyr.soft_argmax(cells)
        p = torch.randn(1, 20, 2)
        res = weighted_procrustes_2d(p, p + 1.0, torch.ones(1, 20))
    assert corr.dtype == looked.dtype == soft.dtype == torch.float32
    torch.testing.assert_close(corr, all_pairs_correlation(f1, f2))
    torch.testing.assert_close(looked, plain(coords))
    torch.testing.assert_close(soft, plain.soft_argmax(cells))
    assert res.pose.dtype == torch.float64
    torch.testing.assert_close(res.pose[0], torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64))


def test_bf16_inference_is_close_to_fp32_and_comes_back_as_float32(bf16_cpu, tmp_path):
    cfg, _ = _tiny_checkpoint(tmp_path / "ck.pt")
    m32 = load_model(tmp_path / "ck.pt", device="cpu")
    m16 = load_model(tmp_path / "ck.pt", device="cpu", precision="bf16")
    assert isinstance(m16, OnDevice) and m16.device == CPU and m16.cfg == cfg.model
    ds = open_split("synthetic:1", "val", cfg.model)
    b = collate([ds[i] for i in range(2)])
    args = (b["ground"], b["K"], b["camera_height_m"], b["satellite"])
    with torch.no_grad():
        out16 = m16(*args)
    assert out16["confidence_cells"].dtype == torch.float32  # widened for numpy
    p32 = predict(m32, *args, b["m_per_px"])
    p16 = predict(m16, *args, b["m_per_px"])
    a = np.stack([p.T_prior_cam for p in p32])
    c = np.stack([p.T_prior_cam for p in p16])
    assert not np.array_equal(a, c)  # bf16 did run
    np.testing.assert_allclose(c[:, :2], a[:, :2], atol=0.5)  # metres
    np.testing.assert_allclose(c[:, 2], a[:, 2], atol=np.radians(1.0))
    # setting cfg reaches the wrapped network (inference ablations switch its flags)
    m16.cfg = m16.cfg.model_copy(update={"use_confidence": False})
    assert m16.net.cfg.use_confidence is False


@pytest.mark.slow
def test_bf16_training_steps_are_finite_and_move_the_weights(bf16_cpu, tmp_path):
    cfg = tiny_config()
    res = train(cfg, "synthetic:2", tmp_path / "bf16", max_steps=2, threads=1, progress=False,
                device="cpu", precision="bf16")  # fmt: skip
    assert res["precision"] == "bf16" and res["device"] == "cpu" and res["step"] == 2
    assert math.isfinite(float(res["last"]["loss"]))
    torch.manual_seed(cfg.train.seed)  # train seeds the same way before building the network
    initial = DenseFlowNet(cfg.model).state_dict()
    trained = load_checkpoint(tmp_path / "bf16" / "checkpoint.pt")["model"]
    moved = [k for k in initial if initial[k].is_floating_point()
             and not torch.equal(initial[k], trained[k])]  # fmt: skip
    assert len(moved) > len(initial) // 2
    assert all(v.dtype != torch.bfloat16 for v in trained.values())  # weights stay float32


def test_a_checkpoint_written_on_a_gpu_opens_on_the_cpu(tmp_path, no_cuda, monkeypatch):
    """Storages tagged ``cuda:0`` (what torch.save records on a GPU) load through
    map_location, still with weights_only."""
    cfg, model = _tiny_checkpoint(tmp_path / "cpu.pt")
    state = torch.load(tmp_path / "cpu.pt", weights_only=True)
    registry = torch.serialization._package_registry
    monkeypatch.setattr(
        torch.serialization,
        "_package_registry",
        [(0, lambda storage: "cuda:0", registry[0][2]), *registry],
    )
    buf = io.BytesIO()
    torch.save(state, buf)
    monkeypatch.setattr(torch.serialization, "_package_registry", registry)
    gpu_path = tmp_path / "gpu.pt"
    gpu_path.write_bytes(buf.getvalue())
    with pytest.raises(RuntimeError, match="CUDA"):  # the file really names a GPU
        torch.load(gpu_path, weights_only=True)
    loaded = load_model(gpu_path, device="auto")
    assert loaded.device == CPU
    for k, v in model.state_dict().items():
        torch.testing.assert_close(loaded.net.state_dict()[k], v)
    # weights_only stays: a pickled object is refused in one line
    import pickle

    (tmp_path / "evil.pt").write_bytes(
        pickle.dumps({"format": "satfuse-flownet", "x": object}, protocol=2)
    )
    with pytest.raises(Exception, match="not a loadable checkpoint"):
        load_checkpoint(tmp_path / "evil.pt")


def test_weights_saved_from_a_ddp_wrapper_load(tmp_path):
    cfg, model = _tiny_checkpoint(tmp_path / "ck.pt")
    state = torch.load(tmp_path / "ck.pt", weights_only=True)
    state["model"] = {f"module.{k}": v for k, v in state["model"].items()}
    torch.save(state, tmp_path / "ddp.pt")
    m, _, _ = build_model_from_checkpoint(tmp_path / "ddp.pt")
    torch.testing.assert_close(m.state_dict(), model.state_dict())


@pytest.mark.slow
def test_loader_settings_do_not_change_the_batches_or_the_config_hash(tmp_path):
    cfg = tiny_config()
    more = cfg.model_copy(
        update={"train": cfg.train.model_copy(update={"num_workers": 2, "prefetch_factor": 4})}
    )
    assert config_hash(more) == config_hash(cfg)  # a run resumes with other loader settings
    a = train(cfg, "synthetic:2", tmp_path / "a", max_steps=2, threads=1, progress=False)
    b = train(cfg, "synthetic:2", tmp_path / "b", max_steps=2, threads=1, progress=False,
              loader={"num_workers": 1, "persistent_workers": False})  # fmt: skip
    assert a["parameters_sha256"] == b["parameters_sha256"]
    # each of two processes takes its half of the one-process batch of every step
    ds = open_split("synthetic:2", "train", cfg.model)
    one = StepBatches(ds, cfg, 4, rank=0, world=1)
    halves = [StepBatches(ds, cfg, 4, rank=r, world=2) for r in (0, 1)]
    for step in (0, 5):
        both = np.concatenate([h.items(step) for h in halves])
        assert sorted(both) == sorted(one.items(step)) and len(both) == cfg.train.batch_size
