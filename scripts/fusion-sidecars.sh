#!/usr/bin/env bash
# The fusion sidecars of a data set's drives: simulated consumer GPS and wheel odometry,
# then the shipped network's crossview.csv, for every drive of the val and test2 splits
# (or the splits named), into DATASET/side/<drive>/. These are the drives `satfuse
# fit-noise` fits configs/fusion/network.yaml on (val) and the held-out figures of
# docs/fusion.md are measured on (test2).
#
#   scripts/fusion-sidecars.sh data/ds10k [val test2]
#
# The sensor seed of a drive is its position in the sorted list of the splits' drives
# (val first), so a rerun makes the same files. Each drive gets crossview.csv (query
# headings from the causal GPS/odometry filter: the rows every method may use) and
# crossview_offline.csv (headings from the whole drive's smoother, rows from the first
# frame: what compare's offline methods and the noise fit take). Resumable: a drive whose
# crossview_offline.csv exists is skipped; each CSV appears only once complete.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 DATASET [SPLIT ...]" >&2; exit 2; }
data=$1
shift
splits=("$@")
[ ${#splits[@]} -gt 0 ] || splits=(val test2)
satfuse=${SATFUSE:-satfuse}
command -v "$satfuse" >/dev/null || satfuse=.venv/bin/satfuse

drives=()
for split in "${splits[@]}"; do
  list="$data/$split.txt"
  [ -f "$list" ] || { echo "$list: no such split file" >&2; exit 2; }
  # Each line names a frame as DATE/DRIVE/FRAME.png: the drives, in sorted order.
  while read -r rel; do drives+=("$rel"); done < <(cut -d/ -f1,2 "$list" | sort -u)
done

k=0
for rel in "${drives[@]}"; do
  k=$((k + 1))
  drive="$data/raw_data/$rel"
  side="$data/side/$(basename "$rel")"
  [ -f "$side/crossview_offline.csv" ] && continue
  mkdir -p "$side"
  if [ ! -f "$side/crossview.csv" ]; then
    "$satfuse" sensors --drive "$drive" --gps consumer --odometry wheel --seed "$k" --out "$side" >/dev/null
    "$satfuse" localize --drive "$drive" --sidecars "$side" --out "$side/crossview.part.csv"
    mv "$side/crossview.part.csv" "$side/crossview.csv"
  fi
  "$satfuse" localize --drive "$drive" --sidecars "$side" --prior-heading smoothed \
    --out "$side/crossview_offline.part.csv"
  mv "$side/crossview_offline.part.csv" "$side/crossview_offline.csv"
done
echo "${#drives[@]} drives: $data/side/"
