"""The HighlyAccurate cross-view layout (Shi & Li, CVPR 2022) used by the paper's KITTI protocol.

Satellite tiles: ``<root>/satmap/<date>/<date>_drive_<NNNN>_sync/<frame>.png``, one 512 px
north-up tile centred on each frame's OXTS fix, at :func:`sequences.satmap.highlyaccurate_m_per_px`.

Split files list one frame per line, ``<date>/<drive>/<frame>.png``; the test splits carry
three more columns, the fixed noise of that row as fractions in [-1, 1]:
``lon_frac lat_frac yaw_frac``. Multiplied by the ranges (20 m longitudinal, 20 m lateral,
10 deg by default) they give the true camera's offset from the query patch, as their
loader builds it: the patch is first shifted by (lon, lat) metres in the heading-aligned
frame (forward, left) and then rotated about its centre by the yaw term, which also
rotates the shift. :func:`offset_from_noise` returns that offset as ``T_prior_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .frames import compose, inverse, rot2
from .io import atomic_write, text_rows


@dataclass(frozen=True)
class NoiseRanges:
    """Half-widths of the uniform prior noise: metres along/across the heading, degrees of yaw."""

    lon_m: float = 20.0
    lat_m: float = 20.0
    yaw_deg: float = 10.0


@dataclass(frozen=True)
class SplitRow:
    """One line of a split file. ``noise`` is (lon_frac, lat_frac, yaw_frac) or None (train)."""

    date: str
    drive: str
    frame: int
    noise: tuple[float, float, float] | None = None

    @property
    def relpath(self) -> str:
        return f"{self.date}/{self.drive}/{self.frame:010d}.png"


def read_split_file(path: str | Path) -> list[SplitRow]:
    path = Path(path)
    rows: list[SplitRow] = []
    for i, parts in text_rows(path, "split file"):
        if len(parts) not in (1, 4):
            raise InputError(path, f"expected 1 or 4 columns, found {len(parts)}", i)
        rel = parts[0].split("/")
        if len(rel) != 3 or not rel[2].endswith(".png") or not rel[2][:-4].isdigit():
            raise InputError(path, f"expected '<date>/<drive>/<frame>.png', found '{parts[0]}'", i)
        noise = None
        if len(parts) == 4:
            try:
                noise = tuple(float(x) for x in parts[1:])
            except ValueError:
                raise InputError(path, "noise columns must be numbers", i) from None
            if not all(np.isfinite(noise)) or max(abs(x) for x in noise) > 1.0:
                raise InputError(path, "noise fractions must lie in [-1, 1]", i)
        rows.append(SplitRow(rel[0], rel[1], int(rel[2][:-4]), noise))
    return rows


def write_split_file(path: str | Path, rows: list[SplitRow]) -> None:
    with atomic_write(path) as f:
        for r in rows:
            if r.noise is None:
                f.write(r.relpath + "\n")
            else:
                f.write(r.relpath + " " + " ".join(f"{x:.6f}" for x in r.noise) + "\n")


def offset_from_noise(noise_frac, ranges: NoiseRanges = NoiseRanges()) -> np.ndarray:
    """Fixed test noise -> ``T_prior_cam`` (forward m, left m, yaw rad), ``(..., 3)``."""
    f = np.asarray(noise_frac, dtype=float)
    yaw = np.radians(f[..., 2] * ranges.yaw_deg)
    shift = np.stack([f[..., 0] * ranges.lon_m, f[..., 1] * ranges.lat_m], axis=-1)
    xy = np.einsum("...ij,...j->...i", rot2(yaw), shift)
    return np.concatenate([xy, yaw[..., None]], axis=-1)


def prior_from_noise(T_w_cam, noise_frac, ranges: NoiseRanges = NoiseRanges()) -> np.ndarray:
    """The query patch's pose ``T_w_prior`` such that ``compose(T_w_prior, offset) = T_w_cam``."""
    return compose(T_w_cam, inverse(offset_from_noise(noise_frac, ranges)))


def satmap_tile_path(root: str | Path, row: SplitRow) -> Path:
    return Path(root) / "satmap" / row.relpath
