import subprocess
import sys

import pytest

from fusion.cli import main
from sequences.sidecars import read_gps_csv, read_odometry_csv
from tests.drive_fixtures import circle_poses, write_drive


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_inspect_and_sensors_on_a_drive(tmp_path, capsys):
    drive = write_drive(tmp_path / "raw", circle_poses(300))
    code, out, _ = run(
        ["sensors", "--drive", drive, "--gps", "consumer", "--odometry", "wheel", "--seed", 5],
        capsys,
    )
    assert code == 0 and "gps.csv" in out
    assert len(read_gps_csv(drive / "gps.csv")) >= 28
    assert len(read_odometry_csv(drive / "odometry.csv")) == 300
    code, out, _ = run(["inspect", drive, "--out", tmp_path / "track.png"], capsys)
    assert code == 0
    assert "frames         300" in out and "gps.csv        " in out and "30 rows" in out
    assert (tmp_path / "track.png").read_bytes()[:4] == b"\x89PNG"


def test_sensors_out_folder_and_determinism(tmp_path, capsys):
    drive = write_drive(tmp_path / "raw", circle_poses(200))
    for name in ("a", "b"):
        assert (
            run(["sensors", "--drive", drive, "--seed", 1, "--out", tmp_path / name], capsys)[0]
            == 0
        )
    for f in ("gps.csv", "odometry.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    assert not (drive / "gps.csv").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["inspect", "{tmp}"], "not a KITTI raw drive folder"),
        (["inspect", "{tmp}/missing"], "drive folder does not exist"),
        (["sensors", "--drive", "{drive}", "--gps", "nope"], "unknown sensors/gps preset 'nope'"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, argv, message):
    drive = write_drive(tmp_path / "raw", circle_poses(20))
    argv = [a.format(tmp=tmp_path / "empty", drive=drive) for a in argv]
    (tmp_path / "empty").mkdir()
    code, out, err = run(argv, capsys)
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1


def test_corrupt_drive_writes_nothing(tmp_path, capsys):
    drive = write_drive(tmp_path / "raw", circle_poses(20))
    (drive / "oxts" / "data" / "0000000007.txt").write_text("1 2 3\n")
    code, _, err = run(["sensors", "--drive", drive, "--out", tmp_path / "out"], capsys)
    assert code == 2 and "0000000007.txt:1: expected 30 OXTS fields, found 3" in err
    assert not (tmp_path / "out" / "gps.csv").exists()


def test_error_line_stands_apart_from_an_open_progress_bar(capsys, monkeypatch):
    """A command that fails while its progress bar is open (compare's "methods" bar when
    iSAM2 refuses a graph) prints its error on a line of its own, not glued to the bar."""
    import argparse

    from tqdm import tqdm

    from fusion import cli
    from sequences.errors import SatfuseError

    def fails(args):
        bar = tqdm(total=7, desc="methods")
        bar.update(4)
        raise SatfuseError("iSAM2 cannot solve the graph at frame 1")

    monkeypatch.setattr(
        cli, "build_parser", lambda: _Parser(argparse.Namespace(command="compare", func=fails))
    )
    assert cli.main([]) == 2
    lines = capsys.readouterr().err.replace("\r", "\n").splitlines()
    assert "satfuse compare: error: iSAM2 cannot solve the graph at frame 1" in lines


class _Parser:
    def __init__(self, ns):
        self.ns = ns

    def parse_args(self, argv):
        return self.ns


def test_console_script_prints_no_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "fusion.cli", "inspect", str(tmp_path)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "not a KITTI raw drive folder" in proc.stderr


@pytest.mark.realdata
def test_inspect_and_sensors_on_real_drives(shared_data, tmp_path, capsys):
    for rel in (
        "kitti/raw/2011_10_03/2011_10_03_drive_0027_sync",
        "kitti/raw/2011_09_26/2011_09_26_drive_0005_sync",
    ):
        out = tmp_path / rel.split("/")[-1]
        code, _, _ = run(
            ["sensors", "--drive", shared_data / rel, "--out", out, "--gps", "urban"], capsys
        )
        assert code == 0
        code, text, _ = run(
            ["inspect", shared_data / rel, "--sidecars", out, "--out", out / "track.png"], capsys
        )
        assert code == 0 and "odometry.csv   " in text and (out / "track.png").is_file()
