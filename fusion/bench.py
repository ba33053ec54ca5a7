"""``satfuse bench``: the speed and memory figures of every layer, measured in one run.

Each section is a function returning a dict (the network's, ``localize``'s, the factor
graph's, the synthetic renderer's); this module runs them, records the machine, and writes
one JSON. A section that cannot run or fails is recorded with the reason instead of a
number, never with a made-up figure; each section imports its layer (torch, gtsam, OpenCV)
when it runs, so that one layer that cannot load fails its own section only.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from sequences.io import atomic_write

from .demo import DEFAULT_CHECKPOINT, DemoConfig, default_cache_dir, demo_drive, demo_sensors

#: (section name, module, function). Functions take ``quick: bool`` and return a dict.
SECTIONS: tuple[tuple[str, str, str], ...] = (
    ("network", "fusion.bench", "bench_network"),
    ("localize", "fusion.bench", "bench_localize"),
    ("fusion", "fusion.bench", "bench_fusion"),
    ("rendering", "fusion.bench", "bench_rendering"),
    ("loader", "fusion.bench", "bench_loader"),
    ("satmap", "fusion.bench_maps", "bench_satmap"),
    ("bags", "sequences.rosbag_synth", "bench_import"),
)

#: Sections that take minutes: run only when asked (``run_bench(long=True)``, or ``only``
#: naming them). ``long``: the one-hour online drive with a fixed lag, full iSAM2 beside
#: it, batch smoothing with marginals of 5,000 and 50,000 frames (fusion.bench_long).
LONG_SECTIONS: tuple[tuple[str, str, str], ...] = (("long", "fusion.bench_long", "bench_long"),)


def shared_data_dir() -> Path | None:
    """The real recorded data beside the repository (or ``$SATFUSE_SHARED_DATA``), if present."""
    env = os.environ.get("SATFUSE_SHARED_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    return root if (root / "README.md").is_file() else None


def bench_fusion(quick: bool = False) -> dict:
    """Batch, iSAM2 and EKF timings: on the real 4541-frame KITTI drive when it is at hand."""
    from .bench_graph import bench_all  # gtsam

    shared = shared_data_dir()
    out = bench_all(shared)
    out["drive"] = "kitti 2011_10_03_drive_0027 (real)" if shared else "synthetic (no shared data)"
    return out


def bench_network(quick: bool = False, device: str = "auto") -> dict:
    """Network ms per frame (p50, p95) and peak memory, batch 1, 2 threads: cpu-small and kitti
    (on a GPU also bf16 at batch 1 and 8)."""
    from flownet.bench import bench_all  # torch

    return bench_all(threads=2, repeats=5 if quick else 20, device=device)


def bench_loader(quick: bool = False, device: str = "auto") -> dict:
    """The training data loader's pairs per second with 0, 1 and 2 workers (cpu-small on
    procedural pairs) beside the pairs per second a training step on ``device`` consumes."""
    from flownet.bench import bench_loader as run  # torch

    return run("cpu-small", (0, 1, 2), device=device, batches=3 if quick else 8,
               train_steps=2 if quick else 4)  # fmt: skip


def bench_rendering(quick: bool = False) -> dict:
    """Synthetic-town rendering: ground frames per second, mosaic and data-set throughput."""
    from sequences.synth.bench import bench_dataset  # OpenCV

    # Rendering in a fresh process, so its timing does not share the interpreter (threads,
    # heap) of the sections before it.
    code = (
        "import json; from sequences.synth.bench import bench_ground_render, bench_mosaic; "
        "print(json.dumps([bench_ground_render(512, 160), bench_ground_render(1242, 375), "
        f"bench_mosaic({500 if quick else 1000})], default=float))"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=1800)
    if res.returncode != 0:
        raise RuntimeError(f"rendering bench failed: {res.stderr.strip().splitlines()[-1:]}")
    return {
        "runs": json.loads(res.stdout.strip().splitlines()[-1]),
        "dataset": bench_dataset(300 if quick else 1000),
    }


def bench_localize(quick: bool = False, device: str = "auto") -> dict:
    """End-to-end frames per second of ``localize`` (cpu-small, batched) on a synthetic drive."""
    from .frontend import NetworkOptions, localize  # torch

    if not DEFAULT_CHECKPOINT.is_file():
        return {"status": "unavailable", "reason": f"no checkpoint at {DEFAULT_CHECKPOINT}"}
    cfg = DemoConfig(frames=60 if quick else 200)
    cache = default_cache_dir() / "bench"
    drive = demo_drive(cfg, cache, progress=False)
    side = drive.parent.parent / "sidecars-bench"
    demo_sensors(cfg, drive, side)
    with tempfile.TemporaryDirectory() as tmp:
        res = localize(
            drive,
            DEFAULT_CHECKPOINT,
            Path(tmp) / "crossview.csv",
            sidecar_dir=side,
            batch_size=cfg.batch_size,
            progress=False,
            network=NetworkOptions(threads=cfg.threads, device=device),
        )
    return {
        "frames": res.frames,
        "seconds": round(res.seconds, 3),
        "frames_per_s": round(res.frames / res.seconds, 2),
        "ms_per_frame": round(res.per_frame_ms, 1),
        "note": "ground image loading, patch cutting and the network, batch "
        f"{cfg.batch_size}, {cfg.threads} threads; the GPS/odometry prior pass is included",
    }


def machine_info() -> dict:
    """The machine a benchmark ran on: CPU model, cores, memory, library versions."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gib = round(int(line.split()[1]) / 2**20, 1)
                break
    except OSError:
        pass
    info = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": mem_gib,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    # Distribution metadata, not ``module.__version__``: gtsam's bindings have no __version__.
    for lib, dist in (
        ("numpy", "numpy"),
        ("torch", "torch"),
        ("gtsam", "gtsam"),
        ("cv2", "opencv-python-headless"),
    ):
        try:
            info[f"{lib}_version"] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            # a missing library is a fact about the machine, not an error
            info[f"{lib}_version"] = "not installed"
    try:
        import torch

        info["torch_threads"] = torch.get_num_threads()
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except Exception:
        pass
    return info


def run_bench(
    quick: bool = False,
    only: list[str] | None = None,
    progress: Callable[[str], None] = print,
    long: bool = False,
    device: str = "auto",
) -> dict:
    """Every section (``only``: those named), one dict. ``long``: the long-drive sections
    too (:data:`LONG_SECTIONS`, minutes); ``only`` naming one runs it as well. ``device``:
    where the sections that run the network run it (auto | cpu | cuda[:N])."""
    result: dict = {"machine": machine_info(), "quick": quick}
    long_names = {name for name, _, _ in LONG_SECTIONS}
    for name, module, func in SECTIONS + LONG_SECTIONS:
        if only and name not in only:
            continue
        if name in long_names and not (long or only):
            continue
        progress(f"bench: {name} ...")
        t0 = time.perf_counter()
        try:
            fn = getattr(importlib.import_module(module), func)
        except (ModuleNotFoundError, AttributeError) as exc:
            result[name] = {"status": "unavailable", "reason": f"{module}.{func}: {exc}"}
            continue
        try:
            kwargs = {"progress": progress} if name in long_names else {}
            if "device" in inspect.signature(fn).parameters:
                kwargs["device"] = device
            section = fn(quick=quick, **kwargs)
            section.setdefault("status", "ok")
        except Exception as exc:
            section = {
                "status": "failed",
                "reason": f"{exc.__class__.__name__}: {exc}",
                "where": traceback.format_exc(limit=3).splitlines()[-3:],
            }
        section["section_wall_s"] = round(time.perf_counter() - t0, 2)
        result[name] = section
    return result


def write_bench(path: Path, result: dict) -> None:
    with atomic_write(path) as f:
        json.dump(result, f, indent=2, default=float)
