"""Where the network runs and in which precision: ``--device`` and ``--precision``, in one place.

    device = resolve_device("auto")              # cuda when torch sees a GPU, else cpu
    check_precision("bf16", device)              # one line where the device cannot
    with autocast(device, "bf16"):               # torch.autocast; fp32: a no-op context
        out = model(...)
    net = OnDevice(model, device, "bf16")         # inputs moved there, outputs back on the CPU

The correlation volume, its lookup, the soft-argmax and the Procrustes solve turn autocast
off for themselves (flownet/corr.py, flownet/procrustes.py), so reduced precision reaches
the convolutions and the GRU only. fp16 needs a gradient scaler in training
(:func:`grad_scaler`); bf16 has fp32's exponent range and does not.
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn

from sequences.errors import SatfuseError

DEVICES_HELP = "auto (a GPU when torch sees one, else the CPU), cpu, cuda or cuda:N"
PRECISIONS = ("fp32", "bf16", "fp16")
_DTYPES = {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}
CPU = torch.device("cpu")


class DeviceError(SatfuseError):
    """A device or precision this machine cannot run."""


def resolve_device(name: str | torch.device | None = "auto") -> torch.device:
    """``auto`` | ``cpu`` | ``cuda`` | ``cuda:N`` (or a ``torch.device``) -> a usable device;
    one-line :class:`DeviceError` for a GPU this machine does not have."""
    if isinstance(name, torch.device):
        name = str(name)
    text = (name or "auto").strip().lower()
    if text == "auto":
        text = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(text)
    except (RuntimeError, ValueError):
        raise DeviceError(f"unknown device '{name}' (use {DEVICES_HELP})") from None
    if device.type == "cpu":
        return device
    if device.type != "cuda":
        raise DeviceError(f"unknown device '{name}' (use {DEVICES_HELP})")
    if not torch.cuda.is_available():
        why = "no GPU is visible" if torch.version.cuda else "this torch is built without CUDA"
        raise DeviceError(f"--device {text}: CUDA is not available here ({why}); use --device cpu")
    count = torch.cuda.device_count()
    index = 0 if device.index is None else device.index
    if index >= count:
        raise DeviceError(f"--device {text}: this machine has {count} GPU(s) (cuda:0..{count - 1})")
    return torch.device("cuda", index)


def cpu_has_bf16() -> bool:
    """Whether this CPU does bfloat16 arithmetic natively (AVX512-BF16 or AMX, through oneDNN)."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def check_precision(precision: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of ``precision`` on ``device`` (None for fp32); one line where the
    device has no such arithmetic: bf16 on a GPU before Ampere or on a CPU without AVX512-BF16
    or AMX (emulated there, over a hundred times slower than fp32: docs/flownet.md), fp16 on
    the CPU (CPU autocast to fp16 is slower than fp32 and loses range)."""
    if precision not in _DTYPES:
        raise DeviceError(f"unknown precision '{precision}' (use {', '.join(PRECISIONS)})")
    if precision == "bf16" and device.type == "cuda" and not torch.cuda.is_bf16_supported():
        name = torch.cuda.get_device_name(device)
        raise DeviceError(f"--precision bf16: {name} has no bfloat16 arithmetic; use fp16 or fp32")
    if precision == "bf16" and device.type == "cpu" and not cpu_has_bf16():
        raise DeviceError(
            "--precision bf16: this CPU has no native bfloat16 arithmetic (AVX512-BF16 or "
            "AMX; emulated it runs many times slower than fp32): use fp32"
        )
    if precision == "fp16" and device.type == "cpu":
        raise DeviceError("--precision fp16 runs on GPUs only; use bf16 or fp32 on the CPU")
    return _DTYPES[precision]


def resolve(device="auto", precision: str = "fp32") -> torch.device:
    """:func:`resolve_device` and :func:`check_precision` together: the device, or one line."""
    target = resolve_device(device)
    check_precision(precision, target)
    return target


def autocast(device: torch.device, precision: str = "fp32"):
    """``torch.autocast`` for ``precision`` on ``device``; fp32: a context that does nothing."""
    dtype = check_precision(precision, device)
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=dtype)


def full_precision(device_type: str):
    """A block that runs in the precision of its inputs whatever autocast is around it."""
    return torch.autocast(device_type=device_type, enabled=False)


def grad_scaler(device: torch.device, precision: str) -> torch.amp.GradScaler:
    """A gradient scaler, enabled for fp16 only (a pass-through otherwise)."""
    return torch.amp.GradScaler(device.type, enabled=precision == "fp16")


def _map_tensors(value, fn):
    """``fn`` applied to every tensor of ``value`` (also inside dicts, lists and tuples)."""
    if isinstance(value, torch.Tensor):
        return fn(value)
    if isinstance(value, dict):
        return {k: _map_tensors(v, fn) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_map_tensors(v, fn) for v in value)
    return value


def move(value, device: torch.device, non_blocking: bool = True):
    """Tensors (also inside dicts, lists and tuples) on ``device``; other values unchanged.
    Copies to a GPU are ``non_blocking``: they overlap with its work where the source memory
    is pinned (a copy back to the CPU must wait for the GPU, so it blocks)."""
    asynchronous = non_blocking and device.type == "cuda"
    return _map_tensors(value, lambda t: t.to(device, non_blocking=asynchronous))


def widen(value, device: torch.device | None = None):
    """Tensors (also inside dicts, lists and tuples) in float32 where autocast made them
    bfloat16 or float16 (a loss, numpy: neither takes them), and on ``device`` if given."""

    def one(t: torch.Tensor) -> torch.Tensor:
        if t.dtype in (torch.bfloat16, torch.float16):
            t = t.float()
        return t if device is None else t.to(device)

    return _map_tensors(value, one)


class OnDevice(nn.Module):
    """A network run on ``device`` in ``precision``: ``forward`` takes its inputs from any
    device and returns its outputs on the CPU (float32 where autocast made them narrower), so
    the code reading them (numpy, the noise model, the metrics) stays device-free.

    Attributes it does not hold (``cfg``, ``calibration``, ``ground_encoder``, ...) are the
    wrapped network's; setting ``cfg`` sets the network's (inference ablations)."""

    def __init__(self, net: nn.Module, device: torch.device, precision: str = "fp32"):
        super().__init__()
        check_precision(precision, device)
        self.net = net.to(device)
        self.device = device
        self.precision = precision

    def __getattr__(self, name):
        try:
            return super().__getattr__(name)
        except AttributeError:
            return getattr(super().__getattr__("net"), name)

    def __setattr__(self, name, value):
        if name in ("cfg", "calibration", "flownet_config") and "net" in self._modules:
            setattr(self.net, name, value)
        else:
            super().__setattr__(name, value)

    def forward(self, *args, **kwargs):
        args, kwargs = move(args, self.device), move(kwargs, self.device)
        with autocast(self.device, self.precision):
            out = self.net(*args, **kwargs)
        return widen(out, CPU)
