"""Long drives through the factor graph, for ``satfuse bench --long`` (``run_bench(long=True)``):
a one-hour drive tracked online with a fixed lag (step times and the process's memory as the
drive goes on), full iSAM2 on shorter drives beside it, and batch smoothing with marginals of
long drives. Minutes of work, so never part of the default run. Each part runs in a fresh
interpreter, so that its memory series is its own (not the heap left by the sections before
it).
"""

from __future__ import annotations

import ctypes
import json
import resource
import subprocess
import sys
import time
from collections import deque

import numpy as np

from .config import FusionConfig
from .replay import ReplayFeed
from .smoother import smooth
from .synthetic import synthetic_measurements
from .tracker import FrameHistory, Tracker

#: Targets: fixed-lag step p99, its memory once the window is full (RSS slope over the
#: drive's second half), batch smoothing with marginals.
LONG_TARGETS = {
    "online_step_p99_ms": 5.0,
    "online_rss_slope_mb_per_10k_frames": 1.0,
    "batch_50000_total_s": 30.0,
    "batch_5000_optimize_s": 2.0,
}


def rss_mb() -> float:
    """This process's resident set size now (MB): VmRSS of /proc/self/status, or the peak
    (``ru_maxrss``) where there is no /proc."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024.0


def heap_in_use_mb() -> float | None:
    """Bytes the C heap holds in live blocks now (MB; glibc's ``mallinfo2``: ``uordblks +
    hblkhd``), or None off glibc. Beside the RSS it tells memory in use (gtsam's, numpy's)
    from memory the allocator keeps after a free."""

    class _MallInfo2(ctypes.Structure):
        _fields_ = [
            (f, ctypes.c_size_t)
            for f in (
                "arena",
                "ordblks",
                "smblks",
                "hblks",
                "hblkhd",
                "usmblks",
                "fsmblks",
                "uordblks",
                "fordblks",
                "keepcost",
            )
        ]

    try:
        fn = ctypes.CDLL("libc.so.6").mallinfo2
    except (OSError, AttributeError):
        return None
    fn.restype = _MallInfo2
    mi = fn()
    return (mi.uordblks + mi.hblkhd) / 2**20


def _pct(a: np.ndarray) -> dict:
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    if not a.size:
        return {"p50": None, "p99": None, "max": None}
    p50, p99, mx = np.percentile(a, [50, 99, 100])
    return {"p50": round(float(p50), 4), "p99": round(float(p99), 4), "max": round(float(mx), 4)}


def _deep_bytes(obj, depth: int = 2) -> int:
    """Rough bytes held by a container: itself and its items (numpy arrays with their data),
    ``depth`` levels down."""
    n = sys.getsizeof(obj)
    if depth <= 0:
        return n
    if isinstance(obj, dict):
        return n + sum(
            _deep_bytes(k, depth - 1) + _deep_bytes(v, depth - 1) for k, v in obj.items()
        )
    if isinstance(obj, list | tuple | set | frozenset) or type(obj).__name__ == "deque":
        return n + sum(_deep_bytes(v, depth - 1) for v in obj)
    if hasattr(obj, "__dict__") and not isinstance(obj, type | np.ndarray):
        return n + sum(_deep_bytes(v, depth - 1) for v in vars(obj).values())
    return n


def _python_containers(tr) -> dict:
    """Every list / dict / set / deque the tracker holds (by attribute name) and its drop
    log's counts (``drops.counts``)."""
    out = {name: v for name, v in vars(tr).items() if isinstance(v, list | dict | set | deque)}
    # The per-frame histories: what they keep (their length is the frames ever added).
    out.update({name: v.kept for name, v in vars(tr).items() if isinstance(v, FrameHistory)})
    drops = getattr(tr, "drops", None)
    if drops is not None and hasattr(drops, "counts"):
        out["drops.counts"] = drops.counts
    return out


def _containers(tr) -> dict[str, int]:
    """Length of each of :func:`_python_containers` and, where the solver answers, gtsam's
    own counts."""
    out = {name: len(v) for name, v in _python_containers(tr).items()}
    solver = getattr(tr, "_smoother", None) or getattr(tr, "_isam", None)
    try:
        if hasattr(solver, "getFactors"):  # IncrementalFixedLagSmoother
            f = solver.getFactors()
            out["gtsam.factor_slots"] = int(f.size())
            out["gtsam.factors"] = int(f.nrFactors())
            out["gtsam.timestamps"] = len(solver.timestamps())
            out["gtsam.values"] = int(solver.getLinearizationPoint().size())
        elif solver is not None:  # ISAM2
            f = solver.getFactorsUnsafe()
            out["gtsam.factor_slots"] = int(f.size())
            out["gtsam.factors"] = int(f.nrFactors())
            out["gtsam.values"] = int(solver.size())
    except Exception:  # a diagnostic: a binding without one of these leaves it out
        pass
    return out


def _tracker_container_bytes(tr) -> int:
    """Rough bytes of the tracker's Python containers (lists, dicts, ...) and drop log."""
    return sum(_deep_bytes(v) for v in _python_containers(tr).values())


def bench_online_long(
    n_frames: int = 36000,
    fixed_lag_s: float | None = 10.0,
    seed: int = 0,
    sample_every: int = 1000,
    cfg: FusionConfig | None = None,
    find_unused_factor_slots: bool = False,
) -> dict:
    """Online tracking of a long synthetic drive (10 Hz; odometry and a cross-view row every
    frame, GPS at 1 Hz), frame by frame as :func:`fusion.tracker.replay` feeds it, through
    :class:`fusion.tracker.Tracker` with gtsam's IncrementalFixedLagSmoother
    (``fixed_lag_s``; None: full iSAM2). Per-update wall and thread-CPU milliseconds
    (``Tracker.update``), the whole frame's (feeding, update, read-outs), and every
    ``sample_every`` frames the process RSS, the length of each of the tracker's Python
    containers and gtsam's factor / variable counts. A failure (gtsam or the tracker) is
    recorded with the frame it happened at, beside the figures up to it.

    ``find_unused_factor_slots``: the tracker's solver made with gtsam's
    ``ISAM2Params.findUnusedFactorSlots`` on (new factors take the slots that removed and
    marginalized ones left, instead of the factor list growing by ~3.3 empty slots a
    frame, which iSAM2's batch step, taken at almost every update of a 10 s window, walks
    in full), for a tracker that does not set it itself."""
    cfg = cfg or FusionConfig()
    t0 = time.perf_counter()
    m = synthetic_measurements(n_frames, seed=seed, cfg=cfg)
    gen_s = time.perf_counter() - t0
    n = m.n_frames
    rss0 = rss_mb()
    # Preallocated and touched now, so the bench's own arrays do not grow the RSS later.
    step, step_cpu = np.full(n, np.nan), np.full(n, np.nan)
    frame_ms, frame_cpu = np.full(n, np.nan), np.full(n, np.nan)
    tr = _make_tracker(Tracker, cfg, fixed_lag_s, find_unused_factor_slots)
    feed = ReplayFeed(tr, m)
    take = getattr(tr, "take_lagged", None)
    lags = tuple(cfg.isam2.output_lags_s)
    lag_frames = [int(round(x / float(np.median(np.diff(m.t_s))))) for x in lags] if n > 1 else []
    readouts = 0
    samples: list[dict] = []
    failure = None
    done = 0
    t_run = time.perf_counter()
    for i in range(n):
        try:
            f0, c0 = time.perf_counter(), time.thread_time()
            step[i] = feed.step(i)
            step_cpu[i] = tr.last_cpu_ms
            tr.estimate(i)
            # The online outputs 2 s and 5 s back: the tracker's own read-out where it has
            # one, else the estimates of those frames (the window must still hold them).
            if take is not None:
                readouts += len(take())
            else:
                for lf in lag_frames:
                    if i - lf >= 0:
                        tr.estimate(i - lf)
                        readouts += 1
            frame_ms[i] = 1e3 * (time.perf_counter() - f0)
            frame_cpu[i] = 1e3 * (time.thread_time() - c0)
        except Exception as exc:  # gtsam raises RuntimeError; the tracker SatfuseError
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            failure = {"frame": i, "error": f"{exc.__class__.__name__}: {' '.join(lines[:3])}"}
            break
        done = i + 1
        if done % sample_every == 0 or done == n:
            heap = heap_in_use_mb()
            samples.append(
                {
                    "frames": done,
                    "rss_mb": round(rss_mb(), 2),
                    "heap_in_use_mb": None if heap is None else round(heap, 3),
                    "tracker_containers_mb": round(_tracker_container_bytes(tr) / 2**20, 3),
                    "lengths": _containers(tr),
                }
            )
    run_s = time.perf_counter() - t_run
    out: dict = {
        "frames": n,
        "frames_done": done,
        "solver": f"IncrementalFixedLagSmoother, lag {fixed_lag_s:g} s"
        if fixed_lag_s
        else "ISAM2 (no lag)",
        "fixed_lag_s": fixed_lag_s,
        "drive_s": round(float(m.t_s[-1] - m.t_s[0]), 1),
        "crossview_rows": int(m.cv_frame.size),
        "gps_fixes": int(m.gps_t.size),
        "generate_s": round(gen_s, 2),
        "run_s": round(run_s, 2),
        "update_ms": _pct(step[:done]),
        "update_cpu_ms": _pct(step_cpu[:done]),
        "frame_ms": _pct(frame_ms[:done]),
        "frame_cpu_ms": _pct(frame_cpu[:done]),
        "lagged_readouts": readouts,
        "output_lags_s": list(lags),
        "rss_before_tracker_mb": round(rss0, 2),
        "find_unused_factor_slots": bool(find_unused_factor_slots),
    }
    if failure is not None:
        out["failure"] = failure
    # Growth with the drive: per 1000-frame block, update percentiles and mean whole-frame
    # time (what the tracker does besides gtsam shows here).
    blocks = []
    for b in range(0, done, sample_every):
        sl = slice(b, min(b + sample_every, done))
        blocks.append(
            {
                "frames": sl.stop,
                "update_ms": _pct(step[sl]),
                "update_cpu_ms_p99": _pct(step_cpu[sl])["p99"],
                "frame_ms_mean": round(float(np.nanmean(frame_ms[sl])), 4),
                "frame_cpu_ms_mean": round(float(np.nanmean(frame_cpu[sl])), 4),
                "outside_update_cpu_ms_mean": round(
                    float(np.nanmean(frame_cpu[sl] - step_cpu[sl])), 4
                ),
            }
        )
    out["blocks"] = blocks
    out["prefix"] = {
        f"first_{p}": {"update_ms": _pct(step[:p]), "update_cpu_ms": _pct(step_cpu[:p])}
        for p in (5000, 20000)
        if p < done
    }
    out["rss_series_mb"] = [[s["frames"], s["rss_mb"]] for s in samples]
    out["tracker_containers_series_mb"] = [
        [s["frames"], s["tracker_containers_mb"]] for s in samples
    ]
    if samples and samples[0]["heap_in_use_mb"] is not None:
        out["heap_in_use_series_mb"] = [[s["frames"], s["heap_in_use_mb"]] for s in samples]
    if len(samples) >= 4:
        f = np.array([s["frames"] for s in samples], float)
        r = np.array([s["rss_mb"] for s in samples], float)
        py = np.array([s["tracker_containers_mb"] for s in samples], float)
        half = f >= f[-1] / 2.0
        slope = float(np.polyfit(f[half], r[half], 1)[0]) * 1e4
        slope_py = float(np.polyfit(f[half], py[half], 1)[0]) * 1e4
        out["rss_slope_second_half_mb_per_10k_frames"] = round(slope, 3)
        out["tracker_containers_slope_mb_per_10k_frames"] = round(slope_py, 3)
        out["rss_slope_less_containers_mb_per_10k_frames"] = round(slope - slope_py, 3)
        out["rss_growth_after_first_sample_mb"] = round(float(r[-1] - r[0]), 2)
        if samples[0]["heap_in_use_mb"] is not None:
            h = np.array([s["heap_in_use_mb"] for s in samples], float)
            out["heap_in_use_slope_mb_per_10k_frames"] = round(
                float(np.polyfit(f[half], h[half], 1)[0]) * 1e4, 3
            )
    # What grows: containers whose length at the end is well past the one at the first
    # sample (the lag window is full long before it), with their length per frame.
    if len(samples) >= 2:
        first, last = samples[0]["lengths"], samples[-1]["lengths"]
        grows = {}
        for name, n_last in last.items():
            n_first = first.get(name, 0)
            if n_last > max(2 * n_first, n_first + 100):
                per = (n_last - n_first) / max(samples[-1]["frames"] - samples[0]["frames"], 1)
                grows[name] = {"len_first": n_first, "len_last": n_last, "per_frame": round(per, 4)}
        for name in grows:
            val = getattr(tr, name, None)
            if val is not None:
                grows[name]["mb_last"] = round(_deep_bytes(val) / 2**20, 3)
        out["growing"] = grows
        out["lengths_first_sample"] = {"frames": samples[0]["frames"], **first}
        out["lengths_last_sample"] = {"frames": samples[-1]["frames"], **last}
    return out


def _make_tracker(tracker_cls, cfg: FusionConfig, fixed_lag_s, find_unused_factor_slots: bool):
    """The tracker; with ``find_unused_factor_slots``, the ISAM2Params it makes have
    ``findUnusedFactorSlots`` on (gtsam.ISAM2Params swapped for the constructor only)."""
    if not find_unused_factor_slots:
        return tracker_cls(cfg, fixed_lag_s=fixed_lag_s)
    import gtsam

    orig = gtsam.ISAM2Params

    def params(*args):
        p = orig(*args)
        p.findUnusedFactorSlots = True
        return p

    gtsam.ISAM2Params = params
    try:
        return tracker_cls(cfg, fixed_lag_s=fixed_lag_s)
    finally:
        gtsam.ISAM2Params = orig


def bench_batch_long(n_frames: int, seed: int = 0, cfg: FusionConfig | None = None) -> dict:
    """Batch smoothing with marginals (:func:`fusion.smoother.smooth`, ``marginals=True``) of
    a synthetic drive: optimize (graph building + LM stages) and marginals seconds apart,
    and the thread CPU time of the whole call."""
    cfg = cfg or FusionConfig()
    m = synthetic_measurements(n_frames, seed=seed, cfg=cfg)
    c0 = time.thread_time()
    t0 = time.perf_counter()
    r = smooth(m, cfg, marginals=True)
    wall = time.perf_counter() - t0
    cpu = time.thread_time() - c0
    return {
        "frames": n_frames,
        "optimize_s": round(r.optimize_s, 3),
        "marginals_s": round(r.marginals_s, 3),
        "total_s": round(r.optimize_s + r.marginals_s, 3),
        "call_wall_s": round(wall, 3),
        "thread_cpu_s": round(cpu, 3),
        "iterations": r.iterations,
        "factors": r.info["factors"],
        "stages": r.info.get("stages"),
        "rss_after_mb": round(rss_mb(), 1),
    }


def _fresh_process(func: str, **kwargs) -> dict:
    """``fusion.bench_long.<func>(**kwargs)`` in a new interpreter; its dict back (or the
    error as a failed part)."""
    code = (
        "import json, sys; from fusion import bench_long as b; "
        f"r = b.{func}(**json.loads(sys.argv[1])); print(json.dumps(r, default=float))"
    )
    t0 = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-c", code, json.dumps(kwargs)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    if res.returncode != 0:
        tail = res.stderr.strip().splitlines()[-3:]
        return {
            "status": "failed",
            "reason": " | ".join(tail) or f"exit {res.returncode}",
            "part_wall_s": round(time.perf_counter() - t0, 1),
        }
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["part_wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def bench_long(quick: bool = False, progress=None) -> dict:
    """The long-drive figures: a one-hour drive (36,000 frames at 10 Hz) tracked with a
    10 s fixed lag; full iSAM2 on 5,000 and 20,000 frames beside it; batch smoothing with
    marginals of 5,000 and 50,000 frames. ``quick``: a 6-minute drive, full iSAM2 on 2,000
    and 5,000, batch 5,000 and 10,000 (a smoke test of the section, not the figures)."""
    online_n, full_ns, batch_ns = (
        (3600, (2000, 5000), (5000, 10000)) if quick else (36000, (5000, 20000), (5000, 50000))
    )
    say = progress or (lambda s: None)
    out: dict = {
        "note": "synthetic drives (fusion.synthetic, seed 0): 10 Hz frames, odometry "
        "and a cross-view row every frame, GPS at 1 Hz; each part in a fresh process. "
        "Wall times on a shared machine are noisy: the thread CPU times beside them "
        "leave out the waiting for a core."
    }
    say(f"bench long: online {online_n} frames, fixed lag 10 s ...")
    out["online_fixed_lag"] = _fresh_process(
        "bench_online_long", n_frames=online_n, fixed_lag_s=10.0
    )
    say(f"bench long: online {online_n} frames, fixed lag 10 s, findUnusedFactorSlots ...")
    out["online_fixed_lag_find_unused_factor_slots"] = _fresh_process(
        "bench_online_long", n_frames=online_n, fixed_lag_s=10.0, find_unused_factor_slots=True
    )
    for n in full_ns:
        say(f"bench long: online {n} frames, full iSAM2 ...")
        out[f"online_full_isam2_{n}"] = _fresh_process(
            "bench_online_long", n_frames=n, fixed_lag_s=None
        )
    for n in batch_ns:
        say(f"bench long: batch {n} frames with marginals ...")
        out[f"batch_{n}"] = _fresh_process("bench_batch_long", n_frames=n)
    out["targets"] = _long_targets(out, batch_ns[-1])
    return out


def _long_targets(out: dict, batch_n: int) -> dict:
    t = LONG_TARGETS
    on = out.get("online_fixed_lag", {})
    p99 = (on.get("update_ms") or {}).get("p99")
    p99_cpu = (on.get("update_cpu_ms") or {}).get("p99")
    slope = on.get("rss_slope_second_half_mb_per_10k_frames")
    big = out.get(f"batch_{batch_n}", {})
    small = out.get("batch_5000", {})
    return {
        "online_update_p99_ms": {
            "target": t["online_step_p99_ms"],
            "wall": p99,
            "cpu": p99_cpu,
            "met": p99 is not None and p99 <= t["online_step_p99_ms"],
        },
        "online_memory_flat": {
            "target_mb_per_10k_frames": t["online_rss_slope_mb_per_10k_frames"],
            "slope": slope,
            "completed": "failure" not in on,
            "met": slope is not None and slope <= t["online_rss_slope_mb_per_10k_frames"],
        },
        # The 30 s target is the 50,000-frame drive's (a quick run's shorter one: no verdict).
        f"batch_{batch_n}_total_s": {
            "target": t["batch_50000_total_s"] if batch_n == 50000 else None,
            "value": big.get("total_s"),
            "met": (big.get("total_s") is not None and big["total_s"] <= t["batch_50000_total_s"])
            if batch_n == 50000
            else None,
        },
        "batch_5000_optimize_s": {
            "target": t["batch_5000_optimize_s"],
            "value": small.get("optimize_s"),
            "total_s": small.get("total_s"),
            "met": small.get("optimize_s") is not None
            and small["optimize_s"] <= t["batch_5000_optimize_s"],
        },
    }
