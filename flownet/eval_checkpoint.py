"""``satfuse eval``'s library: a checkpoint over the splits and orientations asked for, or
the classical IPM + NCC baseline through the same table.

:func:`evaluate_checkpoint` loads the network (plus a refinement stage, inference-time
ablations, test-time augmentation), runs :func:`flownet.evaluate.evaluate` once per
(split, orientation) and formats the paper's table; :func:`evaluate_ipm_ncc` runs
:func:`flownet.baseline_ipm.localize_ipm_ncc` over a split.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sequences.errors import ConfigError

from .baseline_ipm import localize_ipm_ncc
from .config import load_flownet_config
from .data import EVAL_SEED, open_split
from .eval_outputs import open_crossview_drive, write_outputs, write_split_crossview
from .evaluate import EvalOptions, eval_runs, evaluate, frame_indices, paper_table_name
from .inference import load_model
from .metrics import format_paper_table, pose_errors, summary_table
from .tta import MirrorAveraged, check_tta
from .two_stage import load_refiner

#: ``inference_ablation`` names: the model-config switch each one flips (weights unchanged)
INFERENCE_ABLATIONS = {
    "no-confidence": {"use_confidence": False},
    "zero-flow-init": {"init_flow_from_correlation": False},
    "full-res-pose": {"pose_from_full_res": True},
}


def evaluate_checkpoint(
    checkpoint,
    data: str,
    splits: str,
    options: EvalOptions | None = None,
    *,
    orientation: str = "aligned",
    heading_hypotheses: int = 16,
    rotation_range_deg: float = 180.0,
    refine=None,
    inference_ablation: tuple[str, ...] = (),
    tta: str = "none",
    crossview_drive=None,
    device="auto",
    precision: str = "fp32",
) -> dict:
    """Every run of :func:`flownet.evaluate.eval_runs` (``splits`` comma-separated,
    ``orientation`` aligned | unknown | both) for the network in ``checkpoint``.

    ``options`` applies to every run (its heading fields are set per run); with no
    ``options.calibrate_on`` the checkpoint's embedded calibration is used. Returns the first
    run's result with ``runs`` (every run's, by name), ``paper_table`` (text) and, with
    ``crossview_drive``, ``crossview_csv`` (the estimates written into that drive).
    ``device`` (auto | cpu | cuda[:N]) and ``precision`` (fp32 | bf16 | fp16): where and how
    the network runs (flownet/device.py)."""
    options = options or EvalOptions()
    model = load_model(checkpoint, device=device, precision=precision)
    device_used = model.device
    cfg = model.flownet_config
    refiner = load_refiner(refine, model) if refine else None
    for name in inference_ablation:
        # The forward pass reads these flags from model.cfg at every call; weights unchanged.
        model.cfg = model.cfg.model_copy(update=INFERENCE_ABLATIONS[name])
        cfg = cfg.model_copy(update={"model": model.cfg})
    if tta == "mirror":
        check_tta(tta, refining=refiner is not None)
        model = MirrorAveraged(model)
    calibration = model.calibration if not options.calibrate_on else None
    runs = eval_runs(
        splits, orientation, heading_hypotheses, rotation_range_deg, cfg.model.camera_model
    )
    target = None
    if crossview_drive:  # checked before the network runs, not after the whole eval
        target = open_crossview_drive(crossview_drive, data, runs)
    extra = {
        "inference_ablation": list(inference_ablation),
        "tta": tta,
        "device": str(device_used),
        "precision": precision,
        **(
            {"refine": refiner.path, "refine_shares_ground": refiner.shares_ground}
            if refiner
            else {}
        ),
        **(options.extra or {}),
    }
    results = {}
    for run in runs:
        run_options = dataclasses.replace(
            options,
            rotation_range_deg=run["rotation_range_deg"],
            heading_hypotheses=run["heading_hypotheses"],
            name=run["name"],
            extra=extra,
        )
        results[run["name"]] = evaluate(
            model, cfg, data, run["split"], run_options, calibration=calibration, refiner=refiner
        )
    first = next(iter(results.values()))
    if target is not None:
        first["crossview_csv"] = write_split_crossview(target, first)
    table_name = paper_table_name(data, cfg.model.camera_model)
    first["runs"] = results
    first["paper_table"] = format_paper_table(
        table_name, {k: r["table"] for k, r in results.items()}
    )
    return first


def evaluate_ipm_ncc(
    data: str,
    split: str,
    config: str | None = None,
    limit: int | None = None,
    every: int = 1,
    out_dir=None,
) -> dict:
    """The IPM + NCC baseline on ``split`` (sizes from the flownet preset ``config``, default
    cpu-small): the same table as the network's."""
    cfg = load_flownet_config(config or "cpu-small")
    if cfg.model.camera_model != "pinhole":
        raise ConfigError("eval: the ipm-ncc baseline projects pinhole images only")
    ds = open_split(data, split, cfg.model, noise_scale=1.0, seed=EVAL_SEED)
    idx = frame_indices(len(ds), limit, every)
    n = len(idx)
    preds, trues, scores = [], [], []
    t0 = time.time()
    for i in tqdm(idx, desc=f"ipm-ncc {split}"):
        it = ds[i]
        T, s = localize_ipm_ncc(
            it["ground"], it["K"], it["camera_height_m"], it["satellite"], float(it["m_per_px"])
        )
        preds.append(T)
        trues.append(np.asarray(it["T_prior_cam"], float))
        scores.append(s)
    T_pred, T_true = np.stack(preds), np.stack(trues)
    errs = pose_errors(T_pred, T_true)
    table = summary_table(errs)
    table["seconds_per_frame"] = (time.time() - t0) / max(n, 1)
    result = {
        "split": split,
        "method": "ipm-ncc",
        "table": table,
        "every": every,
        "frames": {
            "T_pred": T_pred,
            "T_true": T_true,
            "score": np.asarray(scores),
            "valid": np.ones(n, bool),
        },
    }
    if out_dir:
        write_outputs(Path(out_dir), result, errs)
    return result
