#!/usr/bin/env bash
# One 10-minute device call: the benchmarks (tight limits), then the Fig. 5 paper run with the
# time that is left (resumable: a second call on the warm machine runs gpu_paper.sh BUDGET --resume).
set -u
T0=$(date +%s)
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT/fig5"
nvidia-smi --query-gpu=name,memory.total --format=csv > "$OUT/gpu.txt" 2>&1
run() { local name=$1 limit=$2; shift 2; echo "== $name ($(date +%T))"; timeout "$limit" "$@" 2>&1 | grep -v "import warp\|mujoco_warp" > "$OUT/$name.log"; echo "rc=$? ($(date +%T))"; tail -n 22 "$OUT/$name.log"; }
run bt_tick   45  python3 -m benchmarks.bt_tick --compare-join --batches 1,1024,65536,262144 --repeats 3
run env_sps   90  python3 -m benchmarks.env_sps --batches 1,1024,16384,65536,262144 --steps 100 --repeats 2 --c-steps 5000
run learners  50  python3 -m benchmarks.learners --seeds 1 16 --updates 200 --repeats 3
run train_sps 75  python3 -m benchmarks.train_sps --seeds 4 --envs 1 --chunk-steps 5000
cp benchmarks/results/*.json "$OUT/" 2>/dev/null
LEFT=$(( ${TOTAL:-565} - ($(date +%s) - T0) ))
echo "== figure5 with ${LEFT}s ($(date +%T))"
python3 experiments/figure5.py --agents higl --seeds 4 --time-budget-s "$LEFT" --out "$OUT/fig5" \
    --runs runs 2>&1 | grep -v "import warp\|mujoco_warp" | tee "$OUT/figure5.log" | tail -n 30
cp runs/figure5_paper_higl/metrics_seed*.jsonl "$OUT/" 2>/dev/null
