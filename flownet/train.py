"""Training loop: resumable, atomic checkpoints, CSV log, tqdm bar, seeded, DDP via torchrun.

``train(cfg, data, out_dir, resume=..., time_limit_s=..., device=..., precision=...)``.
Checkpoints go to ``out_dir/checkpoint.pt`` (the latest, every ``checkpoint_every_steps``
and at the end) and the log to ``out_dir/log.csv`` (one row per step; rewritten
atomically). A resumed run continues the step counter, the schedule (kappa/beta switch,
noise curriculum) and the data order exactly where the checkpoint left them; it refuses a
different config.

The batch of step k is a function of k alone (:class:`StepBatches`): the items of the
epoch's seeded permutation at k, their priors, their augmentation. So DataLoader workers
(``num_workers``) may prepare batches ahead in any number, and several processes
(``torchrun --nproc_per_node N satfuse train ...``: NCCL with each rank on its LOCAL_RANK
GPU, gloo on CPUs; rank 0 alone writes checkpoints and the log) split each step's
``batch_size`` items between them; the gradients are averaged, so N processes train the
same global batch as one, and a run resumes under another number of processes.
"""

from __future__ import annotations

import csv
import hashlib
import math
import os
import random
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from sequences.errors import ConfigError
from sequences.io import atomic_write

from .augment import augment_batch
from .checkpoint import check_same_config, load_checkpoint, save_checkpoint, strip_ddp_prefix
from .config import FlownetConfig, TrainConfig, config_hash
from .data import EVAL_SEED, check_batch, collate, open_split
from .device import (
    CPU,
    DeviceError,
    autocast,
    check_precision,
    grad_scaler,
    move,
    resolve_device,
    widen,
)
from .errors import CheckpointError
from .evaluate import frame_indices
from .losses import total_loss
from .model import DenseFlowNet

LOG_FIELDS = [
    "step",
    "epoch",
    "wall_s",
    "lr",
    "noise_scale",
    "kappa",
    "beta",
    "loss",
    "matching",
    "confidence",
    "position",
    "corr_ce",
    "median_err_m",
    "val_median_m",
]


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 - for any library code using the global RNG
    torch.manual_seed(seed)


def schedule(cfg: FlownetConfig, epoch: float) -> dict[str, float]:
    """Learning rate, kappa, beta and the noise scale at a (fractional) epoch."""
    t = cfg.train
    late = epoch >= t.switch_epoch
    noise = 1.0
    for start, scale in t.noise_curriculum:
        if epoch >= start:
            noise = scale
    lr = t.lr
    if t.lr_final is not None:  # cosine from lr to lr_final over the configured epochs
        frac = min(max(epoch / t.epochs, 0.0), 1.0)
        lr = t.lr_final + 0.5 * (t.lr - t.lr_final) * (1.0 + math.cos(math.pi * frac))
    return {
        "lr": lr,
        "kappa": t.kappa_final if late else t.kappa_initial,
        "beta": t.beta_final if late else t.beta_initial,
        "noise_scale": noise,
    }


class EpochSampler:
    """Indices of one epoch: a permutation seeded by (seed, epoch)."""

    def __init__(self, n_items: int, epoch_size: int, seed: int):
        self.n_items, self.epoch_size, self.seed = n_items, epoch_size, seed

    def indices(self, epoch: int) -> np.ndarray:
        rng = np.random.default_rng([self.seed, epoch])
        if self.epoch_size <= self.n_items:
            return rng.permutation(self.n_items)[: self.epoch_size]
        return rng.integers(0, self.n_items, self.epoch_size)


class StepBatches(torch.utils.data.Dataset):
    """Item ``k``: this rank's share (items ``rank::world``) of training step ``k``'s batch,
    collated and augmented, on the CPU. A function of ``k`` alone (the epoch, its prior
    noise and permutation, the augmentation seed all follow from it), so DataLoader workers
    hold their own copies of the data set and yield exactly what one process would."""

    def __init__(self, ds, cfg: FlownetConfig, steps_per_epoch: int, rank: int, world: int):
        self.ds, self.cfg, self.spe = ds, cfg, steps_per_epoch
        self.rank, self.world = rank, world
        t = cfg.train
        self.sampler = EpochSampler(len(ds), t.epoch_size or len(ds), t.seed)
        self._epoch, self._idx = None, None

    def items(self, step: int) -> np.ndarray:
        """The data-set indices of this rank's share of step ``step``."""
        epoch = step // self.spe
        if epoch != self._epoch:
            self._epoch, self._idx = epoch, self.sampler.indices(epoch)
        b = self.cfg.train.batch_size
        pos = (step % self.spe) * b
        return self._idx[pos : pos + b][self.rank :: self.world]

    def __len__(self) -> int:
        return self.cfg.train.epochs * self.spe

    def __getitem__(self, step: int) -> dict:
        t = self.cfg.train
        if hasattr(self.ds, "set_epoch"):  # fresh train priors every epoch, reproducibly
            self.ds.set_epoch(step // self.spe)
        self.ds.set_noise_scale(schedule(self.cfg, step / self.spe)["noise_scale"])
        batch = collate([self.ds[int(i)] for i in self.items(step)])
        return augment_batch(
            batch,
            t.augment_mirror_prob,
            t.augment_photometric,
            seed=t.seed * 1_000_003 + step * 97 + self.rank,
        )


def loader_settings(t: TrainConfig, device: torch.device, **overrides) -> dict:
    """DataLoader keyword arguments from the config's loader fields, ``overrides`` (those not
    None) replacing them; pinned memory only where batches go to a GPU."""
    o = {k: v for k, v in overrides.items() if v is not None}
    workers = int(o.get("num_workers", t.num_workers))
    if workers < 0:
        raise ConfigError(f"--workers must be >= 0, got {workers}")
    prefetch = int(o.get("prefetch_factor", t.prefetch_factor))
    if prefetch < 1:
        raise ConfigError(f"--prefetch-factor must be >= 1, got {prefetch}")
    return {
        "num_workers": workers,
        "pin_memory": bool(o.get("pin_memory", t.pin_memory)) and device.type == "cuda",
        "persistent_workers": bool(o.get("persistent_workers", t.persistent_workers))
        and workers > 0,
        "prefetch_factor": prefetch if workers > 0 else None,
    }


def step_loader(batches: StepBatches, first_step: int, last_step: int, settings: dict):
    """Batches of steps ``first_step .. last_step - 1`` in order (``batch_size=None``: each
    item of :class:`StepBatches` is a whole batch)."""
    return torch.utils.data.DataLoader(
        batches, batch_size=None, sampler=range(first_step, last_step), **settings
    )


def _dist_info():
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", str(rank)))
    return rank, world, local


def training_device(name, world: int, local_rank: int) -> torch.device:
    """This process's device: ``name`` (auto | cpu | cuda[:N]); under torchrun with GPUs,
    the GPU of its LOCAL_RANK."""
    device = resolve_device(name)
    if world == 1 or device.type != "cuda":
        return device
    if str(name).strip().lower().startswith("cuda:"):
        raise DeviceError(
            f"--device {name} names one GPU; under torchrun each process takes its "
            "LOCAL_RANK's GPU: pass --device cuda (or auto)"
        )
    if local_rank >= torch.cuda.device_count():
        raise DeviceError(
            f"LOCAL_RANK {local_rank} but this machine has {torch.cuda.device_count()} GPU(s): "
            "--nproc_per_node must not exceed them"
        )
    return torch.device("cuda", local_rank)


def check_world(batch_size: int, world: int, epoch_size: int) -> None:
    """One line when the processes cannot split every step's batch evenly, or an epoch holds
    no whole batch."""
    if batch_size % world:
        raise ConfigError(
            f"train.batch_size {batch_size} is not divisible by the {world} processes "
            "(torchrun --nproc_per_node): each takes an equal share of every step's batch"
        )
    if epoch_size < batch_size:
        raise ConfigError(
            f"an epoch of {epoch_size} items holds no whole batch of {batch_size} "
            "(train.epoch_size / the split's size)"
        )


def parameters_sha256(model: torch.nn.Module) -> str:
    """A digest of the trainable weights (processes of one DDP run end with the same)."""
    h = hashlib.sha256()
    for name, p in model.named_parameters():
        h.update(name.encode())
        h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _read_log(path: Path, upto_step: int) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if int(r["step"]) <= upto_step]


def _write_log(path: Path, rows: list[dict]) -> None:
    with atomic_write(path, newline="") as f:
        w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
        w.writeheader()
        w.writerows(rows)


@torch.no_grad()
def validate(model, ds, n: int, batch_size: int, device=CPU, precision: str = "fp32") -> float:
    """Median location error (m) of the last iteration on ``n`` items of ``ds`` spread
    uniformly over the split (consecutive frames of one drive would say little)."""
    idx = frame_indices(len(ds), n, every=max(1, len(ds) // n))
    model.eval()
    errs = []
    for s in range(0, len(idx), batch_size):
        batch = move(collate([ds[i] for i in idx[s : s + batch_size]]), device)
        with autocast(device, precision):
            out = model(batch["ground"], batch["K"], batch["camera_height_m"], batch["satellite"])
        d = out["pose"][:, :2].float() - batch["T_prior_cam"][:, :2]
        errs.append(d.norm(dim=1).cpu())
    model.train()
    return float(torch.cat(errs).median())


def _at_noise(ds, noise_scale: float, reopen):
    """``ds`` at this prior-noise scale: the open split re-scaled where it can be (opening a
    split reads every drive's sidecars), else ``reopen(noise_scale)``, also when ``ds`` is
    None (not opened yet)."""
    if ds is not None and hasattr(ds, "set_noise_scale"):
        ds.set_noise_scale(noise_scale)
        return ds
    return reopen(noise_scale)


def _loss_terms(losses: dict, median_err: torch.Tensor) -> list[float]:
    """The logged loss terms and the batch's location errors, read back in one transfer
    (every read of a GPU value waits for the GPU)."""
    keys = ("total", "matching", "confidence", "position", "corr_ce")
    scalars = torch.stack([losses[k].detach().float().reshape(()) for k in keys])
    return torch.cat((scalars, median_err.detach().float())).cpu().tolist()


def step_loss(cfg: FlownetConfig, out: dict, T_prior_cam: torch.Tensor, sch: dict) -> dict:
    """The paper's loss terms of one step (``sch``: :func:`schedule` at the step)."""
    t = cfg.train
    return total_loss(
        out,
        T_prior_cam,
        sat_size_px=cfg.model.sat_size_px,
        m_per_px=cfg.model.m_per_px,
        gamma=t.gamma,
        kappa=sch["kappa"],
        alpha=t.alpha,
        beta=sch["beta"],
        yaw_loss_per_deg=t.yaw_loss_per_deg,
        use_matching=t.use_matching_loss,
        use_confidence=t.use_confidence_loss,
        use_position=t.use_position_loss,
        corr_ce_weight=t.corr_ce_weight,
        feature_centre_px=cfg.model.feature_centre_px,
    )


def optimizer_step(loss, opt, scaler, model, grad_clip: float) -> None:
    """Backward, clip and step; the fp16 scaler (a pass-through otherwise) unscales the
    gradients before they are clipped and skips a step whose gradients overflowed."""
    opt.zero_grad(set_to_none=True)
    scaler.scale(loss).backward()
    scaler.unscale_(opt)
    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    scaler.step(opt)
    scaler.update()


def train(
    cfg: FlownetConfig,
    data: str,
    out_dir: str | Path,
    resume: bool = False,
    init_from: str | None = None,
    time_limit_s: float | None = None,
    max_steps: int | None = None,
    threads: int | None = None,
    progress: bool = True,
    device="auto",
    precision: str = "fp32",
    loader: dict | None = None,
    train_split: str = "train",
    val_split: str | None = "val",
) -> dict:
    """Train; returns a summary dict (steps done, last losses, checkpoint path).

    ``device``: auto | cpu | cuda[:N] (under torchrun each process takes its LOCAL_RANK's
    GPU); ``precision``: fp32 | bf16 | fp16 (autocast, a gradient scaler for fp16; the
    weights and the optimizer stay float32); ``loader``: overrides of the config's data
    loader fields (``num_workers``, ``pin_memory``, ``persistent_workers``,
    ``prefetch_factor``; None keeps the config's). ``train_split`` / ``val_split``: the split
    names of ``data`` (VIGOR ``same-train``, Ford ``log1-train``, ...; ``val_split`` None:
    no validation and no ``best.pt``)."""
    t_start = time.time()
    rank, world, local_rank = _dist_info()
    ddp = world > 1
    tcfg = cfg.train
    # Every check that can fail on its own comes before a process group that would hang.
    check_world(tcfg.batch_size, world, tcfg.epoch_size or tcfg.batch_size)
    device = training_device(device, world, local_rank)
    check_precision(precision, device)
    settings = loader_settings(tcfg, device, **(loader or {}))
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if ddp:
        import torch.distributed as dist

        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    if threads:
        torch.set_num_threads(threads)
    out_dir = Path(out_dir)
    ckpt_path = out_dir / "checkpoint.pt"
    log_path = out_dir / "log.csv"
    seed_everything(tcfg.seed + rank)

    model = DenseFlowNet(cfg.model)
    if tcfg.freeze_ground_encoder:
        model.freeze_ground_encoder()
    step, rows, opt_state = 0, [], None
    if not resume and ckpt_path.is_file():
        raise CheckpointError(f"{ckpt_path} exists: pass --resume to continue it, or another --out")
    if resume and ckpt_path.is_file():
        state = load_checkpoint(ckpt_path)
        check_same_config(state, cfg, ckpt_path)
        model.load_state_dict(strip_ddp_prefix(state["model"]))
        opt_state = state.get("optimizer")
        step = int(state["step"])
        rows = _read_log(log_path, step)
    elif init_from:
        state = load_checkpoint(init_from)
        model.load_state_dict(strip_ddp_prefix(state["model"]))
    # The optimizer is built on the device's parameters; its state then loads onto them.
    model = model.to(device, memory_format=torch.channels_last)
    opt = torch.optim.AdamW(
        [p for p in model.parameters() if p.requires_grad],
        lr=tcfg.lr,
        betas=(tcfg.beta1, tcfg.beta2),
        weight_decay=tcfg.weight_decay,
    )
    if opt_state:
        opt.load_state_dict(opt_state)
    scaler = grad_scaler(device, precision)
    if ddp:
        from torch.nn.parallel import DistributedDataParallel as DDP

        net = DDP(
            model,
            device_ids=[device.index] if device.type == "cuda" else None,
            find_unused_parameters=not (tcfg.use_confidence_loss and cfg.model.use_confidence),
        )
    else:
        net = model

    def open_train(noise_scale):
        return open_split(
            data,
            train_split,
            cfg.model,
            noise_scale=noise_scale,
            seed=tcfg.seed,
            rotation_range_deg=tcfg.rotation_range_deg,
        )

    def open_val(noise_scale):
        ds = open_split(data, val_split, cfg.model, noise_scale=noise_scale, seed=EVAL_SEED)
        if hasattr(ds, "scale_fixed_noise"):  # val at the noise the network trains at
            ds.scale_fixed_noise = True
        return ds

    train_ds = open_train(1.0)
    epoch_size = tcfg.epoch_size or len(train_ds)
    check_world(tcfg.batch_size, world, epoch_size)
    steps_per_epoch = epoch_size // tcfg.batch_size
    total_steps = tcfg.epochs * steps_per_epoch
    if max_steps is not None:
        total_steps = min(total_steps, step + max_steps)
    batches = StepBatches(train_ds, cfg, steps_per_epoch, rank, world)
    if step < total_steps:  # one clear line for items that do not fit, before any worker
        check_batch(collate([train_ds[int(i)] for i in batches.items(step)[:1]]), cfg.model, data)
    recent = deque(maxlen=100)
    bar = tqdm(
        total=total_steps, initial=step, disable=not progress or rank != 0, dynamic_ncols=True
    )
    stopped_by_time = False
    last_val = float("nan")
    val_ds = None
    best_val = float("inf")
    model.train()
    for batch in step_loader(batches, step, total_steps, settings):
        epoch = step / steps_per_epoch
        sch = schedule(cfg, epoch)
        for group in opt.param_groups:
            group["lr"] = sch["lr"]
        batch = move(batch, device)  # non-blocking from pinned memory
        ground = batch["ground"].contiguous(memory_format=torch.channels_last)
        sat = batch["satellite"].contiguous(memory_format=torch.channels_last)
        with autocast(device, precision):
            out = net(ground, batch["K"], batch["camera_height_m"], sat, iters=tcfg.train_iters)
        out = widen(out)  # the loss in float32
        losses = step_loss(cfg, out, batch["T_prior_cam"], sch)
        with torch.no_grad():
            err_m = (out["pose"][:, :2].float() - batch["T_prior_cam"][:, :2]).norm(dim=1)
        loss = losses["total"]
        terms = _loss_terms(losses, err_m)
        if not math.isfinite(terms[0]):
            raise FloatingPointError(f"step {step}: loss is {terms[0]}")
        optimizer_step(loss, opt, scaler, model, tcfg.grad_clip)
        step += 1
        recent.extend(terms[5:])
        med = float(np.median(recent))
        if rank == 0:
            rows.append(
                {
                    "step": step,
                    "epoch": f"{step / steps_per_epoch:.4f}",
                    "wall_s": f"{time.time() - t_start:.1f}",
                    "lr": f"{sch['lr']:.3g}",
                    "noise_scale": sch["noise_scale"],
                    "kappa": sch["kappa"],
                    "beta": sch["beta"],
                    "loss": f"{terms[0]:.5f}",
                    "matching": f"{terms[1]:.5f}",
                    "confidence": f"{terms[2]:.5f}",
                    "position": f"{terms[3]:.5f}",
                    "corr_ce": f"{terms[4]:.5f}",
                    "median_err_m": f"{med:.4f}",
                    "val_median_m": "",
                }
            )
            bar.set_postfix(loss=f"{terms[0]:.3f}", med_m=f"{med:.2f}", noise=sch["noise_scale"])
            bar.update(1)
        end_of_epoch = step % steps_per_epoch == 0
        validating = rank == 0 and val_split and end_of_epoch
        if validating and (step // steps_per_epoch) % tcfg.val_every_epochs == 0:
            val_ds = _at_noise(val_ds, sch["noise_scale"], open_val)
            last_val = validate(model, val_ds, tcfg.val_samples, tcfg.batch_size, device, precision)
            rows[-1]["val_median_m"] = f"{last_val:.4f}"
            if last_val < best_val:  # keep the best-on-val weights beside the latest
                best_val = last_val
                save_checkpoint(
                    out_dir / "best.pt",
                    cfg,
                    model,
                    opt,
                    step,
                    step / steps_per_epoch,
                    extra={"val_median_m": last_val},
                )
        out_of_time = time_limit_s is not None and time.time() - t_start > time_limit_s
        if ddp:
            flag = torch.tensor([1.0 if out_of_time else 0.0], device=device)
            torch.distributed.all_reduce(flag)
            out_of_time = bool(flag.item() > 0)
        if rank == 0 and (
            step % tcfg.checkpoint_every_steps == 0 or out_of_time or step >= total_steps
        ):
            save_checkpoint(ckpt_path, cfg, model, opt, step, step / steps_per_epoch)
            _write_log(log_path, rows)
        elif rank == 0 and step % 10 == 0:
            _write_log(log_path, rows)
        if out_of_time:
            stopped_by_time = True
            break
    bar.close()
    if rank == 0:
        save_checkpoint(ckpt_path, cfg, model, opt, step, step / steps_per_epoch)
        _write_log(log_path, rows)
    if ddp:
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return {
        "step": step,
        "total_steps": total_steps,
        "stopped_by_time": stopped_by_time,
        "checkpoint": str(ckpt_path),
        "last": rows[-1] if rows else None,
        "val_median_m": last_val,
        "config_hash": config_hash(cfg),
        "parameters_sha256": parameters_sha256(model),
        "device": str(device),
        "precision": precision,
        "wall_s": time.time() - t_start,
    }
