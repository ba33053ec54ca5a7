"""The prepared GPU check behind ``scripts/gpu-check.sh``: one JSON of what a GPU does for flownet.

    python -m flownet.gpu_check --out gpu-check.json            # about 7 minutes on one GPU
    python -m flownet.gpu_check --tiny --out gpu-check-cpu.json  # a minute on a CPU

It trains the paper's configuration (configs/flownet/kitti.yaml, batch 8) on procedural
cross-view pairs (flownet/synthetic.py, generated as the loader asks for them) for a few
minutes in bf16 (fp32 where the device has no bf16), then times inference at batch 1 and 8
for the paper's and the cpu-small sizes and the data loader's pairs per second, and writes
one JSON (atomically): the device, training steps per second, the loss at the start and the
end, milliseconds per frame, frames per second, peak GPU memory, the loader's rate.
``--tiny`` runs every part at the tests' tiny sizes, so the check is known to work before a
GPU is at hand.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch
import yaml

from sequences.errors import SatfuseError
from sequences.io import atomic_write

from .bench import _measure, bench_config, measure_loader
from .config import load_flownet_config, tiny_config
from .device import check_precision, resolve_device
from .train import train

#: Log rows skipped before training steps per second are read (start-up, first kernels).
WARMUP_STEPS = 5


def device_name(device: torch.device) -> str:
    """The GPU's name, or the CPU's model (``/proc/cpuinfo``)."""
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "cpu"


def check_precision_for(device: torch.device) -> str:
    """bf16 where the device has it, else fp32 (the JSON says which ran)."""
    try:
        check_precision("bf16", device)
        return "bf16"
    except SatfuseError:
        return "fp32"


def training_rate(log_csv: Path, warmup: int = WARMUP_STEPS) -> dict:
    """Steps per second after the first ``warmup`` steps, and the loss at the start and the
    end, from a training run's log."""
    with open(log_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SatfuseError(f"{log_csv}: the training wrote no steps")
    a = rows[min(warmup, len(rows) - 1)] if len(rows) > 1 else rows[0]
    b = rows[-1]
    steps, seconds = int(b["step"]) - int(a["step"]), float(b["wall_s"]) - float(a["wall_s"])
    return {
        "steps": int(b["step"]),
        "steps_per_s": steps / seconds if steps > 0 and seconds > 0 else None,
        "loss_start": float(rows[0]["loss"]),
        "loss_end": float(b["loss"]),
        "loss_end_mean_last10": sum(float(r["loss"]) for r in rows[-10:]) / len(rows[-10:]),
    }


def run_gpu_check(
    out: Path,
    tiny: bool = False,
    device: str = "auto",
    minutes: float = 3.5,
    workers: int | None = None,
    data: str = "synthetic:8",
    progress: bool = True,
) -> dict:
    """Every part of the check; returns the dict it writes to ``out``."""
    t0 = time.time()
    dev = resolve_device(device)
    precision = check_precision_for(dev)
    work = out.parent / f"{out.stem}-work"
    work.mkdir(parents=True, exist_ok=True)
    if workers is None:
        workers = 1 if tiny else max(1, min(12, (os.cpu_count() or 2) - 2))
    if tiny:
        cfg = tiny_config()
        cfg_path = work / "tiny.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
        train_cfg, sizes = cfg, {"tiny": str(cfg_path)}
        repeats, minutes = 3, min(minutes, 0.25)
    else:
        train_cfg = load_flownet_config("kitti")
        sizes = {"kitti": "kitti", "cpu-small": "cpu-small"}
        repeats = 20
    run_dir = work / "train"
    for name in ("checkpoint.pt", "log.csv"):  # a fresh run each time
        (run_dir / name).unlink(missing_ok=True)
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    summary = train(
        train_cfg,
        data,
        run_dir,
        time_limit_s=60.0 * minutes,
        max_steps=40 if tiny else None,
        device=dev,
        precision=precision,
        loader={"num_workers": workers},
        progress=progress,
    )
    result: dict = {
        "device": str(dev),
        "device_name": device_name(dev),
        "tiny": tiny,
        "precision": precision,
        "torch": torch.__version__,
        "cpu_cores": os.cpu_count(),
        "training": {
            "config": train_cfg.name,
            "batch": train_cfg.train.batch_size,
            "train_iters": train_cfg.train.train_iters,
            "data": data,
            "workers": workers,
            "minutes": minutes,
            "peak_gpu_mb": torch.cuda.max_memory_allocated(dev) / 2**20
            if dev.type == "cuda"
            else None,
            **training_rate(run_dir / "log.csv", warmup=1 if tiny else WARMUP_STEPS),
            "wall_s": summary["wall_s"],
        },
    }
    inference = {}
    for key, name in sizes.items():
        for batch in (1, 8):
            for prec in dict.fromkeys(("fp32", precision)):
                # tiny: in this process (a fresh one per row times start-up more than work)
                measure = _measure if tiny else bench_config
                row = measure(
                    name, threads=2, repeats=repeats, warmup=1 if tiny else 3, iters=None,
                    device=str(dev), precision=prec, batch=batch,
                )  # fmt: skip
                inference[f"{key}-{prec}-b{batch}"] = {
                    k: row[k]
                    for k in ("ms_per_frame_p50", "ms_per_frame_p95", "frames_per_s",
                              "peak_gpu_mb", "peak_rss_mb", "parameters", "iters")
                }  # fmt: skip
    result["inference"] = inference
    result["loader"] = [
        measure_loader(train_cfg, w, batches=4 if tiny else max(8, 2 * w), data=data)
        for w in dict.fromkeys((0, workers))
    ]
    best = max(r["pairs_per_s"] for r in result["loader"])
    trained = result["training"]["steps_per_s"]
    consumed = None if trained is None else trained * train_cfg.train.batch_size
    result["loader_vs_training"] = {
        "loader_pairs_per_s": best,
        "training_pairs_per_s": consumed,
        "bottleneck": None if consumed is None else ("loader" if best < consumed else "network"),
    }
    result["wall_s"] = time.time() - t0
    with atomic_write(out) as f:
        json.dump(result, f, indent=2)
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="gpu-check", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("gpu-check.json"))
    p.add_argument("--tiny", action="store_true", help="tiny sizes (a CPU, a test)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N")
    p.add_argument("--minutes", type=float, default=3.5, help="training time")
    p.add_argument("--workers", type=int, default=None, help="data-loader processes")
    p.add_argument("--data", default="synthetic:8", help="data set folder or synthetic[:TOWNS]")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    try:
        res = run_gpu_check(
            args.out, args.tiny, args.device, args.minutes, args.workers, args.data,
            progress=not args.no_progress,
        )  # fmt: skip
    except SatfuseError as exc:
        print(f"gpu-check: error: {exc}", file=sys.stderr)
        return 2
    t = res["training"]
    print(
        f"{res['device_name']} ({res['precision']}): {t['steps_per_s'] or float('nan'):.2f} "
        f"training steps/s at batch {t['batch']}, loss {t['loss_start']:.3g} -> "
        f"{t['loss_end']:.3g}; -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
