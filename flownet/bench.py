"""Speed and memory of the network at inference and in training, and of the data loader.

``bench_config("cpu-small")`` times forward passes with random inputs in a fresh
subprocess (so peak memory is the process's own): milliseconds per frame p50/p95 and the
peak resident set size (on a GPU also the peak GPU memory). Random weights time the same as
trained ones. ``refine="cpu-small-fine"`` times the two stages together
(flownet/two_stage.py: the refinement reuses the first stage's ground features; cutting its
patch, a few milliseconds of OpenCV, is not included). ``device``/``precision``/``batch``:
flownet/device.py; a GPU's time is taken after it finished (synchronised).

:func:`measure_training` times training steps (forward, loss, backward, optimizer) on one
batch held on the device; :func:`bench_loader` the pairs per second the training's own batch
pipeline (flownet/train.py, ``StepBatches``) delivers with N workers, beside the pairs per
second a training step consumes, so a user sees which of the two is the bottleneck.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

import numpy as np
import torch

from .config import FlownetConfig, load_flownet_config
from .device import autocast, grad_scaler, move, resolve, widen
from .model import DenseFlowNet


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _peak_gpu_mb(device: torch.device) -> float | None:
    return torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None


def _inputs(mc, batch: int, device: torch.device):
    """Random images and a KITTI-like camera (41 deg half field of view), on ``device``."""
    g = torch.rand(batch, 3, mc.ground_height_px, mc.ground_width_px)
    s = torch.rand(batch, 3, mc.sat_size_px, mc.sat_size_px)
    f = mc.ground_width_px / 2 / np.tan(np.radians(41.0))
    K = torch.tensor(
        [[f, 0, mc.ground_width_px / 2], [0, f, mc.ground_height_px / 2], [0, 0, 1]],
        dtype=torch.float32,
    ).expand(batch, 3, 3)
    h = torch.full((batch,), 1.65)
    return move((g, K.contiguous(), h, s), device)


def _measure(
    name: str,
    threads: int,
    repeats: int,
    warmup: int,
    iters: int | None,
    refine: str | None = None,
    device: str = "cpu",
    precision: str = "fp32",
    batch: int = 1,
) -> dict:
    torch.set_num_threads(threads)
    dev = resolve(device, precision)
    cfg = load_flownet_config(name)
    mc = cfg.model
    torch.manual_seed(0)
    model = DenseFlowNet(mc).eval().to(dev)
    fine = None
    if refine is not None:
        fc = load_flownet_config(refine).model
        fine = DenseFlowNet(fc).eval().to(dev)
        fine.freeze_ground_encoder()
        s2 = torch.rand(batch, 3, fc.sat_size_px, fc.sat_size_px, device=dev)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    g, K, h, s = _inputs(mc, batch, dev)
    times = []
    with torch.inference_mode(), autocast(dev, precision):
        for i in range(warmup + repeats):
            _sync(dev)
            t = time.perf_counter()
            out = model(g, K, h, s, iters=iters)
            if fine is not None:
                fine(g, K, h, s2, ground_features=out["ground_features"])
            _sync(dev)
            if i >= warmup:
                times.append(1000 * (time.perf_counter() - t) / batch)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    p50 = float(np.percentile(times, 50))
    return {
        "config": name if refine is None else f"{name}+{refine}",
        "device": str(dev),
        "precision": precision,
        "threads": threads,
        "batch": batch,
        "iters": iters or mc.iters,
        "ms_per_frame_p50": p50,
        "ms_per_frame_p95": float(np.percentile(times, 95)),
        "frames_per_s": 1000.0 / p50,
        "peak_rss_mb": rss / 1024.0,
        "model_rss_delta_mb": (rss - rss0) / 1024.0,
        "peak_gpu_mb": _peak_gpu_mb(dev),
        "parameters": sum(p.numel() for m in (model, fine) if m for p in m.parameters()),
        "repeats": repeats,
    }


def _in_subprocess(call: str, what: str, timeout_s: float) -> dict:
    """``call`` (an expression of this module) run in a fresh Python process; its JSON."""
    code = f"import json; from flownet import bench; print(json.dumps(bench.{call}))"
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout_s
    )
    if res.returncode != 0:
        raise RuntimeError(f"bench of {what} failed: {res.stderr.strip().splitlines()[-1:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_config(
    name: str,
    threads: int = 2,
    repeats: int = 20,
    warmup: int = 3,
    iters: int | None = None,
    timeout_s: float = 900,
    refine: str | None = None,
    device: str = "cpu",
    precision: str = "fp32",
    batch: int = 1,
) -> dict:
    """Run :func:`_measure` in a fresh Python process and return its JSON."""
    call = (
        f"_measure({name!r}, {threads}, {repeats}, {warmup}, {iters!r}, {refine!r}, "
        f"{str(device)!r}, {precision!r}, {batch})"
    )
    return _in_subprocess(call, name, timeout_s)


def bench_all(threads: int = 2, repeats: int = 20, device: str = "cpu") -> dict:
    """cpu-small (the shipped network) and the paper's kitti sizes, batch 1, fp32; on a GPU
    also in bf16 and at batch 8."""
    out = {
        "cpu-small": bench_config("cpu-small", threads, repeats, device=device),
        "kitti": bench_config("kitti", threads, max(3, repeats // 5), warmup=1, device=device),
    }
    if resolve(device).type == "cuda":
        for name in ("cpu-small", "kitti"):
            for batch in (1, 8):
                out[f"{name}-bf16-b{batch}"] = bench_config(
                    name, threads, repeats, device=device, precision="bf16", batch=batch
                )
    return out


def _train_batch(cfg: FlownetConfig, data: str, batch_size: int) -> dict:
    """One collated training batch (the first items of the train split)."""
    from .data import collate, open_split

    ds = open_split(data, "train", cfg.model)
    return collate([ds[i] for i in range(batch_size)])


def measure_training(
    cfg: FlownetConfig,
    device: str = "cpu",
    precision: str = "fp32",
    steps: int = 5,
    warmup: int = 2,
    data: str = "synthetic:2",
    batch_size: int | None = None,
) -> dict:
    """Training steps per second (p50) at ``batch_size`` (default the config's) on one batch
    kept on the device: the network's share of a step, without the loader's."""
    from .train import optimizer_step, schedule, step_loss

    dev = resolve(device, precision)
    b = move(_train_batch(cfg, data, batch_size or cfg.train.batch_size), dev)
    torch.manual_seed(0)
    model = DenseFlowNet(cfg.model).to(dev, memory_format=torch.channels_last).train()
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.train.lr)
    scaler = grad_scaler(dev, precision)
    sch = schedule(cfg, 0.0)
    times, losses = [], []
    for i in range(warmup + steps):
        _sync(dev)
        t = time.perf_counter()
        with autocast(dev, precision):
            out = model(b["ground"], b["K"], b["camera_height_m"], b["satellite"],
                        iters=cfg.train.train_iters)  # fmt: skip
        loss = step_loss(cfg, widen(out), b["T_prior_cam"], sch)["total"]
        optimizer_step(loss, opt, scaler, model, cfg.train.grad_clip)
        losses.append(float(loss.detach()))
        _sync(dev)
        if i >= warmup:
            times.append(time.perf_counter() - t)
    s_per_step = float(np.median(times))
    return {
        "config": cfg.name,
        "device": str(dev),
        "precision": precision,
        "batch": int(b["ground"].shape[0]),
        "train_iters": cfg.train.train_iters,
        "steps_per_s": 1.0 / s_per_step,
        "pairs_per_s": b["ground"].shape[0] / s_per_step,
        "loss_first": losses[0],
        "loss_last": losses[-1],
        "peak_gpu_mb": _peak_gpu_mb(dev),
        "steps": steps,
    }


def measure_loader(
    cfg: FlownetConfig, workers: int, batches: int = 6, data: str = "synthetic:2"
) -> dict:
    """Pairs per second of the training's batch pipeline with ``workers`` processes, after
    each worker's first batch (its start-up: forking, opening the data set)."""
    from .data import open_split
    from .train import StepBatches, loader_settings, step_loader

    ds = open_split(data, "train", cfg.model)
    spe = max(1, (cfg.train.epoch_size or len(ds)) // cfg.train.batch_size)
    settings = loader_settings(cfg.train, torch.device("cpu"), num_workers=workers)
    skip = max(1, workers)
    t0 = time.perf_counter()
    it = iter(step_loader(StepBatches(ds, cfg, spe, 0, 1), 0, skip + batches, settings))
    for _ in range(skip):
        next(it)
    t1 = time.perf_counter()
    n = sum(int(b["ground"].shape[0]) for b in it)
    seconds = time.perf_counter() - t1
    return {
        "workers": workers,
        "batch": cfg.train.batch_size,
        "pairs_per_s": n / seconds,
        "startup_s": t1 - t0,
        "batches_timed": batches,
    }


def bench_loader(
    config: str = "cpu-small",
    workers: tuple[int, ...] = (0, 1, 2),
    data: str = "synthetic:2",
    device: str = "cpu",
    batches: int = 6,
    train_steps: int = 3,
    threads: int = 2,
) -> dict:
    """The loader's pairs per second with each number of ``workers`` beside the pairs per
    second training consumes on ``device``: ``bottleneck`` names the slower of the two at the
    largest worker count."""
    torch.set_num_threads(threads)
    cfg = load_flownet_config(config)
    train_rate = measure_training(cfg, device, steps=train_steps, warmup=1, data=data)
    rows = [measure_loader(cfg, w, batches, data) for w in workers]
    best = rows[-1]["pairs_per_s"]
    return {
        "config": config,
        "data": data,
        "loader": rows,
        "training": train_rate,
        "bottleneck": "loader" if best < train_rate["pairs_per_s"] else "network",
        "note": "loader: collate + augmentation of the training's own batches, on the CPU; "
        f"training: {cfg.train.batch_size}-pair steps on {train_rate['device']} from one batch "
        "kept there",
    }


if __name__ == "__main__":
    print(json.dumps(bench_all(), indent=2))
