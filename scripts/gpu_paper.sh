#!/usr/bin/env bash
# One device call of the paper's Fig. 5 run (higl, 4 seeds, MJX), bounded by a time budget.
# Usage (device tool, carry .whl): bash scripts/gpu_paper.sh BUDGET_S [--resume]
# A warm machine keeps runs/ between calls, so a second call with --resume continues the run.
set -u
BUDGET=${1:-540}; shift || true
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT/fig5"
nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/gpu.txt" 2>&1
python3 experiments/figure5.py --agents higl --seeds 4 --time-budget-s "$BUDGET" --out "$OUT/fig5" \
    --runs runs "$@" 2>&1 | grep -v "import warp\|mujoco_warp" | tee "$OUT/figure5.log"
cp runs/figure5_paper_higl/metrics_seed*.jsonl runs/figure5_paper_higl/config.json "$OUT/" 2>/dev/null
