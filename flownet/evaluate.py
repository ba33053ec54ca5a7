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

from sequences.errors import ConfigError, InputError
from sequences.frames import wrap_angle
from sequences.io import atomic_write

from .config import FlownetConfig
from .data import EVAL_SEED, check_batch, collate, open_split
from .metrics import format_paper_table, pose_errors, summary_table
from .noise_model import Calibration, coverage, fit_calibration, shaped_covariance


def hypothesis_rolls(width_px: int, n_hypotheses: int) -> list[int]:
    """Columns by which hypothesis k rolls the panorama to the right: ``-round(k W / N)``,
    i.e. the camera's yaw relative to the prior is turned by ``-2 pi k / N`` (about), so that
    one hypothesis lies within ``pi / N`` of the network's trained (aligned) range."""
    if n_hypotheses < 1:
        raise ValueError(f"need at least one heading hypothesis, got {n_hypotheses}")
    return [-int(round(k * width_px / n_hypotheses)) for k in range(n_hypotheses)]


def roll_to_yaw_rad(roll_px, width_px: int):
    """Counter-clockwise yaw change of a panorama rolled right by ``roll_px`` columns (the
    centre column then looks at what column ``c - roll`` saw: ``2 pi roll / W`` to the left)."""
    return 2 * np.pi * np.asarray(roll_px, dtype=float) / width_px


def roll_columns(images: torch.Tensor, roll_px) -> torch.Tensor:
    """``torch.roll(images[b], roll_px[b], dims=-1)`` for each frame ``b`` of the batch."""
    W = images.shape[-1]
    r = torch.as_tensor(np.asarray(roll_px), dtype=torch.long).view(-1, 1)
    cols = (torch.arange(W).view(1, -1) - r) % W  # (B, W): out[..., j] = in[..., j - r]
    index = cols.view(-1, 1, 1, W).expand(-1, images.shape[1], images.shape[2], -1)
    return torch.gather(images, -1, index.to(images.device))


HEADING_SELECTS = ("correlation", "score", "residual")


@torch.no_grad()
def heading_search(model, ground, K, camera_height_m, satellite, n_hypotheses: int,
                   iters=None, select: str = "correlation", refine: int = 1) -> dict:  # fmt: skip
    """Unknown orientation: run the network on ``n_hypotheses`` rolls of each panorama, then
    once more for each of the ``refine`` best, on the panorama rolled so that the candidate's
    heading is aligned, and keep the best refined answer per frame.

    Hypothesis k rolls the panorama right by ``r_k`` columns (:func:`hypothesis_rolls`), which
    turns the camera's yaw by ``d_k = 2 pi r_k / W``; the network estimates the rolled camera's
    pose ``(f, l, yaw_k)``, so the original camera is at ``(f, l, yaw_k - d_k)`` (a roll about
    the panorama's own centre moves no pixel's ground point: the position is unchanged). The
    best hypothesis has the largest feature agreement at its answer
    (:func:`~flownet.inference.matched_correlation`, ``select="correlation"``), the highest
    mean confidence over the seen BEV cells (``"score"``) or the smallest position variance of
    the Procrustes fit (``"residual"``), the same measure ranking the refined candidates. A
    hypothesis is up to ``pi / N`` off the network's trained range; a refinement pass puts a
    candidate's heading at the centre of it, so the final answer is the aligned network's
    (``refine=0``: the best hypothesis's own answer). Returns ``pose`` (B, 3) float64 with
    the recovered yaw, ``cov_raw``, ``n_eff``, ``score``, ``valid`` of the answer, ``best``
    (B,) the index of its hypothesis, ``pose_search`` (B, 3) that hypothesis's pose, and
    ``scores``, ``merits``, ``yaws_rad`` (B, N) of every hypothesis.
    """
    from .inference import frame_scores, matched_correlation

    if select not in HEADING_SELECTS:
        raise ValueError(f"select must be one of {HEADING_SELECTS}, got {select!r}")
    W = ground.shape[-1]
    rolls = hypothesis_rolls(W, n_hypotheses)

    def one_pass(images, roll_px):
        out = model(images, K, camera_height_m, satellite, iters=iters)
        pose = out["pose"].detach().to(torch.float64).numpy().copy()
        pose[:, 2] = wrap_angle(pose[:, 2] - roll_to_yaw_rad(roll_px, W))
        S = np.asarray(frame_scores(out), float)
        if select == "correlation":
            merit = matched_correlation(out, model.cfg)
        elif select == "score":
            merit = S
        else:
            cov = out["cov_raw"].numpy()
            merit = -(cov[:, 0, 0] + cov[:, 1, 1])
        return pose, out["cov_raw"].numpy(), out["n_eff"].numpy(), S, merit, out

    def stacked(results):
        """(B, N, ...) arrays of pose, cov, n_eff, score, merit, valid over passes."""
        rows = [(*r[:5], r[5]["pose_valid"][:, -1].numpy()) for r in results]
        cols = list(zip(*rows, strict=True))
        P, C, E, S, M, V = (np.stack(c, 1) for c in cols)
        return P, C, E, S, M.astype(float), V.astype(bool)

    def usable(M, V):
        """Merits with invalid passes (degenerate weights, non-finite) ranked last."""
        return np.where(V & np.isfinite(M), M, -np.inf)

    P, C, E, S, M, V = stacked([one_pass(torch.roll(ground, r, dims=-1), r) for r in rolls])
    b = np.arange(P.shape[0])
    best = np.argmax(usable(M, V), axis=1)
    res = {"best": best, "scores": S, "merits": M, "yaws_rad": P[..., 2],
           "rolls_px": np.asarray(rolls)}  # fmt: skip
    if refine > 0:
        # The top candidates again, each rolled so that its heading is aligned (a roll whose
        # turn d = 2 pi r / W cancels the candidate's yaw); the final answer is the refined
        # candidate the features agree with best. On 50 synthetic test frames the right
        # heading (nearest hypothesis) ranked first for 56 % and in the top 3 for 90 %, but
        # re-ranking the top 3 after refinement chose no better than the first alone.
        top = np.argsort(-usable(M, V), axis=1)[:, :refine]
        passes = []
        for j in range(top.shape[1]):
            r = -np.round(P[b, top[:, j], 2] * W / (2 * np.pi)).astype(int)
            passes.append(one_pass(roll_columns(ground, r), r))
        Pr, Cr, Er, Sr, Mr, Vr = stacked(passes)
        Vr &= V[b[:, None], top]
        j = np.argmax(usable(Mr, Vr), axis=1)
        best = top[b, j]
        # a refined pass that failed (degenerate weights) falls back to the search's answer
        ok = Vr[b, j]
        res.update(best=best, pose=np.where(ok[:, None], Pr[b, j], P[b, best]),
                   cov_raw=np.where(ok[:, None, None], Cr[b, j], C[b, best]),
                   n_eff=np.where(ok, Er[b, j], E[b, best]),
                   score=np.where(ok, Sr[b, j], S[b, best]), valid=ok | V[b, best])  # fmt: skip
    else:
        res.update(pose=P[b, best], cov_raw=C[b, best], n_eff=E[b, best], score=S[b, best],
                   valid=V[b, best])  # fmt: skip
    res["pose_search"] = P[b, best]
    return res


def frame_indices(n_total: int, limit=None, every: int = 1) -> list[int]:
    """Every ``every``-th frame, at most ``limit``: a uniform subset over all drives."""
    idx = list(range(0, n_total, max(1, int(every))))
    return idx if limit is None else idx[:limit]


@torch.no_grad()
def predict_split(model, cfg: FlownetConfig, data: str, split: str, limit=None, batch_size=4,
                  iters=None, progress=True, keep_outputs: int = 0, every: int = 1,
                  rotation_range_deg: float = 0.0, heading_hypotheses: int = 0,
                  heading_select: str = "correlation", heading_refine: int = 1,
                  spread: bool = False, refiner=None):  # fmt: skip
    """Run the network over a split: arrays T_pred, T_true, cov_shape, score, valid.

    ``refiner`` (:class:`flownet.two_stage.Refiner`) runs a refinement stage on a patch re-cut
    at each first-stage estimate; the poses and covariances returned are then the refined ones
    (the first stage's in ``T_coarse``).

    ``spread`` spreads ``limit`` frames uniformly over the split (every ``len // limit``-th)
    instead of taking the first ``limit`` (which are the first drive or two: one town).

    ``rotation_range_deg`` rolls each panorama by a random heading (reproducible per frame);
    ``heading_hypotheses`` N > 0 estimates through :func:`heading_search` (the yaw is then
    recovered over the full circle; ``best_hypothesis`` is returned per frame)."""
    from tqdm import tqdm

    from .inference import frame_scores

    ds = open_split(data, split, cfg.model, noise_scale=1.0, seed=EVAL_SEED,
                    rotation_range_deg=rotation_range_deg)  # fmt: skip
    if spread and limit:
        every = max(1, len(ds) // int(limit))
    idx = frame_indices(len(ds), limit, every)
    n = len(idx)
    fine_ds = None
    if refiner is not None:
        if heading_hypotheses:
            raise ConfigError("eval: a refinement stage works with a known heading only")
        fine_ds = open_split(data, split, refiner.cfg.model, noise_scale=1.0, seed=EVAL_SEED)
        if not hasattr(fine_ds, "satellite_at"):
            raise ConfigError(f"eval: {data} cannot re-cut patches for a refinement stage")
    preds, trues, covs, scores, valids, kept, priors, best = [], [], [], [], [], [], [], []
    coarse, refined = [], []
    t0 = time.time()
    for s in tqdm(range(0, n, batch_size), disable=not progress, desc=f"eval {split}"):
        items = [ds[i] for i in idx[s : s + batch_size]]
        batch = collate(items)
        check_batch(batch, cfg.model, data)
        args = (batch["ground"], batch["K"], batch["camera_height_m"], batch["satellite"])
        if heading_hypotheses:
            hs = heading_search(model, *args, n_hypotheses=heading_hypotheses, iters=iters,
                                select=heading_select, refine=heading_refine)  # fmt: skip
            preds.append(hs["pose"])
            covs.append(shaped_covariance(hs["cov_raw"], hs["n_eff"]))
            scores.append(hs["score"])
            valids.append(hs["valid"])
            best.append(hs["best"])
        else:
            out = first = model(*args, iters=iters)
            if fine_ds is not None:
                from .two_stage import refine

                def recut(j, centre, here=idx[s : s + batch_size]):
                    return fine_ds.satellite_at(here[j], centre)

                coarse.append(out["pose"].numpy())
                out = refine(refiner, out, *args[:3], recut)
                preds.append(out["T_prior_cam"])
                covs.append(out["cov_shape"])
                refined.append(out["refined"])
                valids.append(out["valid"])
            else:
                preds.append(out["pose"].numpy())
                covs.append(shaped_covariance(out["cov_raw"].numpy(), out["n_eff"].numpy()))
                valids.append(out["pose_valid"][:, -1].numpy())
            scores.append(frame_scores(out))
            for j in range(len(items)):
                if len(kept) < keep_outputs:
                    # the first stage's outputs: they belong to the item's own patch
                    kept.append((items[j], {k: _pick(v, j) for k, v in first.items()}))
        trues.append(batch["T_prior_cam"].numpy().astype(float))
        if "T_w_prior" in batch:
            priors.append(batch["T_w_prior"].numpy())
    return {
        "best_hypothesis": np.concatenate(best) if best else None,
        "T_pred": np.concatenate(preds),
        "T_true": np.concatenate(trues),
        "cov_shape": np.concatenate(covs),
        "score": np.concatenate(scores),
        "valid": np.concatenate(valids),
        "T_w_prior": np.concatenate(priors) if priors else None,
        "T_coarse": np.concatenate(coarse) if coarse else None,
        "refined": np.concatenate(refined) if refined else None,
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
             every: int = 1, rotation_range_deg: float = 0.0,
             heading_hypotheses: int = 0, name: str | None = None,
             heading_select: str = "correlation", heading_refine: int = 1,
             refiner=None):  # fmt: skip
    """The table (+ coverage with a scale fitted on ``calibrate_on``) for one split.

    ``name`` labels the outputs (``metrics_<name>.json``; default the split)."""
    res = predict_split(
        model,
        cfg,
        data,
        split,
        limit,
        batch_size,
        iters,
        progress,
        keep_outputs=viz,
        every=every,
        rotation_range_deg=rotation_range_deg,
        heading_hypotheses=heading_hypotheses,
        heading_select=heading_select,
        heading_refine=heading_refine,
        refiner=refiner,
    )
    ok = res["valid"].astype(bool)
    errs = pose_errors(res["T_pred"][ok], res["T_true"][ok])
    table = summary_table(errs)
    table["degenerate_frames"] = int((~ok).sum())
    if res["refined"] is not None:  # frames the refinement's own solve answered
        table["refined_frames"] = int(res["refined"][ok].sum())
    table["seconds_per_frame"] = res["seconds_per_frame"]
    result = {"split": split, "name": name or split, "table": table, "every": every,
              "limit": limit, "rotation_range_deg": rotation_range_deg,
              "heading_hypotheses": heading_hypotheses,
              **({"heading_select": heading_select, "heading_refine": heading_refine}
                 if heading_hypotheses else {}),
              **(extra or {})}  # fmt: skip
    if calibration is None and calibrate_on:
        cal = predict_split(
            model,
            cfg,
            data,
            calibrate_on,
            calibration_frames,
            batch_size,
            iters,
            progress,
            rotation_range_deg=rotation_range_deg,
            heading_hypotheses=heading_hypotheses,
            heading_select=heading_select,
            heading_refine=heading_refine,
            # over all of val's towns: the first frames are one drive of one town
            spread=True,
            refiner=refiner,
        )
        v = cal["valid"].astype(bool)
        calibration = fit_calibration(cal["cov_shape"][v], cal["T_pred"][v], cal["T_true"][v])
        result["calibration"] = {
            "split": calibrate_on,
            "frames": int(v.sum()),
            **calibration.as_dict(),
        }
    if calibration is not None:
        # per frame, in the query patch's (forward, left, yaw) axes: what a crossview.csv needs
        res["cov_calibrated"] = calibration.apply(res["cov_shape"])
        result["coverage"] = coverage(
            res["cov_calibrated"][ok], res["T_pred"][ok], res["T_true"][ok]
        )
        result.update(calibration.as_dict())
    result["frames"] = res
    if out_dir is not None:
        write_outputs(Path(out_dir), result, errs)
        if viz:
            from .viz import figure5

            for k, (item, out) in enumerate(res["kept"]):
                figure5(
                    item,
                    out,
                    cfg.model,
                    Path(out_dir) / f"fig5_{(name or split).replace(' ', '_')}_{k:03d}.png",
                )
    return result


def write_outputs(out_dir: Path, result: dict, errs: dict) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    public = {k: v for k, v in result.items() if k != "frames"}
    name = result.get("name", result["split"]).replace(" ", "_")
    with atomic_write(out_dir / f"metrics_{name}.json") as f:
        json.dump(public, f, indent=2)
    fr = result["frames"]
    with atomic_write(out_dir / f"frames_{name}.csv", newline="") as f:
        w = csv.writer(f)
        first = fr.get("T_coarse")  # a refined run: the first stage's poses too
        w.writerow(["pred_fwd_m", "pred_left_m", "pred_yaw_rad", "true_fwd_m", "true_left_m",
                    "true_yaw_rad", "score", "valid"]
                   + (["first_fwd_m", "first_left_m", "first_yaw_rad"] if first is not None
                      else []))  # fmt: skip
        for k, (p, t, s, v) in enumerate(
            zip(fr["T_pred"], fr["T_true"], fr["score"], fr["valid"], strict=True)
        ):
            extra = [f"{x:.4f}" for x in first[k]] if first is not None else []
            w.writerow([f"{x:.4f}" for x in (*p, *t, s)] + [int(v)] + extra)


def evaluate_cli(args) -> dict:
    """Handler body of ``satfuse eval``."""
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.method == "ipm-ncc":
        from sequences.errors import ConfigError

        from .baseline_ipm import evaluate_baseline
        from .config import load_flownet_config

        if load_flownet_config(args.config or "cpu-small").model.camera_model != "pinhole":
            raise ConfigError("eval: the ipm-ncc baseline projects pinhole images only")

        return evaluate_baseline(args)
    from .inference import load_model

    model = load_model(args.checkpoint)
    cfg = model.flownet_config
    refiner = None
    if args.refine:
        from .two_stage import load_refiner

        refiner = load_refiner(args.refine, model)
    switches = {"no-confidence": {"use_confidence": False},
                "zero-flow-init": {"init_flow_from_correlation": False},
                "full-res-pose": {"pose_from_full_res": True}}  # fmt: skip
    for name in args.inference_ablation:
        # The forward pass reads these flags from model.cfg at every call; weights unchanged.
        model.cfg = model.cfg.model_copy(update=switches[name])
        cfg = cfg.model_copy(update={"model": model.cfg})
    if args.tta == "mirror":
        from .tta import MirrorAveraged, check_tta

        check_tta(args.tta, refining=refiner is not None)
        model = MirrorAveraged(model)
    calibration = model.calibration if not args.calibrate_on else None
    runs = eval_runs(args.split, orientation_of(args), args.heading_hypotheses,
                     args.rotation_range_deg, cfg.model.camera_model)  # fmt: skip
    target = None
    if args.crossview_drive:  # checked before the network runs, not after the whole eval
        target = open_crossview_drive(args.crossview_drive, args.data, runs)
    results = {}
    for run in runs:
        results[run["name"]] = evaluate(
            model, cfg, args.data, run["split"], limit=args.limit, batch_size=args.batch_size,
            iters=args.iters, calibrate_on=args.calibrate_on or None,
            calibration_frames=args.calibration_frames, calibration=calibration, viz=args.viz,
            out_dir=args.out, every=args.every, rotation_range_deg=run["rotation_range_deg"],
            heading_hypotheses=run["heading_hypotheses"], name=run["name"],
            heading_select=args.heading_select, heading_refine=args.heading_refine,
            extra={"inference_ablation": list(args.inference_ablation), "tta": args.tta,
                   **({"refine": refiner.path, "refine_shares_ground": refiner.shares_ground}
                      if refiner else {})},
            refiner=refiner,
        )  # fmt: skip
    first = next(iter(results.values()))
    if target is not None:
        first["crossview_csv"] = write_split_crossview(target, first)
    table_name = paper_table_name(args.data, cfg.model.camera_model)
    first["runs"] = results
    first["paper_table"] = format_paper_table(
        table_name, {k: r["table"] for k, r in results.items()}
    )
    return first


def open_crossview_drive(drive: str | Path, data: str, runs: list[dict]):
    """The drive of ``eval --crossview-drive``, which ``satfuse export-drive`` must have written
    from the one split evaluated (:class:`sequences.split_drive.SplitDrive`)."""
    from sequences.split_drive import SPLIT_DRIVE_FILE, read_split_drive

    if len(runs) > 1:
        raise ConfigError("eval --crossview-drive: give one split (the drive's)")
    sd = read_split_drive(drive)
    split = runs[0]["split"]
    if Path(sd.meta["source"]) != Path(data).resolve() or sd.meta["split"] != split:
        raise InputError(
            Path(drive) / SPLIT_DRIVE_FILE,
            f"exported from {sd.meta['source']} split {sd.meta['split']}, not {data} {split}",
        )
    return sd


def write_split_crossview(split_drive, result: dict) -> Path:
    """``DRIVE/crossview.csv`` from one split's run (:func:`open_crossview_drive`): the
    calibrated estimates as vehicle poses in the drive's world
    (:func:`sequences.split_drive.crossview_rows_for_split`); degenerate frames left out."""
    from sequences.sidecars import write_crossview_csv
    from sequences.split_drive import crossview_rows_for_split

    fr = result["frames"]
    if fr.get("cov_calibrated") is None:
        raise ConfigError(
            "eval --crossview-drive: the covariances need a calibration (--calibrate-on a "
            "split, or a checkpoint exported with one)"
        )
    ok = fr["valid"].astype(bool)
    rows = crossview_rows_for_split(split_drive, fr["indices"][ok], fr["T_pred"][ok], fr["T_true"][ok],
                                    fr["cov_calibrated"][ok], fr["score"][ok])  # fmt: skip
    path = split_drive.drive.path / "crossview.csv"
    write_crossview_csv(path, rows)
    return path


def orientation_of(args) -> str:
    """``satfuse eval``'s orientation: ``--unknown-orientation`` is ``--orientation unknown``."""
    return "unknown" if args.unknown_orientation else args.orientation


def eval_runs(splits: str, orientation: str, heading_hypotheses: int, rotation_range_deg: float,
              camera_model: str) -> list[dict]:  # fmt: skip
    """One run per (split, orientation): ``--split a,b`` and ``--orientation both`` multiply.
    Unknown orientation rolls each panorama by a random heading in +-``rotation_range_deg``
    and searches ``heading_hypotheses`` headings; names are ``<split>`` for pinhole data,
    ``<split> aligned`` / ``<split> unknown`` for panoramas (the rows of the paper's Table 3)."""
    from sequences.errors import ConfigError

    if orientation not in ("aligned", "unknown", "both"):
        raise ConfigError(f"eval: orientation must be aligned, unknown or both, got {orientation}")
    if orientation != "aligned" and camera_model != "panorama":
        raise ConfigError("eval: unknown orientation needs a panorama network (camera_model)")
    if orientation != "aligned" and heading_hypotheses < 1:
        raise ConfigError("eval: unknown orientation needs --heading-hypotheses >= 1")
    kinds = ["aligned", "unknown"] if orientation == "both" else [orientation]
    runs = []
    for split in [s for s in splits.split(",") if s]:
        for kind in kinds:
            unknown = kind == "unknown"
            runs.append({
                "split": split,
                "name": f"{split} {kind}" if camera_model == "panorama" else split,
                "rotation_range_deg": rotation_range_deg if unknown else 0.0,
                "heading_hypotheses": heading_hypotheses if unknown else 0,
            })  # fmt: skip
    if not runs:
        raise ConfigError("eval: --split names no split")
    return runs


def paper_table_name(data: str, camera_model: str) -> str:
    """Which of the paper's tables a data set's rows belong in (by its folder's layout)."""
    data = data.split(",")[0]  # val/test come from the first folder
    if data.startswith("synthetic"):
        return "vigor" if camera_model == "panorama" else "kitti"
    from sequences.crossview_dataset import dataset_layout

    layout = dataset_layout(data)
    if layout in ("vigor", "ford", "oxford"):
        return layout
    return "vigor" if camera_model == "panorama" else "kitti"
