"""A fitted preset checked against a checkpoint, written as YAML, and summed up in lines."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from sequences.io import atomic_write

from ..config import FusionConfig
from .common import AXES, file_sha256


def check_provenance(
    cfg: FusionConfig, preset_name: str, checkpoint: str | Path | None
) -> str | None:
    """A warning line (without the ``warning:`` prefix) when ``cfg`` has no provenance, or
    when ``checkpoint`` is given and is not the one its figures were fitted for; None when
    all is well (or the checkpoint cannot be read: the command that uses it says so)."""
    p = cfg.provenance
    if p is None:
        return (
            f"fusion preset '{preset_name}' is not fitted from data: its noise figures are "
            "hand-set (`satfuse fit-noise` fits them)"
        )
    if checkpoint is None or not Path(checkpoint).is_file():
        return None
    sha = file_sha256(checkpoint)
    if sha == p.checkpoint_sha256:
        return None
    fitted = (
        f"checkpoint {p.checkpoint} (sha256 {p.checkpoint_sha256[:12]})"
        if p.checkpoint_sha256
        else "no recorded checkpoint"
    )
    return (
        f"fusion preset '{preset_name}' was fitted for {fitted}, not for {checkpoint} "
        f"(sha256 {sha[:12]}): its cross-view figures belong to another front end"
    )


def _dumper():
    import yaml

    class PresetDumper(yaml.SafeDumper):
        """Block style, except small mappings and lists of numbers on one line (the per-axis
        blocks, the odometry's (a, b) pairs)."""

    def number(v) -> bool:
        return v is None or isinstance(v, bool | int | float)

    def rep_dict(dumper, data):
        flow = 0 < len(data) <= 4 and all(number(v) for v in data.values())
        return dumper.represent_mapping("tag:yaml.org,2002:map", data, flow_style=flow)

    def rep_list(dumper, data):
        flow = len(data) <= 8 and all(number(v) for v in data)
        return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)

    PresetDumper.add_representer(dict, rep_dict)
    PresetDumper.add_representer(list, rep_list)
    return PresetDumper


def write_preset(path: str | Path, cfg: FusionConfig, header_lines: Sequence[str]) -> None:
    """Write ``cfg`` as a fusion preset YAML (atomically), the whole config in the order of
    the schema, under a comment header: ``header_lines``, the command that made it, and
    that it is regenerated rather than edited. :func:`fusion.config.load_fusion_config`
    reads it back equal to ``cfg``."""
    import yaml

    lines = list(header_lines)
    if cfg.provenance is not None:
        lines += [
            f"Made by: {cfg.provenance.command}",
            f"On {cfg.provenance.date_utc}, satfuse {cfg.provenance.satfuse_version}.",
        ]
    lines.append(
        "Do not edit by hand: re-run the command (provenance.figures holds the "
        "measurements behind each number)."
    )
    header = "".join(f"# {line}\n" for text in lines for line in text.splitlines())
    body = yaml.dump(
        cfg.model_dump(mode="json"),
        Dumper=_dumper(),
        sort_keys=False,
        allow_unicode=True,
        width=100,
    )
    with atomic_write(path) as f:
        f.write(header + body)


def summary_lines(cfg: FusionConfig, figures: dict) -> list[str]:
    """A short table of the fitted numbers, for the command's output."""
    c, g, o = cfg.crossview, cfg.gps, cfg.odometry
    cv, gf, of = figures["crossview"], figures["gps"], figures["odometry"]

    def ax(v) -> str:
        return "  ".join(f"{k[:3]} {x:.4g}" for k, x in zip(AXES, v, strict=True))

    fail = cv["gross_failures"]
    med = fail["median_m"]
    out = [
        f"fitted on {len(figures['inputs'])} drives: {cv['rows']} cross-view rows, "
        f"{gf.get('fixes', 0)} GPS fixes, {of.get('intervals', 0)} odometry intervals",
        f"crossview  cov_scale            {ax(c.cov_scale_body())}",
        f"crossview  cov_power            {ax(c.cov_power_body())}   claim_correlation "
        f"{c.claim_correlation:.4g}",
        f"crossview  score_power          {ax(c.score_power_body())}   score_ref {c.score_ref:.4g}",
        f"crossview  error_correlation_s  {ax(c.correlation_s_body())}",
        f"crossview  kernel_threshold     {c.kernel_threshold:.4g}   gross failures "
        f"{fail['share']:.1%}" + (f" (median {med:.3g} m)" if med is not None else ""),
    ]
    if c.bias.enabled:
        out.append(
            f"crossview  offset sigma         {ax(c.bias.sigma_body())}   tau_s "
            f"{ax(c.bias.tau_s_body())}"
        )
    if "total_sigma_m" in gf:
        out.append(
            f"gps        sigma total {gf['total_sigma_m']['value']:.3g} m (sigma_scale "
            f"{g.sigma_scale:.4g}, default_sigma_m {g.default_sigma_m:.4g}), white "
            f"{gf['white_sigma_m']['value']:.3g} m, bias {g.bias.sigma_m:.4g} m, tau "
            f"{g.bias.tau_s:.4g} s ({gf['tau_s']['source']})"
        )
    else:
        out.append(f"gps        kept from the base ({gf['source']})")
    if "windows" in of:
        out += [
            f"odometry   sigma_long_m {list(o.sigma_long_m)}  sigma_lat_m "
            f"{list(o.sigma_lat_m)}  sigma_yaw_rad {list(o.sigma_yaw_rad)}",
            "odometry   window  observed / model sigma (long m, lat m, yaw rad)",
        ]
        for row in of["windows"]:
            ob, mo = row["observed_sigma"], row["model_sigma"]
            out.append(
                f"           {row['frames']:>4}    "
                + "   ".join(f"{ob[a]:.3g} / {mo[a]:.3g}" for a in AXES)
            )
    else:
        out.append(f"odometry   kept from the base ({of['source']})")
    sc = of.get("scale_calibration")
    if isinstance(sc, str):  # kept from the base, and why
        out.append(f"odometry   {sc}")
    elif sc is not None and "windows" in sc:
        scales = ", ".join(f"{v:.4g}" for v in sc["median_scale_per_drive"])
        out.append(
            f"odometry   after the scale calibration: sigma_long_m "
            f"{list(o.scale_calibration.sigma_long_m or [])} (median scale per drive {scales})"
        )
        out += [
            f"           {w['frames']:>4}    {w['observed_sigma_m']:.3g} / {w['model_sigma_m']:.3g}"
            for w in sc["windows"]
        ]
    elif sc is not None:
        out.append(f"odometry   after the scale calibration: kept from the base ({sc['source']})")
    return out
