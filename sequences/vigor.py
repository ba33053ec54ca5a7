"""VIGOR (Zhu et al., CVPR 2021) in its authors' layout, with SliceMatch's corrected labels.

Layout (Jeff-Zilence/VIGOR ``data/DATASET.md``; tudelft-iv/SliceMatch
``VIGOR_corrected_labels/README.md``)::

    ROOT/<City>/panorama/<pano_id>,<lat>,<lon>,.jpg      City in NewYork Seattle SanFrancisco Chicago
    ROOT/<City>/satellite/satellite_<lat>_<lon>.png      640 x 640 px, north-up, centred on (lat, lon)
    ROOT/splits__corrected/<City>/satellite_list.txt     one satellite file name per line
    ROOT/splits__corrected/<City>/same_area_balanced_train__corrected.txt
    ROOT/splits__corrected/<City>/same_area_balanced_test__corrected.txt
    ROOT/splits__corrected/<City>/pano_label_balanced__corrected.txt    (cross-area)

The original ``splits/`` folder uses the same names without ``__corrected``; both are read.

Label rows (13 space-separated columns; verified against the paper's own loader,
zexianghui/Learning-Dense-Flow-Field-...: ``dataLoader/Vigor_dataset.py``, against
tudelft-iv/CCVPE ``datasets.py`` (``for i in [1, 4, 7, 10]`` names, ``data[2:4]`` ... deltas,
"delta = [delta_lat, delta_lon]") and against the rows of SliceMatch's
``splits__corrected/Seattle/same_area_balanced_test__corrected.txt``)::

    <pano name>  <positive sat> dlat dlon  <semi-pos sat> dlat dlon  (x3 semi-positives)

``(dlat, dlon)`` is the offset of the satellite image's CENTRE from the panorama, in pixels
of the 640 px image, positive north and east: the panorama sits at row ``H/2 + dlat``,
column ``W/2 - dlon`` (VIGOR ``evaluate_from_npy.py`` plots ``320 - delta[1], 320 +
delta[0]``; SliceMatch ``utils/VIGOR_dataset.py`` annotates ``(A/2 + s*delta[0], A/2 -
s*delta[1])``). Checked on the first Seattle row: the positive tile is 15.7 m north and
4.1 m east of the panorama's file-name position, i.e. (156, 41) px at 0.100817 m/px; the row
says (156, 40).

Protocol (the paper's ``Vigor_dataset.py``; CCVPE ``train_VIGOR.py``):
    * positives only (column 1);
    * same-area: all four cities, ``same_area_balanced_{train,test}``; cross-area: train on
      NewYork + Seattle, test on SanFrancisco + Chicago, ``pano_label_balanced``;
    * the training file's first 80 % (in file order, cities concatenated) trains, the last
      20 % validates (the paper's loader does not shuffle; CCVPE shuffles with seed 0);
    * metres per pixel at 640 px per city (:data:`VIGOR_M_PER_PX_640`, SliceMatch's
      correction); at a served size S the resolution is ``m_per_px_640 * 640 / S``, and an
      error of ``d`` px at size S is ``d * m_per_px_640 * 640 / S`` metres (CCVPE:
      ``pixel_distance * 0.113248 / 512 * 640``);
    * orientation: aligned (rotation range 0) or unknown (range 180 deg): the panorama is
      rolled by ``round(rot_deg / 180 * W / 2)`` columns (``torch.roll``, positive = to the
      right), rot_deg uniform in [-range, range]. The paper rounds the offset to whole pixels
      at the served size; these records keep it exact.

Conventions and conversion to satfuse frames (:mod:`sequences.frames`):
    VIGOR panoramas are north-aligned: the centre column looks north and columns run
    clockwise (CCVPE: "0 means heading North, counter-clockwise increasing" for a roll to the
    right; SliceMatch: "angle from North direction clockwise to center line" for a roll to
    the left). satfuse yaw (counter-clockwise from east) of the centre column is therefore
    ``pi/2`` for an aligned panorama and ``pi/2 + 2*pi*roll_px/W`` after a roll of
    ``roll_px`` columns to the right. Positions are ENU about the satellite tile's centre
    (the datum of its north-up raster): ``east_m = -dlon * m_per_px_640``,
    ``north_m = -dlat * m_per_px_640``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError
from .frames import Datum, enu_to_geodetic, wrap_angle
from .io import text_rows

__all__ = [
    "CITIES",
    "CROSS_AREA_TEST_CITIES",
    "CROSS_AREA_TRAIN_CITIES",
    "VIGOR_M_PER_PX_640",
    "VIGOR_SAT_SIZE_PX",
    "VigorItem",
    "VigorLabel",
    "VigorSatRef",
    "VigorSplit",
    "label_file_path",
    "open_vigor",
    "parse_panorama_name",
    "parse_satellite_name",
    "read_label_file",
    "read_satellite_list",
]

CITIES = ("NewYork", "Seattle", "SanFrancisco", "Chicago")
CROSS_AREA_TRAIN_CITIES = ("NewYork", "Seattle")
CROSS_AREA_TEST_CITIES = ("SanFrancisco", "Chicago")
# Metres per pixel of the 640 px satellite images (SliceMatch's corrected values, used by the
# paper's loader and by CCVPE's evaluation).
VIGOR_M_PER_PX_640 = {
    "NewYork": 0.113248,
    "Seattle": 0.100817,
    "SanFrancisco": 0.118141,
    "Chicago": 0.111262,
}
VIGOR_SAT_SIZE_PX = 640
VIGOR_TRAIN_FRACTION = 0.8
CORRECTED_LABEL_ROOT = "splits__corrected"
_N_COLUMNS = 13


@dataclass(frozen=True)
class VigorSatRef:
    """One satellite reference of a label row: its file name, centre and delta (px at 640)."""

    name: str
    lat_deg: float
    lon_deg: float
    dlat_px: float  # satellite centre north of the panorama, px at 640
    dlon_px: float  # satellite centre east of the panorama, px at 640


@dataclass(frozen=True)
class VigorLabel:
    """One panorama with its positive (``refs[0]``) and three semi-positive references."""

    city: str
    pano_name: str
    pano_id: str
    pano_lat_deg: float  # as written in the file name (6 decimals, ~0.1 m)
    pano_lon_deg: float
    refs: tuple[VigorSatRef, VigorSatRef, VigorSatRef, VigorSatRef]
    label_file: Path
    line: int

    @property
    def positive(self) -> VigorSatRef:
        return self.refs[0]


@dataclass(frozen=True)
class VigorItem:
    """Everything a training/evaluation item needs, torch-free.

    Pixel offsets are of the panorama (camera) from the satellite image centre at the served
    size ``sat_size_px``: ``du_px`` to the right (east), ``dv_px`` down (south). ``u_px, v_px``
    are its pixel coordinates with pixel centres at integers (centre = (S-1)/2); the authors
    index from the corner (centre = S/2), half a pixel apart. ``T_sat_cam`` is
    (east_m, north_m, yaw_rad) in the ENU frame of ``sat_datum`` (the tile centre).
    """

    index: int
    city: str
    ground_path: Path
    sat_path: Path
    sat_size_px: int
    m_per_px: float
    du_px: float
    dv_px: float
    u_px: float
    v_px: float
    east_m: float
    north_m: float
    roll_px: int
    ground_width_px: int
    yaw_rad: float
    sat_datum: Datum
    cam_lat_deg: float
    cam_lon_deg: float

    @property
    def T_sat_cam(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.yaw_rad])


def parse_panorama_name(name: str, path: str | Path, line: int | None = None):
    """``<id>,<lat>,<lon>,.jpg`` -> (id, lat_deg, lon_deg)."""
    parts = name.split(",")
    if len(parts) != 4 or not parts[3].lower().endswith((".jpg", ".png")):
        raise InputError(path, f"panorama name '{name}' is not '<id>,<lat>,<lon>,.jpg'", line)
    try:
        lat, lon = float(parts[1]), float(parts[2])
    except ValueError:
        raise InputError(path, f"panorama name '{name}' has a non-numeric lat/lon", line) from None
    _check_latlon(lat, lon, path, line, name)
    return parts[0], lat, lon


def parse_satellite_name(name: str, path: str | Path, line: int | None = None):
    """``satellite_<lat>_<lon>.png`` -> (lat_deg, lon_deg)."""
    if not (name.startswith("satellite_") and name.endswith(".png")):
        raise InputError(path, f"satellite name '{name}' is not 'satellite_<lat>_<lon>.png'", line)
    body = name[len("satellite_") : -len(".png")].split("_")
    if len(body) != 2:
        raise InputError(path, f"satellite name '{name}' is not 'satellite_<lat>_<lon>.png'", line)
    try:
        lat, lon = float(body[0]), float(body[1])
    except ValueError:
        raise InputError(path, f"satellite name '{name}' has a non-numeric lat/lon", line) from None
    _check_latlon(lat, lon, path, line, name)
    return lat, lon


def _check_latlon(lat: float, lon: float, path, line, name: str) -> None:
    if not (np.isfinite(lat) and np.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180):
        raise InputError(path, f"'{name}': latitude/longitude out of range", line)


def read_satellite_list(path: str | Path) -> list[str]:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "satellite_list.txt is missing")
    names = []
    for i, raw in enumerate(path.read_text().splitlines(), start=1):
        name = raw.strip()
        if not name:
            continue
        parse_satellite_name(name, path, i)
        names.append(name)
    if not names:
        raise InputError(path, "satellite list is empty")
    return names


def read_label_file(
    path: str | Path, city: str, satellite_names: set[str] | None = None
) -> list[VigorLabel]:
    """Parse a VIGOR label file. Every row must have 13 columns; the positive must lie inside
    the 640 px tile; with ``satellite_names`` every reference must be listed there."""
    path = Path(path)
    labels: list[VigorLabel] = []
    for i, cols in text_rows(path, "label file"):
        if len(cols) != _N_COLUMNS:
            raise InputError(
                path,
                f"expected {_N_COLUMNS} columns (panorama, then 4 x satellite dlat dlon), "
                f"found {len(cols)}",
                i,
            )
        pano_id, plat, plon = parse_panorama_name(cols[0], path, i)
        refs = []
        for k in range(4):
            name, s_dlat, s_dlon = cols[1 + 3 * k : 4 + 3 * k]
            slat, slon = parse_satellite_name(name, path, i)
            try:
                dlat, dlon = float(s_dlat), float(s_dlon)
            except ValueError:
                raise InputError(
                    path, f"delta of reference {k + 1} ('{s_dlat} {s_dlon}') is not numeric", i
                ) from None
            if not (np.isfinite(dlat) and np.isfinite(dlon)):
                raise InputError(path, f"delta of reference {k + 1} is not finite", i)
            if satellite_names is not None and name not in satellite_names:
                raise InputError(path, f"satellite '{name}' is not in satellite_list.txt", i)
            refs.append(VigorSatRef(name, slat, slon, dlat, dlon))
        half = VIGOR_SAT_SIZE_PX / 2
        if abs(refs[0].dlat_px) >= half or abs(refs[0].dlon_px) >= half:
            raise InputError(path, "positive's delta puts the panorama outside its 640 px tile", i)
        labels.append(VigorLabel(city, cols[0], pano_id, plat, plon, tuple(refs), path, i))
    return labels


def label_file_path(label_dir: Path, area: str, split: str) -> Path:
    """The label file of (area, split) in one city's label folder; ``__corrected`` names first."""
    if area == "same":
        stem = "same_area_balanced_test" if split == "test" else "same_area_balanced_train"
    elif area == "cross":
        stem = "pano_label_balanced"
    else:
        raise ValueError(f"area must be 'same' or 'cross', got {area!r}")
    corrected = label_dir / f"{stem}__corrected.txt"
    return corrected if corrected.is_file() else label_dir / f"{stem}.txt"


def split_cities(area: str, split: str) -> tuple[str, ...]:
    if area == "same":
        return CITIES
    if area == "cross":
        return CROSS_AREA_TEST_CITIES if split == "test" else CROSS_AREA_TRAIN_CITIES
    raise ValueError(f"area must be 'same' or 'cross', got {area!r}")


class VigorSplit:
    """The labels of one (area, split) with the protocol's item API.

    Args:
        root: the VIGOR folder (holds the city folders and the label folder).
        area: ``same`` or ``cross``.
        split: ``train`` (first 80 %), ``val`` (last 20 % of the training file) or ``test``.
        label_root: ``splits__corrected`` (default) or ``splits`` (the original labels).
        check_images: also require every panorama and positive tile to exist.
    """

    def __init__(
        self,
        root: str | Path,
        area: str = "same",
        split: str = "train",
        label_root: str = CORRECTED_LABEL_ROOT,
        check_images: bool = False,
    ):
        self.root = Path(root)
        if split not in ("train", "val", "test"):
            raise ValueError(f"split must be train, val or test, got {split!r}")
        self.area, self.split = area, split
        if not self.root.is_dir():
            raise InputError(self.root, "VIGOR folder not found")
        label_base = self.root / label_root
        if not label_base.is_dir():
            raise InputError(label_base, f"label folder '{label_root}' is missing")
        labels: list[VigorLabel] = []
        for city in split_cities(area, split):
            for sub in (self.root / city / "panorama", self.root / city / "satellite"):
                if not sub.is_dir():
                    raise InputError(sub, f"city {city} is missing its {sub.name}/ folder")
            label_dir = label_base / city
            if not label_dir.is_dir():
                raise InputError(label_dir, f"no labels for city {city}")
            sats = set(read_satellite_list(label_dir / "satellite_list.txt"))
            labels.extend(read_label_file(label_file_path(label_dir, area, split), city, sats))
        if split != "test":
            n_train = int(len(labels) * VIGOR_TRAIN_FRACTION)
            labels = labels[:n_train] if split == "train" else labels[n_train:]
        self.labels = labels
        if check_images:
            for lab in labels:
                for p in (self.ground_path(lab), self.sat_path(lab)):
                    if not p.is_file():
                        raise InputError(lab.label_file, f"image {p} is missing", lab.line)

    def __len__(self) -> int:
        return len(self.labels)

    def ground_path(self, lab: VigorLabel) -> Path:
        return self.root / lab.city / "panorama" / lab.pano_name

    def sat_path(self, lab: VigorLabel) -> Path:
        return self.root / lab.city / "satellite" / lab.positive.name

    def rotation_deg(self, index: int, rotation_range_deg: float, seed: int = 0) -> float:
        """The protocol's heading noise, uniform in [-range, range], reproducible per (seed, index)."""
        if rotation_range_deg == 0:
            return 0.0
        rng = np.random.default_rng([int(seed), int(index)])
        return float(rng.uniform(-1.0, 1.0) * rotation_range_deg)

    def item(
        self,
        index: int,
        sat_size_px: int = 512,
        ground_width_px: int = 640,
        rotation_deg: float = 0.0,
    ) -> VigorItem:
        """The positive pair of row ``index`` served at ``sat_size_px`` (the paper: 512) with the
        panorama (``ground_width_px`` wide; the paper: 640) rolled by ``rotation_deg``."""
        lab = self.labels[index]
        pos = lab.positive
        mpp640 = VIGOR_M_PER_PX_640[lab.city]
        scale = sat_size_px / VIGOR_SAT_SIZE_PX
        du, dv = -pos.dlon_px * scale, pos.dlat_px * scale
        c = (sat_size_px - 1) / 2.0
        east_m, north_m = -pos.dlon_px * mpp640, -pos.dlat_px * mpp640
        roll_px = int(np.round(rotation_deg / 180.0 * ground_width_px / 2.0))
        yaw = float(wrap_angle(np.pi / 2 + 2 * np.pi * roll_px / ground_width_px))
        datum = Datum(pos.lat_deg, pos.lon_deg, 0.0)
        lla = enu_to_geodetic(east_m, north_m, 0.0, datum)
        return VigorItem(
            index=index,
            city=lab.city,
            ground_path=self.ground_path(lab),
            sat_path=self.sat_path(lab),
            sat_size_px=int(sat_size_px),
            m_per_px=mpp640 / scale,
            du_px=du,
            dv_px=dv,
            u_px=c + du,
            v_px=c + dv,
            east_m=east_m,
            north_m=north_m,
            roll_px=roll_px,
            ground_width_px=int(ground_width_px),
            yaw_rad=yaw,
            sat_datum=datum,
            cam_lat_deg=float(lla[0]),
            cam_lon_deg=float(lla[1]),
        )


def open_vigor(root: str | Path, area: str = "same", split: str = "train", **kw) -> VigorSplit:
    """Open one (area, split) of VIGOR; see :class:`VigorSplit`."""
    return VigorSplit(root, area, split, **kw)
