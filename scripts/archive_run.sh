#!/usr/bin/env bash
# Keep a training run's record in the repository (unchanged copies, no checkpoints):
#   bash scripts/archive_run.sh RUN_DIR NAME
# -> experiments/results/runs/NAME/{config.json,metrics_seed*.jsonl}
set -euo pipefail
run=$1 name=$2
dest=experiments/results/runs/$name
mkdir -p "$dest"
cp "$run/config.json" "$dest/"
cp "$run"/metrics_seed*.jsonl "$dest/"
ls "$dest"
