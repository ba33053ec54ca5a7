"""Which data set layout a folder holds, and what a split name stands for (no torch)."""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError

__all__ = ["dataset_camera_model", "dataset_layout", "parse_split"]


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


def dataset_camera_model(root: str | Path) -> str:
    """``pinhole`` | ``panorama``: the ground camera of the data set in ``root`` (VIGOR:
    panoramas; satfuse's own sets: their ``dataset.json``; KITTI, Ford, Oxford: pinhole)."""
    layout = dataset_layout(root)
    if layout == "vigor":
        return "panorama"
    meta = Path(root) / "dataset.json"
    if layout == "synthetic" and meta.is_file():
        try:
            return str(json.loads(meta.read_text()).get("camera_model", "pinhole"))
        except (OSError, ValueError) as exc:
            raise InputError(meta, f"unreadable data set description ({exc})") from exc
    return "pinhole"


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
