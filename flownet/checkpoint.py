"""Checkpoints: written atomically, loaded with ``weights_only=True``, checked for version and config.

A checkpoint is a plain dict of tensors and JSON-like values:
``{"format": "satfuse-flownet", "version", "config" (the preset as a dict), "config_hash",
"model" (state_dict), "optimizer" (state_dict or None), "step", "epoch", "calibration"}``.
Every tensor is stored on the CPU and loaded with ``map_location="cpu"``, so a checkpoint
written on a GPU opens on a machine without one; :func:`load_model` then puts the network
on the device asked for. Weights keep their plain names (no DistributedDataParallel
``module.`` prefix): a run trained on several GPUs resumes on one and the reverse.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import torch

from sequences.io import atomic_write_bytes

from .config import MODEL_VERSION, FlownetConfig, config_hash, model_config_hash
from .device import CPU, OnDevice, move, resolve
from .errors import CheckpointError
from .model import DenseFlowNet
from .noise_model import Calibration

FORMAT = "satfuse-flownet"
_DDP_PREFIX = "module."

#: The weights shipped in the repository's checkpoints/ folder, by ground camera model: what
#: commands run when no ``--checkpoint`` is given (checkpoints/README.md says how each was
#: trained; both saw synthetic towns only).
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "checkpoints"
SHIPPED = {"pinhole": "cpu-small.pt", "panorama": "cpu-small-pano.pt"}


def shipped_checkpoint(camera_model: str = "pinhole") -> Path:
    """The shipped weights for ``camera_model`` (pinhole | panorama), or a CheckpointError."""
    if camera_model not in SHIPPED:
        raise CheckpointError(f"no shipped weights for camera model '{camera_model}'")
    path = SHIPPED_DIR / SHIPPED[camera_model]
    if not path.is_file():
        raise CheckpointError(f"{path}: shipped weights missing (a checkout without checkpoints/?)")
    return path


def plain_state_dict(model) -> dict:
    """The weights on the CPU under their plain names (a DDP wrapper's ``module.`` removed)."""
    return strip_ddp_prefix({k: v.detach().cpu() for k, v in model.state_dict().items()})


def strip_ddp_prefix(weights: dict) -> dict:
    """``module.x`` -> ``x`` where every key has the prefix (weights saved from a DDP wrapper)."""
    if weights and all(k.startswith(_DDP_PREFIX) for k in weights):
        return {k[len(_DDP_PREFIX) :]: v for k, v in weights.items()}
    return weights


def save_checkpoint(path, cfg: FlownetConfig, model, optimizer=None, step=0, epoch=0.0, extra=None):
    state = {
        "format": FORMAT,
        "version": MODEL_VERSION,
        "config": cfg.model_dump(mode="json"),
        "config_hash": config_hash(cfg),
        "model_hash": model_config_hash(cfg.model),
        "model": plain_state_dict(model),
        "optimizer": move(optimizer.state_dict(), CPU) if optimizer is not None else None,
        "step": int(step),
        "epoch": float(epoch),
    }
    if extra:
        state.update(extra)
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path) -> dict:
    """Load and sanity-check a checkpoint; one-line :class:`CheckpointError` otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - unpickling errors are many; report one line
        raise CheckpointError(
            f"{path}: not a loadable checkpoint ({exc.__class__.__name__})"
        ) from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a satfuse flownet checkpoint")
    if state.get("version") != MODEL_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint version {state.get('version')} but this code reads {MODEL_VERSION}"
        )
    try:
        cfg = FlownetConfig.model_validate_json(json.dumps(state["config"]))
    except Exception as exc:  # noqa: BLE001
        raise CheckpointError(
            f"{path}: its stored config does not validate ({exc.__class__.__name__})"
        ) from None
    raw = {k: v for k, v in state["config"]["model"].items() if k != "pretrained_resnet_path"}
    if state.get("model_hash") not in (model_config_hash(cfg.model), _legacy_hash(raw)):
        raise CheckpointError(f"{path}: stored config does not match its hash (file edited?)")
    state["cfg"] = cfg
    return state


def _legacy_hash(d: dict) -> str:
    """The hash of checkpoints written before defaults were left out of it."""
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def check_same_config(state: dict, cfg: FlownetConfig, path) -> None:
    """Refuse to resume or evaluate under a different configuration."""
    if config_hash(state["cfg"]) != config_hash(cfg):
        raise CheckpointError(
            f"{path}: checkpoint was trained with config '{state['cfg'].name}' "
            f"(hash {config_hash(state['cfg'])}), not '{cfg.name}' (hash {config_hash(cfg)}); "
            "refusing to resume under a different config"
        )


def build_model_from_checkpoint(path, pretrained_path: str | None = None):
    """``(model in eval mode, cfg, state)`` from a checkpoint file."""
    state = load_checkpoint(path)
    cfg: FlownetConfig = state["cfg"]
    model = DenseFlowNet(cfg.model)
    try:
        model.load_state_dict(strip_ddp_prefix(state["model"]))
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise CheckpointError(f"{path}: weights do not fit the model ({first[:160]})") from None
    model.eval()
    return model, cfg, state


def load_model(
    checkpoint, threads: int | None = None, device="auto", precision: str = "fp32"
) -> OnDevice:
    """The network in eval mode on ``device`` (auto | cpu | cuda[:N], flownet/device.py) run
    in ``precision`` (fp32 | bf16 | fp16), with ``cfg`` (ModelConfig), ``calibration`` and
    ``flownet_config`` (the whole preset). It takes inputs on any device and returns its
    outputs on the CPU (:class:`flownet.device.OnDevice`)."""
    if threads:
        torch.set_num_threads(threads)
    target = resolve(device, precision)  # a missing GPU is one line before the file is read
    model, cfg, state = build_model_from_checkpoint(checkpoint)
    # The noise model's calibration fitted on val (None: the raw, uncalibrated covariance).
    model.calibration = Calibration.from_dict(state.get("calibration"))
    model.flownet_config = cfg
    return OnDevice(model, target, precision)


def export_checkpoint(src, dst, calibration: dict | None = None) -> int:
    """Write a compact copy of ``src`` for shipping: weights in float32, the Adam moments in
    bfloat16 (``Optimizer.load_state_dict`` casts them back to the parameters' float32, so
    the copy still resumes), plus an optional noise-model ``calibration``. Returns bytes."""
    state = load_checkpoint(src)
    state.pop("cfg")
    opt = state.get("optimizer")
    if opt:
        for per_param in opt["state"].values():
            for k, v in list(per_param.items()):
                if isinstance(v, torch.Tensor) and v.is_floating_point() and v.dim() > 0:
                    per_param[k] = v.to(torch.bfloat16)
    if calibration is not None:
        state["calibration"] = dict(calibration)
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write_bytes(dst, buf.getvalue())
    return len(buf.getvalue())
