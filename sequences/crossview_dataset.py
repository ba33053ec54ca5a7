"""Training pairs for the cross-view network: a torch ``Dataset`` over two layouts.

* satfuse synthetic data sets (``dataset.json``, see :mod:`sequences.synth.dataset_writer`):
  patches are cut from each town's mosaic around the prior pose.
  Their drives are pinhole (``calib_cam_to_cam.txt``) or equirectangular north-aligned
  panoramas (``camera_model: panorama`` in ``dataset.json``; the camera is described by each
  drive's ``synthetic.json``, see :func:`sequences.synth.drive.read_drive_camera`).
* real KITTI in the HighlyAccurate layout: ``raw_data/<date>/<drive>/`` drives,
  ``satmap/<date>/<drive>/<frame>.png`` north-up tiles centred on each frame's OXTS fix at
  :func:`sequences.satmap.highlyaccurate_m_per_px`, split files ``<split>.txt`` or
  ``<split>_files.txt``; the camera sits ``HIGHLYACCURATE_CAMERA_GPS_SHIFT_M`` (forward,
  right) from the OXTS unit.

Patch geometry (the contract with flownet): the satellite patch of side ``S`` px at
``m_per_px`` is centred on the PRIOR pose ``T_w_prior`` and turned so the prior heading points
up. The prior position is at pixel ((S-1)/2, (S-1)/2) (pixel centres at integers); a point
``f`` m forward and ``l`` m left of the prior is at ``u = (S-1)/2 - l/m_per_px``,
``v = (S-1)/2 - f/m_per_px``. ``T_prior_cam = between(T_w_prior, T_w_cam)`` is the
network's target. Train priors are drawn per access, uniform in the noise ranges times
``noise_scale`` (a curriculum knob), reproducible per (seed, epoch, index); val/test rows
use the fixed noise stored in their split file.

The paper's other data sets are served by :class:`VigorDataset`, :class:`FordDataset` and
:class:`OxfordDataset` (same item keys) over the readers' ``item()`` API
(:mod:`sequences.vigor`, :mod:`sequences.ford`, :mod:`sequences.oxford`).

Panoramas (synthetic panorama drives, VIGOR): ``K`` is the identity (unused by the panorama
projection); the camera's yaw is that of the panorama's centre column (``pi/2`` when
north-aligned). ``rotation_range_deg`` > 0 rolls the panorama to the right by
``round(rot / 360 * W)`` columns, ``rot`` uniform in [-range, range] per (seed, index) (and
epoch, for train rows), which turns the camera's yaw by ``2 pi roll / W`` counter-clockwise;
the satellite patch is cut as for the aligned panorama, so ``T_prior_cam``'s yaw carries the
roll (VIGOR's unknown-orientation protocol at range 180). ``rotation_deg`` is in the item.

This is the only module of ``sequences`` that imports torch.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from .errors import InputError
from .frames import Datum, between, compose, inverse, wrap_angle
from .highlyaccurate import (
    NoiseRanges,
    SplitRow,
    offset_from_noise,
    prior_from_noise,
    read_split_file,
)
from .kitti_raw import KittiDrive, open_drive
from .patches import body_to_patch_px, cut_patch, patch_affine, prepare_ground, pyramid_level
from .satmap import HIGHLYACCURATE_CAMERA_GPS_SHIFT_M, GeoRef, highlyaccurate_m_per_px, read_georef

__all__ = [
    "CrossViewDataset",
    "FordDataset",
    "OxfordDataset",
    "VigorDataset",
    "body_to_patch_px",
    "cut_patch",
    "dataset_layout",
    "open_crossview",
    "patch_affine",
    "pyramid_level",
]

KITTI_CAMERA_HEIGHT_M = 1.65
# The paper's VIGOR projection puts the panorama 2 m above the ground (models_vigor.py:
# grd_height = -2); for Oxford (and Ford) it uses utils.get_camera_height(), KITTI's 1.65 m.
VIGOR_CAMERA_HEIGHT_M = 2.0
OXFORD_CAMERA_HEIGHT_M = 1.65
FORD_CAMERA_HEIGHT_M = 1.65


def draw_rotation_deg(range_deg: float, seed: int, index: int, epoch: int | None = None) -> float:
    """Heading noise of a panorama, uniform in [-range, range], reproducible per (seed, [epoch,]
    index); 0 when the range is 0 (aligned)."""
    if not range_deg:
        return 0.0
    key = (
        [int(seed), 7331, int(index)]
        if epoch is None
        else [int(seed), 7331, int(epoch), int(index)]
    )
    return float(np.random.default_rng(key).uniform(-1.0, 1.0) * range_deg)


def roll_panorama(img: np.ndarray, rotation_deg: float) -> tuple[np.ndarray, int, float]:
    """Roll an (H, W, C) panorama to the right by ``round(rot / 360 * W)`` columns (VIGOR's
    ``torch.roll``). Returns the image, the roll in columns and the yaw change in radians
    (counter-clockwise: the new centre column looks ``2 pi roll / W`` left of the old one)."""
    W = img.shape[1]
    roll_px = int(np.round(rotation_deg / 360.0 * W))
    out = np.roll(img, roll_px, axis=1) if roll_px else img
    return out, roll_px, 2 * np.pi * roll_px / W


def _resize(img: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    Wg, Hg = size_wh
    if img.shape[1] == Wg and img.shape[0] == Hg:
        return img
    interp = cv2.INTER_AREA if img.shape[1] > Wg else cv2.INTER_LINEAR
    return cv2.resize(img, (Wg, Hg), interpolation=interp)


def _to_chw(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1), np.float32) / 255.0)


def make_item(ground, K, camera_height_m, sat, m_per_px, T_w_prior, T_w_cam, frac, index,
              **extra) -> dict:  # fmt: skip
    """The item dict every layout serves (see :class:`CrossViewDataset`)."""
    T_prior_cam = between(T_w_prior, T_w_cam)
    item = {
        "ground": _to_chw(ground),
        "K": torch.from_numpy(np.asarray(K, np.float32)),
        "camera_height_m": torch.tensor(float(camera_height_m), dtype=torch.float32),
        "satellite": _to_chw(sat),
        "m_per_px": torch.tensor(float(m_per_px), dtype=torch.float32),
        "T_prior_cam": torch.from_numpy(np.asarray(T_prior_cam, np.float32)),
        "T_w_prior": torch.from_numpy(np.asarray(T_w_prior, np.float64)),
        "T_w_cam": torch.from_numpy(np.asarray(T_w_cam, np.float64)),
        "noise_frac": torch.from_numpy(np.asarray(frac, np.float32)),
        "index": int(index),
    }
    item.update(extra)
    return item


@dataclass
class _DriveInfo:
    drive: KittiDrive
    T_w_cam: np.ndarray  # (N, 3) in the satellite's ENU frame (synthetic) or None (KITTI)
    town: str | None


def _imread_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(path, "cannot read image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class _PriorKnobs:
    """The two knobs training turns on every data set of pairs."""

    def set_epoch(self, epoch: int) -> None:
        """Train priors are a function of (seed, epoch, index): call once per epoch."""
        self.epoch = int(epoch)

    def set_noise_scale(self, scale: float) -> None:
        """Curriculum: train noise fractions are multiplied by ``scale`` (0 = no offset)."""
        if not scale >= 0:
            raise ValueError(f"noise scale must be >= 0, got {scale}")
        self.noise_scale = float(scale)


class CrossViewDataset(_PriorKnobs, Dataset):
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
    ):
        self.root = Path(root)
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

    # ------------------------------------------------------------------ helpers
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
                    from .synth.drive import read_drive_camera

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
        img = _imread_rgb(self.root / t["mosaic"])
        g = read_georef(self.root / t["georef"])
        self._mosaics[town] = pyramid_level(img, g, self.m_per_px)
        while len(self._mosaics) > self._mosaic_cache:
            self._mosaics.popitem(last=False)
        return self._mosaics[town]

    def _kitti_tile(self, row: SplitRow, info: _DriveInfo) -> tuple[np.ndarray, GeoRef, np.ndarray]:
        """Tile, its georef (datum = this frame's OXTS fix) and T_w_cam in that frame."""
        path = self.root / "satmap" / row.relpath
        img = _imread_rgb(path)
        o = info.drive.oxts.values[row.frame]
        datum = Datum(float(o[0]), float(o[1]), float(o[2]))
        mpp = highlyaccurate_m_per_px()
        h, w = img.shape[:2]
        g = GeoRef(datum, -(w - 1) / 2 * mpp, (h - 1) / 2 * mpp, mpp, w, h)
        T_w_veh = np.array([0.0, 0.0, float(o[5])])  # at the fix, local ENU = datum ENU
        return img, g, compose(T_w_veh, np.array([self.mount[0], self.mount[1], 0.0]))

    def noise_frac(self, index: int) -> np.ndarray:
        row = self.rows[index]
        if row.noise is not None:
            fixed = np.asarray(row.noise, float)
            return fixed * self.noise_scale if self.scale_fixed_noise else fixed
        rng = np.random.default_rng([self.seed, self.epoch, int(index)])
        return rng.uniform(-1.0, 1.0, 3) * self.noise_scale

    # ------------------------------------------------------------------ item
    def _frame(self, index: int):
        """Frame ``index``'s row, drive, satellite raster with its georeference, and T_w_cam."""
        if not 0 <= index < len(self.rows):
            raise IndexError(index)
        row = self.rows[index]
        info = self._drive(row)
        if self.layout == "synthetic":
            img, g = self._town_mosaic(info.town)
            return row, info, img, g, info.T_w_cam[row.frame]
        img, g, T_w_cam = self._kitti_tile(row, info)
        return row, info, img, g, T_w_cam

    def __getitem__(self, index: int) -> dict:
        row, info, img, g, T_w_cam = self._frame(index)
        frac = self.noise_frac(index)
        T_w_prior = prior_from_noise(T_w_cam, frac, self.noise)
        sat = cut_patch(img, g, T_w_prior, self.sat_size_px, self.m_per_px)
        if self.camera_model == "panorama":
            fixed = row.noise is not None
            rot = draw_rotation_deg(
                self.rotation_range_deg, self.seed, index, None if fixed else self.epoch
            )
            ground, _, dyaw = roll_panorama(
                _resize(info.drive.image(row.frame), self.ground_size_wh), rot
            )
            T_w_cam = np.array([T_w_cam[0], T_w_cam[1], wrap_angle(T_w_cam[2] + dyaw)])
            return make_item(ground, np.eye(3), self.camera_height_m, sat, self.m_per_px,
                             T_w_prior, T_w_cam, frac, index, rotation_deg=rot)  # fmt: skip
        calib = info.drive.calib
        if calib is None:
            raise InputError(info.drive.path, "no calib_cam_to_cam.txt beside the drive")
        ground, K = prepare_ground(info.drive.image(row.frame), calib, self.ground_size_wh)
        return make_item(ground, K, self.camera_height_m, sat, self.m_per_px, T_w_prior, T_w_cam,
                         frac, index)  # fmt: skip

    def satellite_at(self, index: int, T_prior_centre) -> torch.Tensor:
        """Frame ``index``'s patch (this data set's size and resolution) re-cut around a pose
        given in the frame of its prior, ``T_prior_centre`` (forward m, left m, yaw rad): the
        input of a refinement stage centred on a first estimate. ``(3, S, S)`` in [0, 1]."""
        _, _, img, g, T_w_cam = self._frame(index)
        T_w_prior = prior_from_noise(T_w_cam, self.noise_frac(index), self.noise)
        T_w_centre = compose(T_w_prior, np.asarray(T_prior_centre, float))
        return _to_chw(cut_patch(img, g, T_w_centre, self.sat_size_px, self.m_per_px))


# ---------------------------------------------------------------------- the paper's other sets
def _tile_georef(img: np.ndarray, m_per_px: float, datum: Datum | None = None) -> GeoRef:
    """North-up georef of a tile whose geometric centre is the ENU origin (pixel centres at
    integers: the centre of a W px tile is at (W-1)/2)."""
    h, w = img.shape[:2]
    return GeoRef(datum or Datum(0.0, 0.0, 0.0), -(w - 1) / 2 * m_per_px, (h - 1) / 2 * m_per_px,
                  m_per_px, w, h)  # fmt: skip


class _ReaderDataset(_PriorKnobs, Dataset):
    """Common knobs of the datasets over the readers (same item keys as CrossViewDataset)."""

    camera_model = "pinhole"

    def __init__(self, ground_size_wh, sat_size_px, m_per_px, seed, noise_scale, epoch):
        self.ground_size_wh = (int(ground_size_wh[0]), int(ground_size_wh[1]))
        self.sat_size_px = int(sat_size_px)
        if self.sat_size_px <= 0 or min(self.ground_size_wh) <= 0:
            raise InputError(self.source, "ground and satellite sizes must be positive")
        self.m_per_px = float(m_per_px)
        if not self.m_per_px > 0:
            raise InputError(self.source, f"m_per_px must be positive, got {self.m_per_px}")
        self.seed, self.epoch, self.noise_scale = int(seed), int(epoch), float(noise_scale)

    def _check_index(self, index: int) -> None:
        if not 0 <= index < len(self):
            raise IndexError(index)


class VigorDataset(_ReaderDataset):
    """VIGOR positives (:mod:`sequences.vigor`) as training/evaluation items.

    The prior is the satellite tile's centre, north-up (the protocol has no other prior), so
    ``T_w_prior = (0, 0, pi/2)`` in the ENU frame of the tile centre and ``T_prior_cam`` is the
    panorama's (north, west) offset and its heading change. The 640 px tile is resampled to
    ``m_per_px`` (one resolution for all cities, since the network's metric geometry is fixed;
    the paper instead keeps 512 px at each city's resolution). Served at 0.126 m/px x 512 px
    (64.5 m, Seattle's whole tile) every positive lies inside the patch (VIGOR's positives are
    in the tile's central quarter). ``rotation_range_deg``: 0 aligned, 180 unknown orientation.
    """

    camera_model = "panorama"

    def __init__(self, root, area: str, split: str, ground_size_wh=(640, 320), sat_size_px=512,
                 m_per_px=0.126, rotation_range_deg: float = 0.0, seed: int = 0,
                 noise_scale: float = 1.0, epoch: int = 0,
                 camera_height_m: float = VIGOR_CAMERA_HEIGHT_M):  # fmt: skip
        from .vigor import open_vigor

        self.source = Path(root)
        super().__init__(ground_size_wh, sat_size_px, m_per_px, seed, noise_scale, epoch)
        self.vigor = open_vigor(root, area, split)
        self.split = split
        self.rotation_range_deg = float(rotation_range_deg)
        self.camera_height_m = float(camera_height_m)

    def __len__(self) -> int:
        return len(self.vigor)

    def __getitem__(self, index: int) -> dict:
        self._check_index(index)
        lab = self.vigor.labels[index]
        rot = draw_rotation_deg(self.rotation_range_deg, self.seed, index,
                                self.epoch if self.split == "train" else None)  # fmt: skip
        W = self.ground_size_wh[0]
        # the reader's item at the native 640 px: exact metres; roll and yaw at width W
        it = self.vigor.item(index, sat_size_px=640, ground_width_px=W, rotation_deg=rot)
        roll_px = it.roll_px
        pano, tile = it.ground_path, it.sat_path
        for path in (pano, tile):
            if not path.is_file():
                raise InputError(lab.label_file, f"image {path} is missing", lab.line)
        pano, tile = _imread_rgb(pano), _imread_rgb(tile)
        ground = np.roll(_resize(pano, self.ground_size_wh), roll_px, axis=1)
        g = _tile_georef(tile, it.m_per_px, it.sat_datum)
        T_w_prior = np.array([0.0, 0.0, np.pi / 2])
        T_w_cam = np.array([it.east_m, it.north_m, it.yaw_rad])
        sat = cut_patch(tile, g, T_w_prior, self.sat_size_px, self.m_per_px)
        return make_item(ground, np.eye(3), self.camera_height_m, sat, self.m_per_px, T_w_prior,
                         T_w_cam, np.zeros(3), index, rotation_deg=360.0 * roll_px / W,
                         city=it.city)  # fmt: skip


class FordDataset(_ReaderDataset):
    """One Ford multi-AV log (:mod:`sequences.ford`) as items.

    Frame: ENU (metres) about the satellite tile's centre; the body at the reader's
    ``(east_m, north_m, yaw_rad)``, the front-left camera at ``compose(body, T_body_cam)``
    from the calibration (level: its pitch and roll are ignored, as by the flat-ground
    projection). Test rows: the prior is the protocol's, ``T_prior_body =
    offset_from_noise((v, u, theta))``; train rows draw (u, v, theta) uniform in [-1, 1] x
    ``noise_scale`` per (seed, epoch, index). The network's target is the camera.
    """

    def __init__(self, root, log_number: int, split: str, ground_size_wh=(1024, 256),
                 sat_size_px=512, m_per_px=0.22, seed: int = 0, noise_scale: float = 1.0,
                 epoch: int = 0, camera_height_m: float = FORD_CAMERA_HEIGHT_M):  # fmt: skip
        from .ford import open_ford_log

        self.source = Path(root)
        super().__init__(ground_size_wh, sat_size_px, m_per_px, seed, noise_scale, epoch)
        self.log = open_ford_log(root, log_number, split)
        self.split = split
        self.camera_height_m = float(camera_height_m)
        self.T_body_cam = self.log.T_body_cam

    def __len__(self) -> int:
        return len(self.log)

    def __getitem__(self, index: int) -> dict:
        from .ford import FORD_NOISE

        self._check_index(index)
        row = self.log.rows[index]
        if row.noise is None:
            rng = np.random.default_rng([self.seed, self.epoch, int(index)])
            uvt = rng.uniform(-1.0, 1.0, 3) * self.noise_scale
        else:
            uvt = np.asarray(row.noise, float)
        it = self.log.item(index, noise_frac_uvt=uvt)
        ground = _imread_rgb(it.ground_path)
        K = self.log.calib.K_scaled((ground.shape[1], ground.shape[0]))
        K = _scale_K(K, ground.shape[1::-1], self.ground_size_wh)
        ground = _resize(ground, self.ground_size_wh)
        tile = _imread_rgb(it.sat_path)
        g = _tile_georef(tile, it.m_per_px, Datum(row.sat_lat_deg, row.sat_lon_deg, 0.0))
        T_w_body = np.array([it.east_m, it.north_m, it.yaw_rad])
        T_w_prior = compose(T_w_body, inverse(offset_from_noise(it.noise_frac, FORD_NOISE)))
        T_w_cam = compose(T_w_body, self.T_body_cam)
        sat = cut_patch(tile, g, T_w_prior, self.sat_size_px, self.m_per_px)
        return make_item(ground, K, self.camera_height_m, sat, self.m_per_px, T_w_prior, T_w_cam,
                         it.noise_frac, index)  # fmt: skip


def _scale_K(K: np.ndarray, from_wh, to_wh) -> np.ndarray:
    K = np.array(K, dtype=float)
    K[0] *= to_wh[0] / from_wh[0]
    K[1] *= to_wh[1] / from_wh[1]
    return K


class OxfordDataset(_ReaderDataset):
    """One Oxford RobotCar split (:mod:`sequences.oxford`) as items.

    Frame: the stitched map's pixels as metres, ``east = col * m``, ``north = -row * m`` with
    the authors' 0.0924 m/px (the map is true-north-up; positions from their UTM -> pixel
    affine). The prior is the protocol's crop centre (val/test: the fixed 800 px window; train:
    the random offset per (seed, epoch, index)) with the camera's own heading (orientation is
    known in this protocol). Ground K: the authors' stereo intrinsics with cx moved by the
    40 px crop (the paper's loader does not move it), scaled from 1200 x 800.
    """

    _maps: dict = {}

    def __init__(self, root, split: str, ground_size_wh=(1024, 256), sat_size_px=512,
                 m_per_px=None, seed: int = 0, noise_scale: float = 1.0, epoch: int = 0,
                 camera_height_m: float = OXFORD_CAMERA_HEIGHT_M):  # fmt: skip
        from .oxford import OXFORD_CROP_PX, OXFORD_M_PER_PX, OXFORD_SERVED_PX, open_oxford

        self.source = Path(root)
        m = m_per_px or OXFORD_M_PER_PX * OXFORD_CROP_PX / OXFORD_SERVED_PX
        super().__init__(ground_size_wh, sat_size_px, m, seed, noise_scale, epoch)
        self.oxford = open_oxford(root, split)
        self.split = split
        self.camera_height_m = float(camera_height_m)

    def __len__(self) -> int:
        return len(self.oxford)

    def _map(self) -> np.ndarray:
        key = str(self.oxford.sat_map_path.resolve())
        if key not in self._maps:  # one decoded copy per process (the real map is ~0.9 GB)
            self._maps.clear()
            self._maps[key] = _imread_rgb(self.oxford.sat_map_path)
        return self._maps[key]

    def __getitem__(self, index: int) -> dict:
        from .oxford import (
            OXFORD_CROP_OFFSET_PX,
            OXFORD_CROP_PX,
            OXFORD_K_ORIGINAL,
            OXFORD_M_PER_PX,
        )

        self._check_index(index)
        it = self.oxford.item(index, seed=self.seed, epoch=self.epoch)
        ground = _imread_rgb(it.ground_path)
        f, cx, cy = OXFORD_K_ORIGINAL
        K = np.array([[f, 0.0, cx - OXFORD_CROP_OFFSET_PX[0]],
                      [0.0, f, cy - OXFORD_CROP_OFFSET_PX[1]], [0.0, 0.0, 1.0]])  # fmt: skip
        K = _scale_K(K, (1200, 800), self.ground_size_wh)
        ground = _resize(ground, self.ground_size_wh)
        img = self._map()
        m = OXFORD_M_PER_PX
        g = GeoRef(self.oxford.datum, 0.0, 0.0, m, img.shape[1], img.shape[0])
        half = (OXFORD_CROP_PX - 1) / 2.0
        T_w_cam = np.array([it.map_col * m, -it.map_row * m, it.yaw_rad])
        T_w_prior = np.array([(it.crop_col0 + half) * m, -(it.crop_row0 + half) * m, it.yaw_rad])
        sat = cut_patch(img, g, T_w_prior, self.sat_size_px, self.m_per_px)
        return make_item(ground, K, self.camera_height_m, sat, self.m_per_px, T_w_prior, T_w_cam,
                         np.zeros(3), index)  # fmt: skip


# ---------------------------------------------------------------------- layouts
def dataset_layout(root: str | Path) -> str:
    """``synthetic`` | ``highlyaccurate`` | ``vigor`` | ``ford`` | ``oxford`` from the folder's
    files (each data set's own marker), or an InputError naming what is missing."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "data set folder not found")
    if (root / "dataset.json").is_file() or (root / "plan.json").is_file():
        return "synthetic"
    if (root / "satmap").is_dir():
        return "highlyaccurate"
    if (root / "splits__corrected").is_dir() or (root / "splits").is_dir():
        return "vigor"
    if (root / "Calibration-V2").is_dir():
        return "ford"
    if (root / "satellite_map_new.png").is_file():
        return "oxford"
    raise InputError(
        root,
        "not a known data set: expected dataset.json (satfuse), satmap/ (KITTI), "
        "splits__corrected/ (VIGOR), Calibration-V2/ (Ford) or satellite_map_new.png (Oxford)",
    )


def parse_split(layout: str, split: str) -> dict:
    """The reader arguments a split name stands for: VIGOR ``[same|cross]-{train,val,test}``
    (default cross), Ford ``log<N>-{train,test}``, Oxford ``train|val|test1|test2|test3``."""
    if layout == "vigor":
        area, _, sp = split.rpartition("-")
        area = area or "cross"
        if area not in ("same", "cross") or sp not in ("train", "val", "test"):
            raise InputError(split, "VIGOR splits are [same-|cross-]train|val|test")
        return {"area": area, "split": sp}
    if layout == "ford":
        log, _, sp = split.partition("-")
        if not (log.startswith("log") and log[3:].isdigit() and sp in ("train", "test")):
            raise InputError(split, "Ford splits are log<N>-train or log<N>-test (N = 1..6)")
        n = int(log[3:])
        if not 1 <= n <= 6:
            raise InputError(split, "Ford has logs 1 to 6")
        return {"log_number": n, "split": sp}
    return {"split": split}


def open_crossview(root, split: str, ground_size_wh, sat_size_px: int, m_per_px: float | None,
                   seed: int = 0, noise_scale: float = 1.0, rotation_range_deg: float = 0.0,
                   **kw):  # fmt: skip
    """The map-style data set of any supported layout (see :func:`dataset_layout`)."""
    layout = dataset_layout(root)
    common = dict(ground_size_wh=ground_size_wh, sat_size_px=sat_size_px, seed=seed,
                  noise_scale=noise_scale)  # fmt: skip
    if layout in ("synthetic", "highlyaccurate"):
        return CrossViewDataset(root, split, m_per_px=m_per_px,
                                rotation_range_deg=rotation_range_deg, **common, **kw)  # fmt: skip
    args = parse_split(layout, split)
    if layout == "vigor":
        return VigorDataset(root, args["area"], args["split"], m_per_px=m_per_px or 0.126,
                            rotation_range_deg=rotation_range_deg, **common)  # fmt: skip
    if rotation_range_deg:
        raise InputError(root, "rotation_range_deg rolls panoramas; this data set is pinhole")
    if layout == "ford":
        return FordDataset(root, args["log_number"], args["split"],
                           m_per_px=m_per_px or 0.22, **common)  # fmt: skip
    return OxfordDataset(root, args["split"], m_per_px=m_per_px, **common)
