#!/usr/bin/env bash
# One short device call (< 5 min): training throughput of the paper config on MJX for 1, 4 and 16
# seeds (SPEC §I train_sps; the GPU issue's "16 seeds in <= 2x the wall-clock of 1").
set -u
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/gpu.txt" 2>&1
timeout "${LIMIT:-250}" python3 -m benchmarks.train_sps --seeds 1 4 16 --envs 1 --chunk-steps 5000 2>&1 \
  | grep -v "import warp\|mujoco_warp" | tee "$OUT/train_sps.log"
cp benchmarks/results/train_sps.json "$OUT/" 2>/dev/null
