"""DistributedDataParallel training on the CPU: gloo backend, 2 processes via torchrun; the
ranks end with the same weights, and a run resumes under another number of processes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from flownet.checkpoint import load_checkpoint
from flownet.config import tiny_config
from flownet.train import train


def _torchrun(config, out, logs, *extra):
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node",
        "2",
        "--log-dir",
        str(logs),
        "--redirects",
        "1",  # each rank's stdout to its own file: the summaries do not interleave
        "-m",
        "fusion.cli",
        "train",
        "--config",
        str(config),
        "--data",
        "synthetic:2",
        "--out",
        str(out),
        "--threads",
        "1",
        "--device",
        "cpu",
        "--no-progress",
        *extra,
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-2000:]
    summaries = {}
    for path in logs.rglob("stdout.log"):
        rank = int(path.parent.name)
        text = path.read_text()
        summaries[rank] = json.loads(text[text.index("{") :])
    assert sorted(summaries) == [0, 1]
    return summaries


@pytest.mark.slow
def test_torchrun_two_processes_gloo_resume_across_process_counts(tmp_path):
    cfg = tiny_config()
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    out = tmp_path / "run"
    # one process, then two resuming it, then one again
    single = train(cfg, "synthetic:2", out, max_steps=1, threads=1, progress=False)
    ranks = _torchrun(path, out, tmp_path / "logs", "--resume", "--max-steps", "2")
    assert ranks[0]["step"] == ranks[1]["step"] == 3
    # gradients averaged over the ranks: both end with the same weights
    assert ranks[0]["parameters_sha256"] == ranks[1]["parameters_sha256"]
    assert ranks[0]["parameters_sha256"] != single["parameters_sha256"]  # they trained on
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["step"] == 3
    assert not any(k.startswith("module.") for k in state["model"])  # plain names
    rows = (out / "log.csv").read_text().splitlines()
    assert len(rows) == 4  # header + one row per step, written by rank 0 only
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3"]
    last = train(cfg, "synthetic:2", out, resume=True, max_steps=1, threads=1, progress=False)
    # the epoch (4 steps of the tiny preset) is the end of this run
    assert last["step"] == 4 and load_checkpoint(out / "checkpoint.pt")["step"] == 4
