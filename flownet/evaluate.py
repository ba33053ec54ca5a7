"""The paper's evaluation: per-frame predictions on a split, the metrics table, the noise
model's calibration and coverage, and figures like the paper's Figure 5.

``evaluate(model, cfg, data, split)`` returns a dict with ``table`` (the paper's metrics),
``coverage`` (95%-ellipse coverage with the scale fitted on the calibration split) and the
per-frame arrays; ``satfuse eval`` writes it as JSON (plus ``frames.csv`` and figures).
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import torch

from sequences.io import atomic_write

from .config import FlownetConfig
from .data import check_batch, collate, open_split
from .metrics import pose_errors, summary_table
from .noise_model import Calibration, coverage, fit_calibration, shaped_covariance


def frame_indices(n_total: int, limit=None, every: int = 1) -> list[int]:
    """Every ``every``-th frame, at most ``limit``: a uniform subset over all drives."""
    idx = list(range(0, n_total, max(1, int(every))))
    return idx if limit is None else idx[:limit]


@torch.no_grad()
def predict_split(model, cfg: FlownetConfig, data: str, split: str, limit=None, batch_size=4,
                  iters=None, progress=True, keep_outputs: int = 0, every: int = 1):  # fmt: skip
    """Run the network over a split: arrays T_pred, T_true, cov_shape, score, valid."""
    from tqdm import tqdm

    ds = open_split(data, split, cfg.model, noise_scale=1.0, seed=cfg.train.seed)
    idx = frame_indices(len(ds), limit, every)
    n = len(idx)
    preds, trues, covs, scores, valids, kept, priors = [], [], [], [], [], [], []
    t0 = time.time()
    for s in tqdm(range(0, n, batch_size), disable=not progress, desc=f"eval {split}"):
        items = [ds[i] for i in idx[s : s + batch_size]]
        batch = collate(items)
        check_batch(batch, cfg.model, data)
        out = model(
            batch["ground"], batch["K"], batch["camera_height_m"], batch["satellite"], iters=iters
        )
        preds.append(out["pose"].numpy())
        trues.append(batch["T_prior_cam"].numpy().astype(float))
        covs.append(shaped_covariance(out["cov_raw"].numpy(), out["n_eff"].numpy()))
        from .inference import frame_scores

        scores.append(frame_scores(out))
        valids.append(out["pose_valid"][:, -1].numpy())
        if "T_w_prior" in batch:
            priors.append(batch["T_w_prior"].numpy())
        for j in range(len(items)):
            if len(kept) < keep_outputs:
                kept.append((items[j], {k: _pick(v, j) for k, v in out.items()}))
    return {
        "T_pred": np.concatenate(preds),
        "T_true": np.concatenate(trues),
        "cov_shape": np.concatenate(covs),
        "score": np.concatenate(scores),
        "valid": np.concatenate(valids),
        "T_w_prior": np.concatenate(priors) if priors else None,
        "seconds_per_frame": (time.time() - t0) / max(n, 1),
        "kept": kept,
        "indices": np.asarray(idx),
    }


def _pick(v, j):
    if isinstance(v, list):
        return [x[j] for x in v]
    if isinstance(v, torch.Tensor) and v.dim() > 0:
        return v[j]
    return v


def evaluate(model, cfg, data, split, limit=None, batch_size=4, iters=None, calibrate_on="val",
             calibration_frames=256, calibration: Calibration | None = None, viz=0, out_dir=None,
             progress=True, extra: dict | None = None,
             every: int = 1):  # fmt: skip
    """The table (+ coverage with a scale fitted on ``calibrate_on``) for one split."""
    res = predict_split(
        model, cfg, data, split, limit, batch_size, iters, progress, keep_outputs=viz, every=every
    )
    ok = res["valid"].astype(bool)
    errs = pose_errors(res["T_pred"][ok], res["T_true"][ok])
    table = summary_table(errs)
    table["degenerate_frames"] = int((~ok).sum())
    table["seconds_per_frame"] = res["seconds_per_frame"]
    result = {"split": split, "table": table, "every": every, "limit": limit, **(extra or {})}
    if calibration is None and calibrate_on:
        cal = predict_split(
            model, cfg, data, calibrate_on, calibration_frames, batch_size, iters, progress
        )
        v = cal["valid"].astype(bool)
        calibration = fit_calibration(cal["cov_shape"][v], cal["T_pred"][v], cal["T_true"][v])
        result["calibration"] = {
            "split": calibrate_on,
            "frames": int(v.sum()),
            **calibration.as_dict(),
        }
    if calibration is not None:
        result["coverage"] = coverage(
            calibration.apply(res["cov_shape"][ok]), res["T_pred"][ok], res["T_true"][ok]
        )
        result.update(calibration.as_dict())
    result["frames"] = res
    if out_dir is not None:
        write_outputs(Path(out_dir), result, errs)
        if viz:
            from .viz import figure5

            for k, (item, out) in enumerate(res["kept"]):
                figure5(item, out, cfg.model, Path(out_dir) / f"fig5_{split}_{k:03d}.png")
    return result


def write_outputs(out_dir: Path, result: dict, errs: dict) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    public = {k: v for k, v in result.items() if k != "frames"}
    with atomic_write(out_dir / f"metrics_{result['split']}.json") as f:
        json.dump(public, f, indent=2)
    fr = result["frames"]
    with atomic_write(out_dir / f"frames_{result['split']}.csv", newline="") as f:
        w = csv.writer(f)
        w.writerow(["pred_fwd_m", "pred_left_m", "pred_yaw_rad", "true_fwd_m", "true_left_m",
                    "true_yaw_rad", "score", "valid"])  # fmt: skip
        for p, t, s, v in zip(fr["T_pred"], fr["T_true"], fr["score"], fr["valid"], strict=True):
            w.writerow([f"{x:.4f}" for x in (*p, *t, s)] + [int(v)])


def evaluate_cli(args) -> dict:
    """Handler body of ``satfuse eval``."""
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.method == "ipm-ncc":
        from .baseline_ipm import evaluate_baseline

        return evaluate_baseline(args)
    from .inference import load_model

    model = load_model(args.checkpoint)
    cfg = model.flownet_config
    switches = {"no-confidence": {"use_confidence": False},
                "zero-flow-init": {"init_flow_from_correlation": False}}  # fmt: skip
    for name in getattr(args, "inference_ablation", []) or []:
        # The forward pass reads these flags from model.cfg at every call; weights unchanged.
        model.cfg = model.cfg.model_copy(update=switches[name])
        cfg = cfg.model_copy(update={"model": model.cfg})
    calibration = model.calibration if not args.calibrate_on else None
    return evaluate(model, cfg, args.data, args.split, limit=args.limit, batch_size=args.batch_size,
                    iters=args.iters, calibrate_on=args.calibrate_on or None,
                    calibration_frames=args.calibration_frames, calibration=calibration, viz=args.viz,
                    out_dir=args.out, every=args.every,
                    extra={"inference_ablation": list(getattr(args, "inference_ablation", []))})  # fmt: skip
