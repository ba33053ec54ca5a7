"""The whole fit of a preset's sensor figures, with its provenance block."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from sequences.config import parse_config
from sequences.errors import ConfigError, InputError

from ..config import FusionConfig, Provenance
from .common import ODOMETRY_WINDOWS, DriveSource, file_sha256, load_drives, plain_json
from .crossview import fit_adapt_reference, fit_crossview
from .gps import fit_gps
from .odometry import fit_calibrated_long, fit_odometry


def fit_noise(
    drives: Sequence[DriveSource | str | Path],
    base: FusionConfig,
    *,
    name: str | None = None,
    base_name: str | None = None,
    checkpoint: str | Path | None = None,
    command: str | None = None,
    date_utc: str | None = None,
    windows_frames: Sequence[int] = ODOMETRY_WINDOWS,
    correlation: str = "integrated",
    crossview_offset: bool = False,
    claim_model: str = "power",
    score_power: bool = True,
    adapt: bool = True,
    error_model: str | None = None,
) -> tuple[FusionConfig, dict]:
    """Fit every sensor figure of a fusion preset on ``drives`` (with ground truth; the
    cross-view rows in their crossview.csv), keeping ``base``'s other settings.

    Returns ``(config, figures)``: the preset with a provenance block (``command`` as typed,
    ``date_utc`` ISO 8601, default now; ``checkpoint`` the front end the cross-view rows came
    from, recorded with its sha256) whose ``figures`` are the returned ones. Raises
    :class:`InputError` naming the drive (no ground truth, no cross-view rows, rows with a
    covariance that is not positive definite, too few rows for a correlation time) or
    :class:`ConfigError`; nothing is written here (:func:`write_preset`).

    ``crossview_offset``: fit the cross-view errors as a claim-scaled part plus a slowly
    varying offset and write ``crossview.bias`` (enabled) with the scale and correlation
    times of that fit (:mod:`fusion.noise_fit.crossview_bias`). ``claim_model``: ``power``
    (default) fits how far each axis's variance follows the claim and how much of its
    correlation between axes holds; ``scale`` keeps the claim's shape
    (:func:`fusion.noise_fit.crossview.fit_crossview`); with ``score_power`` (and
    ``power``), each axis's variance also follows a fitted power of the row's score.
    ``adapt``: also measure the fit drives' residual variance factors under the fitted
    preset and enable ``crossview.adapt`` with their median as its reference
    (:func:`fusion.noise_fit.crossview.fit_adapt_reference`; not with
    ``crossview_offset``). ``error_model``: how the preset uses the fitted correlation
    times (``crossview.error_model``; default the base's).
    """
    sources = [d if isinstance(d, DriveSource) else DriveSource(Path(d)) for d in drives]
    if not sources:
        raise ConfigError("fit-noise needs at least one drive")
    sha = None
    if checkpoint is not None:
        if not Path(checkpoint).is_file():
            raise InputError(checkpoint, "checkpoint does not exist")
        sha = file_sha256(checkpoint)
    loaded = load_drives(sources, base)
    cv_update, cv_fig = fit_crossview(
        loaded, base, correlation, crossview_offset, claim_model, score_power
    )
    gps_update, gps_fig = fit_gps(loaded, base)
    odo_update, odo_fig = fit_odometry(loaded, base, windows_frames)

    data = base.model_dump(mode="json")
    data["name"] = name or base.name
    data["crossview"].update(cv_update)
    if error_model is not None:
        data["crossview"]["error_model"] = error_model
    if gps_update is not None:
        bias = gps_update.pop("bias")
        data["gps"].update(gps_update)
        data["gps"]["bias"].update(bias)
    if odo_update is not None:
        data["odometry"].update(odo_update)
        cal = base.odometry.scale_calibration
        if cal.enabled and cal.sigma_long_m is not None:
            # The calibrated motions' sigma belongs to the motions as calibrated on these
            # drives by the preset fitted so far: fitted last.
            interim = parse_config(data, FusionConfig, source="fitted preset")
            long, cal_fig = fit_calibrated_long(sources, interim, windows_frames)
            if long is not None:
                data["odometry"]["scale_calibration"]["sigma_long_m"] = long
            odo_fig["scale_calibration"] = cal_fig
    if adapt and not crossview_offset:
        # Measured last: the residuals belong to the batch of the preset as fitted (with
        # the offset they would hold it too: crossview.adapt and crossview.bias exclude
        # each other).
        interim = parse_config(data, FusionConfig, source="fitted preset")
        adapt_update, adapt_fig = fit_adapt_reference(sources, interim)
        data["crossview"].update(adapt_update)
        cv_fig["adapt"] = adapt_fig
    figures = plain_json(
        {
            "inputs": [
                {
                    **s.describe(),
                    "frames": d.m.n_frames,
                    "crossview_rows": int(d.m.cv_frame.size),
                    "gps_fixes": int(d.m.gps_t.size),
                }
                for s, d in zip(sources, loaded, strict=True)
            ],
            "crossview": cv_fig,
            "gps": gps_fig,
            "odometry": odo_fig,
        }
    )
    try:
        ver = version("satfuse")
    except PackageNotFoundError:
        ver = "unknown"
    prov = Provenance(
        command=command or "fusion.noise_fit.fit_noise (Python)",
        date_utc=date_utc or datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        satfuse_version=ver,
        base=base_name or base.name,
        checkpoint=None if checkpoint is None else str(checkpoint),
        checkpoint_sha256=sha,
        drives=[str(s.drive) for s in sources],
        figures=figures,
    )
    data["provenance"] = prov.model_dump(mode="json")
    return parse_config(data, FusionConfig, source="fitted preset"), figures
