#!/usr/bin/env bash
# The prepared GPU check: trains the paper's configuration (configs/flownet/kitti.yaml) in
# bf16 on procedural pairs for a few minutes, times inference and the data loader, and
# writes one JSON (flownet/gpu_check.py; about 7 minutes on one GPU).
#
#   scripts/gpu-check.sh                      # -> gpu-check.json
#   scripts/gpu-check.sh --tiny --out x.json  # tiny sizes, a minute on a CPU
#   scripts/gpu-check.sh --help               # --device, --minutes, --workers, --data
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
if [ ! -x "$PY" ]; then PY=python3; fi
exec "$PY" -m flownet.gpu_check "$@"
