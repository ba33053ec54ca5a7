"""scripts/fusion-sidecars.sh: which drives, which seeds, resumable, complete files only."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "fusion-sidecars.sh"

# Stands in for satfuse: logs its arguments; `localize` writes its --out, and fails on a
# drive named in FAIL_ON (as an interrupted run would leave it).
FAKE = """#!/usr/bin/env bash
echo "$*" >> "$LOG"
if [ "$1" = localize ]; then
  while [ $# -gt 0 ]; do
    case "$1" in
      --drive) drive=$2; shift 2;;
      --out) out=$2; shift 2;;
      *) shift;;
    esac
  done
  case "$drive" in *"$FAIL_ON"*) [ -n "$FAIL_ON" ] && exit 1;; esac
  echo rows > "$out"
fi
"""


def _dataset(root: Path) -> Path:
    data = root / "ds"
    data.mkdir()
    (data / "val.txt").write_text(
        "2026_05_02/2026_05_02_drive_0003_sync/0000000000.png 0 0 0\n"
        "2026_05_01/2026_05_01_drive_0003_sync/0000000000.png 0 0 0\n"
        "2026_05_01/2026_05_01_drive_0003_sync/0000000001.png 0 0 0\n"
    )
    (data / "test2.txt").write_text("2026_05_09/2026_05_09_drive_0001_sync/0000000000.png 0 0 0\n")
    return data


def _run(
    tmp_path: Path, data: Path, *splits: str, fail_on: str = ""
) -> subprocess.CompletedProcess:
    fake = tmp_path / "fake-satfuse"
    fake.write_text(FAKE)
    fake.chmod(0o755)
    env = {**os.environ, "SATFUSE": str(fake), "LOG": str(tmp_path / "log"), "FAIL_ON": fail_on}
    return subprocess.run(
        ["bash", str(SCRIPT), str(data), *splits], env=env, capture_output=True, text=True
    )


def test_sidecars_of_val_then_test2_with_seeds_by_place_and_resumable(tmp_path):
    data = _dataset(tmp_path)
    r = _run(tmp_path, data, fail_on="2026_05_09")
    assert r.returncode != 0  # the last drive's localize failed
    side = data / "side"
    for done in ("2026_05_01_drive_0003_sync", "2026_05_02_drive_0003_sync"):
        assert (side / done / "crossview.csv").read_text() == "rows\n"
        assert (side / done / "crossview_offline.csv").read_text() == "rows\n"
    # The failed drive has no crossview.csv, so a rerun does it, and only it.
    assert not (side / "2026_05_09_drive_0001_sync" / "crossview.csv").exists()
    log = (tmp_path / "log").read_text().splitlines()
    sensors = [ln for ln in log if ln.startswith("sensors")]
    assert [ln.split("--seed ")[1].split()[0] for ln in sensors] == ["1", "2", "3"]
    assert "2026_05_01_drive_0003_sync" in sensors[0] and "2026_05_09" in sensors[2]
    # Each drive: the causal rows, then the offline ones (smoothed heading) beside them.
    offline = [ln for ln in log if ln.startswith("localize") and "--prior-heading smoothed" in ln]
    assert len(offline) == 2 and all("crossview_offline.part.csv" in ln for ln in offline)
    (tmp_path / "log").unlink()
    r = _run(tmp_path, data)
    assert r.returncode == 0, r.stderr
    again = (tmp_path / "log").read_text().splitlines()
    assert len(again) == 3 and "--seed 3" in again[0]
    assert all("2026_05_09" in ln for ln in again) and "smoothed" in again[2]
    assert (side / "2026_05_09_drive_0001_sync" / "crossview.csv").is_file()
    assert (side / "2026_05_09_drive_0001_sync" / "crossview_offline.csv").is_file()
    # A drive with its online rows but not its offline ones gets only the latter.
    (side / "2026_05_09_drive_0001_sync" / "crossview_offline.csv").unlink()
    (tmp_path / "log").unlink()
    assert _run(tmp_path, data).returncode == 0
    last = (tmp_path / "log").read_text().splitlines()
    assert len(last) == 1 and "smoothed" in last[0] and "2026_05_09" in last[0]
    assert "3 drives" in r.stdout


def test_a_missing_split_file_is_one_line(tmp_path):
    data = _dataset(tmp_path)
    r = _run(tmp_path, data, "val", "test9")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"{data}/test9.txt: no such split file"]
    assert not (data / "side").exists()
