#!/usr/bin/env bash
# One device call (< 5 min): every GPU benchmark of the GPU issue, each under its own time limit,
# JSON and logs under $OUT. The paper-scale runs are separate calls: scripts/gpu_fig5.sh AGENT.
#   on the GPU host, .whl/ copied along:  bash scripts/gpu_all.sh
set -u
. scripts/gpu_env.sh
# one log for all (at most 8 files come back from $OUT)
run() { local name=$1 limit=$2; shift 2; echo "== $name ($(date +%T))" | tee -a "$OUT/all.log"; timeout "$limit" "$@" 2>&1 | grep -v "import warp\|mujoco_warp" >> "$OUT/all.log"; echo "rc=$? ($(date +%T))"; }
run env_sps   60  python3 -m benchmarks.env_sps --batches 1,1024,16384,65536,262144 --steps 100 --repeats 2 --c-steps 5000
run bt_tick   40  python3 -m benchmarks.bt_tick --compare-join --batches 1,1024,65536 --repeats 3
run ebt       50  python3 -m benchmarks.ebt --batch 2500 --backends kinematic,mjx --repeats 2
run learners  30  python3 -m benchmarks.learners --seeds 1 16 --updates 200 --repeats 3
run train_sps 80  python3 -m benchmarks.train_sps --seeds 1 8 24 --envs 1 --chunk-steps 5000
run physics   40  python3 -m benchmarks.physics_fidelity --push-steps 2000 --policy-steps 2000 --variants newton1 rk4_shared_contacts --results-dir "$OUT"
for n in env_sps bt_tick ebt learners train_sps; do cp "benchmarks/results/$n.json" "$OUT/" 2>/dev/null; done
tail -n 60 "$OUT/all.log"
