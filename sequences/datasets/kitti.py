"""Satfuse synthetic data sets and HighlyAccurate KITTI as pairs (:class:`CrossViewDataset`).

Both layouts are KITTI-raw drives (:mod:`sequences.kitti_raw`) with split files; see
:mod:`sequences.crossview_dataset` for the patch geometry and the item keys.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ..errors import InputError
from ..frames import Datum, compose, wrap_angle
from ..highlyaccurate import (
    NoiseRanges,
    SplitRow,
    prior_from_noise,
    read_split_file,
)
from ..kitti_raw import KittiDrive, open_drive
from ..patches import cut_patch, prepare_ground, pyramid_level
from ..satmap import HIGHLYACCURATE_CAMERA_GPS_SHIFT_M, GeoRef, highlyaccurate_m_per_px, read_georef
from ..satsource import SatelliteSource
from .items import (
    KITTI_CAMERA_HEIGHT_M,
    PriorKnobs,
    draw_rotation_deg,
    imread_rgb,
    make_item,
    resize_image,
    roll_panorama,
    tile_georef,
    to_chw,
)


@dataclass
class _DriveInfo:
    drive: KittiDrive
    T_w_cam: np.ndarray  # (N, 3) in the satellite's ENU frame (synthetic) or None (KITTI)
    town: str | None


class CrossViewDataset(PriorKnobs, Dataset):
    """Ground image + satellite patch around a noisy prior + the true offset.

    Args:
        root: a satfuse data set (has ``dataset.json``) or a HighlyAccurate KITTI root.
        split: ``train``, ``val``, ``test1`` or ``test2`` (any split file name works).
        ground_size_wh: ground image size served (K is scaled to it).
        sat_size_px: satellite patch side S.
        m_per_px: patch resolution; default the mosaic's (synthetic) or 0.1958 (KITTI).
        noise: noise ranges; default those in dataset.json (synthetic) or 20 m/20 m/10 deg.
        seed: seeds the train priors together with epoch and index.
        noise_scale: multiplies the train noise fractions (curriculum; 1 = full ranges).
        epoch: see :meth:`set_epoch`.
        scale_fixed_noise: also scale the fixed noise of val/test rows by ``noise_scale``
            (validation during a curriculum); off by default, so the rows mean what they say.
        mosaic_cache: town mosaics kept in memory per process (a 500 m town at 0.2 m/px
            is 19 MB; shuffled training touches every town).
        satellite: a :class:`~sequences.satsource.SatelliteSource` (e.g. ``open_map`` of a
            GeoTIFF or an XYZ tile folder) to cut the patches from instead of the town
            mosaics or the KITTI tiles; a frame whose patch it declines is an InputError.

    Item (dict): ``ground`` float32 (3, Hg, Wg) in [0, 1]; ``K`` float32 (3, 3);
    ``camera_height_m`` float32 (); ``satellite`` float32 (3, S, S) in [0, 1]; ``m_per_px``
    float32 (); ``T_prior_cam`` float32 (3,) (forward_m, left_m, yaw_rad); ``T_w_prior`` and
    ``T_w_cam`` float64 (3,) (ENU of the satellite raster's datum); ``noise_frac`` float32 (3,);
    ``index`` int.
    """

    def __init__(
        self,
        root: str | Path,
        split: str,
        ground_size_wh: tuple[int, int] = (512, 160),
        sat_size_px: int = 512,
        m_per_px: float | None = None,
        noise: NoiseRanges | None = None,
        seed: int = 0,
        noise_scale: float = 1.0,
        epoch: int = 0,
        mosaic_cache: int = 16,
        scale_fixed_noise: bool = False,
        rotation_range_deg: float = 0.0,
        satellite: SatelliteSource | None = None,
    ):
        self.root = Path(root)
        self.satellite = satellite
        self.split = split
        self.ground_size_wh = (int(ground_size_wh[0]), int(ground_size_wh[1]))
        self.sat_size_px = int(sat_size_px)
        if self.sat_size_px <= 0 or min(self.ground_size_wh) <= 0:
            raise InputError(self.root, "ground and satellite sizes must be positive")
        self.seed = int(seed)
        self.epoch = int(epoch)
        self.noise_scale = float(noise_scale)
        self.scale_fixed_noise = bool(scale_fixed_noise)
        self.rotation_range_deg = float(rotation_range_deg)
        self._mosaics: OrderedDict[str, tuple[np.ndarray, GeoRef]] = OrderedDict()
        self._mosaic_cache = max(1, int(mosaic_cache))
        self._drives: dict[str, _DriveInfo] = {}
        manifest = self.root / "dataset.json"
        if manifest.is_file():
            self.layout = "synthetic"
            self.meta = json.loads(manifest.read_text())
            nr = self.meta["noise_ranges"]
            self.noise = noise or NoiseRanges(nr["lon_m"], nr["lat_m"], nr["yaw_deg"])
            self.m_per_px = float(m_per_px or self.meta["satellite_m_per_px"])
            self.camera_height_m = float(self.meta["camera_height_m"])
            self.mount = tuple(self.meta["camera_mount_forward_left_m"])
            self.camera_model = str(self.meta.get("camera_model", "pinhole"))
            if self.camera_model not in ("pinhole", "panorama"):
                raise InputError(manifest, f"unknown camera_model '{self.camera_model}'")
            self.drives_root = self.root / self.meta.get("drives_root", "raw_data")
            split_path = (
                self.root / self.meta["splits"][split]["file"]
                if split in self.meta["splits"]
                else self.root / f"{split}.txt"
            )
        else:
            if not (self.root / "satmap").is_dir():
                if (self.root / "plan.json").is_file():
                    raise InputError(
                        self.root,
                        "incomplete data set (no dataset.json): rerun simulate to finish it",
                    )
                raise InputError(
                    self.root,
                    "neither a satfuse data set (dataset.json) nor a HighlyAccurate root (satmap/)",
                )
            self.layout = "highlyaccurate"
            self.meta = {}
            self.noise = noise or NoiseRanges()
            self.m_per_px = float(m_per_px or highlyaccurate_m_per_px())
            self.camera_height_m = KITTI_CAMERA_HEIGHT_M
            fwd, right = HIGHLYACCURATE_CAMERA_GPS_SHIFT_M
            self.mount = (fwd, -right)
            self.camera_model = "pinhole"
            self.drives_root = (
                self.root / "raw_data" if (self.root / "raw_data").is_dir() else self.root
            )
            split_path = self.root / f"{split}.txt"
            if not split_path.is_file():
                split_path = self.root / f"{split}_files.txt"
        if not self.m_per_px > 0:
            raise InputError(self.root, f"m_per_px must be positive, got {self.m_per_px}")
        if self.rotation_range_deg and self.camera_model != "panorama":
            raise InputError(self.root, "rotation_range_deg rolls panoramas; these are pinhole")
        self.rows: list[SplitRow] = read_split_file(split_path)
        self.split_path = split_path

    # ------------------------------------------------------------------ knobs
    def __len__(self) -> int:
        return len(self.rows)

    # ------------------------------------------------------------------ per-frame inputs
    def _drive(self, row: SplitRow) -> _DriveInfo:
        key = f"{row.date}/{row.drive}"
        info = self._drives.get(key)
        if info is None:
            drive = open_drive(self.drives_root / row.date / row.drive)
            if self.layout == "synthetic":
                dmeta = self.meta["drives"].get(key)
                if dmeta is None:
                    raise InputError(self.split_path, f"drive {key} is not in dataset.json")
                town = dmeta["town"]
                datum = Datum(**self.meta["towns"][town]["datum"])
                T_w_cam = compose(
                    drive.poses_enu(datum), np.array([self.mount[0], self.mount[1], 0.0])
                )
                if self.camera_model == "panorama":
                    from ..synth.drive import read_drive_camera

                    cam = read_drive_camera(drive.path)
                    if cam.model != "panorama":
                        raise InputError(
                            drive.path / "synthetic.json",
                            f"camera model '{cam.model}' in a panorama data set",
                        )
                    # North-aligned: the centre column looks north whatever the car's heading.
                    T_w_cam = T_w_cam.copy()
                    T_w_cam[:, 2] = np.pi / 2
                info = _DriveInfo(drive, T_w_cam, town)
            else:
                info = _DriveInfo(drive, None, None)
            self._drives[key] = info
        if row.frame >= info.drive.n_frames:
            raise InputError(
                self.split_path,
                f"frame {row.frame} beyond the {info.drive.n_frames} frames of {key}",
            )
        return info

    def _town_mosaic(self, town: str) -> tuple[np.ndarray, GeoRef]:
        """The town's mosaic at the pyramid level that suits ``m_per_px`` (cached, LRU)."""
        if town in self._mosaics:
            self._mosaics.move_to_end(town)
            return self._mosaics[town]
        t = self.meta["towns"][town]
        img = imread_rgb(self.root / t["mosaic"])
        g = read_georef(self.root / t["georef"])
        self._mosaics[town] = pyramid_level(img, g, self.m_per_px)
        while len(self._mosaics) > self._mosaic_cache:
            self._mosaics.popitem(last=False)
        return self._mosaics[town]

    def _kitti_tile(self, row: SplitRow, info: _DriveInfo, read: bool = True):
        """Tile and its georef (datum = this frame's OXTS fix; None, None unless ``read``),
        the datum, and T_w_cam in that frame."""
        o = info.drive.oxts.values[row.frame]
        datum = Datum(float(o[0]), float(o[1]), float(o[2]))
        T_w_veh = np.array([0.0, 0.0, float(o[5])])  # at the fix, local ENU = datum ENU
        T_w_cam = compose(T_w_veh, np.array([self.mount[0], self.mount[1], 0.0]))
        if not read:
            return None, None, datum, T_w_cam
        img = imread_rgb(self.root / "satmap" / row.relpath)
        return img, tile_georef(img, highlyaccurate_m_per_px(), datum), datum, T_w_cam

    def noise_frac(self, index: int) -> np.ndarray:
        row = self.rows[index]
        if row.noise is not None:
            fixed = np.asarray(row.noise, float)
            return fixed * self.noise_scale if self.scale_fixed_noise else fixed
        rng = np.random.default_rng([self.seed, self.epoch, int(index)])
        return rng.uniform(-1.0, 1.0, 3) * self.noise_scale

    # ------------------------------------------------------------------ item
    def _frame(self, index: int):
        """Frame ``index``'s row, drive, satellite raster with its georeference (None, None
        where ``satellite`` cuts the patches), the datum of T_w_cam, and T_w_cam."""
        if not 0 <= index < len(self.rows):
            raise IndexError(index)
        row = self.rows[index]
        info = self._drive(row)
        if self.layout == "synthetic":
            datum = Datum(**self.meta["towns"][info.town]["datum"])
            img, g = (None, None) if self.satellite is not None else self._town_mosaic(info.town)
            return row, info, img, g, datum, info.T_w_cam[row.frame]
        return (row, info, *self._kitti_tile(row, info, read=self.satellite is None))

    def _patch(self, row: SplitRow, img, g, datum: Datum, T_w, partial: bool = False):
        """The patch around ``T_w`` (ENU about ``datum``): from the raster, or ``satellite``."""
        if self.satellite is None:
            return cut_patch(img, g, T_w, self.sat_size_px, self.m_per_px)
        p = self.satellite.patch(
            row.frame, T_w, datum, self.sat_size_px, self.m_per_px, partial=partial
        )
        if isinstance(p, str):
            raise InputError(self.split_path, f"{row.date}/{row.drive} frame {row.frame}: {p}")
        return p.image

    def __getitem__(self, index: int) -> dict:
        row, info, img, g, datum, T_w_cam = self._frame(index)
        frac = self.noise_frac(index)
        T_w_prior = prior_from_noise(T_w_cam, frac, self.noise)
        sat = self._patch(row, img, g, datum, T_w_prior)
        if self.camera_model == "panorama":
            fixed = row.noise is not None
            rot = draw_rotation_deg(
                self.rotation_range_deg, self.seed, index, None if fixed else self.epoch
            )
            ground, _, dyaw = roll_panorama(
                resize_image(info.drive.image(row.frame), self.ground_size_wh), rot
            )
            T_w_cam = np.array([T_w_cam[0], T_w_cam[1], wrap_angle(T_w_cam[2] + dyaw)])
            return make_item(
                ground,
                np.eye(3),
                self.camera_height_m,
                sat,
                self.m_per_px,
                T_w_prior,
                T_w_cam,
                frac,
                index,
                rotation_deg=rot,
            )
        calib = info.drive.calib
        if calib is None:
            raise InputError(info.drive.path, "no calib_cam_to_cam.txt beside the drive")
        ground, K = prepare_ground(info.drive.image(row.frame), calib, self.ground_size_wh)
        return make_item(
            ground, K, self.camera_height_m, sat, self.m_per_px, T_w_prior, T_w_cam, frac, index
        )

    def satellite_at(self, index: int, T_prior_centre) -> torch.Tensor:
        """Frame ``index``'s patch (this data set's size and resolution) re-cut around a pose
        given in the frame of its prior, ``T_prior_centre`` (forward m, left m, yaw rad): the
        input of a refinement stage centred on a first estimate. ``(3, S, S)`` in [0, 1]."""
        row, _, img, g, datum, T_w_cam = self._frame(index)
        T_w_prior = prior_from_noise(T_w_cam, self.noise_frac(index), self.noise)
        T_w_centre = compose(T_w_prior, np.asarray(T_prior_centre, float))
        return to_chw(self._patch(row, img, g, datum, T_w_centre, partial=True))
