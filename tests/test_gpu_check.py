"""scripts/gpu-check.sh: its logic (flownet/gpu_check.py) and a whole run at tiny sizes on the CPU."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from flownet.gpu_check import main, training_rate

ROOT = Path(__file__).resolve().parents[1]


def test_training_rate_skips_the_warm_up_steps(tmp_path):
    log = tmp_path / "log.csv"
    rows = ["step,wall_s,loss"] + [f"{k},{10.0 + 0.5 * k},{100.0 - k}" for k in range(1, 21)]
    log.write_text("\n".join(rows) + "\n")
    r = training_rate(log, warmup=5)
    assert r["steps"] == 20
    assert r["steps_per_s"] == pytest.approx(2.0)  # 0.5 s a step once warm
    assert (r["loss_start"], r["loss_end"]) == (99.0, 80.0)
    assert r["loss_end_mean_last10"] == pytest.approx(84.5)


def test_a_missing_gpu_is_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["--device", "cuda", "--out", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "CUDA is not available" in err[0]
    assert not (tmp_path / "c.json").exists()


@pytest.mark.slow
def test_the_script_runs_tiny_on_the_cpu(tmp_path):
    out = tmp_path / "check.json"
    res = subprocess.run(
        [str(ROOT / "scripts" / "gpu-check.sh"), "--tiny", "--device", "cpu", "--out", str(out),
         "--no-progress"],
        capture_output=True, text=True, timeout=240,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHON": sys.executable},
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    r = json.loads(out.read_text())
    assert r["device"] == "cpu" and r["tiny"] and r["device_name"]
    t = r["training"]
    assert t["batch"] == 2 and t["steps"] == 4 and t["steps_per_s"] > 0
    assert math.isfinite(t["loss_start"]) and math.isfinite(t["loss_end"])
    prec = r["precision"]
    for batch in (1, 8):
        row = r["inference"][f"tiny-{prec}-b{batch}"]
        assert row["ms_per_frame_p50"] > 0
        assert row["frames_per_s"] == pytest.approx(1000.0 / row["ms_per_frame_p50"])
    assert [x["workers"] for x in r["loader"]] == [0, 1]
    assert all(x["pairs_per_s"] > 0 for x in r["loader"])
    assert r["loader_vs_training"]["bottleneck"] in ("loader", "network")
    assert "training steps/s at batch 2" in res.stdout
