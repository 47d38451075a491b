#!/usr/bin/env bash
# One device call: every benchmark on the GPU, logs and JSON under $OUT.
# Usage (device tool, carry .whl): bash scripts/gpu_bench.sh
set -u
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/gpu.txt" 2>&1
python3 -c "import jax; print(jax.__version__, jax.devices())" >> "$OUT/gpu.txt" 2>&1
run() { local name=$1 limit=$2; shift 2; echo "== $name ($(date +%T))"; timeout "$limit" "$@" > "$OUT/$name.log" 2>&1; echo "rc=$? ($(date +%T))"; tail -n 25 "$OUT/$name.log"; }
run bt_tick   70  python3 -m benchmarks.bt_tick --compare-join --batches 1,1024,65536,262144
run env_sps  180  python3 -m benchmarks.env_sps --batches 1,1024,16384,65536,262144 --steps 200
run learners  90  python3 -m benchmarks.learners --seeds 1 16
run train_sps 215 python3 -m benchmarks.train_sps --seeds 1 4 16 --envs 1 --chunk-steps 5000
cp benchmarks/results/*.json "$OUT/" 2>/dev/null
