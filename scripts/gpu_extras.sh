#!/usr/bin/env bash
# One device call (< 5 min) of the GPU issue's runs that need no paper-scale training, each under
# its own time limit, results and one log under $OUT:
#   shield   Table I of the shipped agents on MJX (chosen physics) with and without the shield,
#            500 episodes per goal and seed (the paper's count); SHIPPED_DIR: agents from there
#            (e.g. paper-scale ones, carried along), SHIELD_AGENTS: these rows, SHIELD_NAME: the name
#   evolve   `ebt-jax evolve` at population 4,096 on the shipped HIGL Safe's leaves (resumed by a
#            later call on the same machine; the generations so far come back under $OUT/runs/);
#            EVOLVE_ARGS: further flags (e.g. "--steps-weight 0.2"), EVOLVE_DIR / EVOLVE_NAME: its run
#            directory and result name
#   tree     Table I of the shipped EBT and its twin executed by the tree file TREE (default: the
#            time-costed evolved tree) on MJX (chosen physics), 500 episodes per goal
#   physics  physics_fidelity of the chosen variant with the GPU's numerics
#   profile  where one steady paper-preset training chunk's time goes, by part (benchmarks.profile_chunk;
#            PROFILE_SEEDS seeds, default 8; PROFILE_WITH: agents trained in one program with HIGL,
#            e.g. higl_safe for the protocol's program), its 30 longest instructions with their
#            source lines, and the compiled program's HLO (profile_chunk_N.hlo.gz)
#   sps      training env steps/s of 1 and 24 seeds (SPS_SEEDS) in one run (benchmarks.train_sps);
#            SPS_PRECISION: JAX's default matmul precision for the run (e.g. tensorfloat32);
#            SPS_XLA_FLAGS: XLA_FLAGS for the run, SPS_TAG: a suffix naming them in the results file;
#            SPS_WITH: agents trained in one program with HIGL (higl_safe: the protocol's program);
#            SPS_BASELINE: a baseline tree's ebt_jax/ and benchmarks/ (e.g. `git archive C ebt_jax
#            benchmarks | tar -x -C .baseline`, carried along), timed after this tree's, same call
#   run_all  benchmarks/run_all.py (RUN_ALL_ARGS: further flags, e.g. "--skip train,train_ops")
#   precision  benchmarks.matmul_precision: the trainer's layer shapes at 24 seeds under each dot algorithm
#   bt_tick  benchmarks.bt_tick with every join mode, the compiled ops per tick (--ops), a
#            trace of each program at the largest batch (--profile), each program's HLO and
#            kernels (--dump-dir, as bt_tick_dump.tgz)
#   ebt      benchmarks.ebt's execution section at batch EBT_BATCH (default 65,535: 13,107 episodes
#            per Table I goal) on the shipped EBT and the fresh workload (EBT_COMPONENTS), EBT_BACKENDS
#            (twin and MJX); EBT_PROFILE=1: each executor's kernels too (--profile-dir, as
#            ebt_profile.tgz)
#   on the GPU host, .whl/ copied along:  bash scripts/gpu_extras.sh        (STEPS="evolve shield" picks and orders;
#                             the default is "physics evolve shield"; profile and sps when named)
set -u
. scripts/gpu_env.sh
card=$(tail -n 1 "$OUT/gpu.txt" | cut -d, -f1)
log="$OUT/gpu_extras.log"
run() { local name=$1 limit=$2; shift 2; echo "== $name ($(date +%T), limit ${limit}s)" | tee -a "$log"
  timeout "$limit" "$@" 2>&1 | grep -v "import warp\|mujoco_warp" >> "$log"; echo "rc=${PIPESTATUS[0]} ($(date +%T))" | tee -a "$log"; }
# a folder of many files (HLO dumps, kernel tables) as one archive beside the results
bundle() { [ -d "$OUT/$1" ] && tar czf "$OUT/$1.tgz" -C "$OUT" "$1" && rm -r "${OUT:?}/$1"; }
for step in ${STEPS:-physics evolve shield}; do
  case $step in
    shield) run shield "${SHIELD_S:-150}" python3 -m ebt_jax.cli table1 --shipped --shield --backend mjx \
      --physics rk4_shared_contacts --episodes-per-goal "${EPISODES:-500}" --out-dir "$OUT" \
      ${SHIPPED_DIR:+--shipped-dir $SHIPPED_DIR} ${SHIELD_AGENTS:+--agents $SHIELD_AGENTS} \
      --name "${SHIELD_NAME:-table1_shield_shipped_mjx}" --device "$card" ;;
    evolve) ev=${EVOLVE_DIR:-runs/evolve_${POPULATION:-4096}}  # kept on a warm machine: a later call resumes it
      run evolve "${EVOLVE_S:-120}" python3 -m ebt_jax.cli evolve --population "${POPULATION:-4096}" \
        --generations "${GENERATIONS:-8}" --out-dir "$ev" --results "$OUT/${EVOLVE_NAME:-evolve_${POPULATION:-4096}}.json" \
        $([ -f "$ev/population.npz" ] && echo --resume) ${EVOLVE_ARGS:-}
      mkdir -p "$OUT/$ev" && cp "$ev"/*.json "$ev"/*.txt "$ev"/*.xml "$OUT/$ev/" 2> /dev/null ;;  # generations so far
    tree) run tree "${TREE_S:-150}" python3 -m ebt_jax.cli table1 --shipped --agents ebt \
      --tree "${TREE:-experiments/results/evolve_timed_best.xml}" --backend mjx --physics rk4_shared_contacts \
      --episodes-per-goal "${EPISODES:-500}" --out-dir "$OUT" --device "$card" ;;
    physics) run physics "${PHYSICS_S:-60}" python3 -m benchmarks.physics_fidelity --push-steps "${FIDELITY_STEPS:-10000}" \
      --policy-steps "${FIDELITY_STEPS:-10000}" --variants rk4_shared_contacts --results-dir "$OUT" ;;
    profile) pname="profile_chunk_${PROFILE_SEEDS:-8}${PROFILE_WITH:+_with_${PROFILE_WITH// /_}}"
      run profile "${PROFILE_S:-200}" python3 -m benchmarks.profile_chunk --results-dir "$OUT" \
      --agent higl ${PROFILE_WITH:+--one-program-with $PROFILE_WITH} --seeds "${PROFILE_SEEDS:-8}" --name "$pname" \
      --trace-dir /tmp/profile_chunk --top 30 --hlo-out "$OUT/$pname.hlo.gz" ;;
    sps) seeds=${SPS_SEEDS:-1 24}
      sps_name="train_sps_${seeds// /_}${SPS_WITH:+_with_${SPS_WITH// /_}}${SPS_PRECISION:+_$SPS_PRECISION}${SPS_TAG:+_$SPS_TAG}"
      # this tree, then (SPS_BASELINE) the baseline tree's ebt_jax/ and benchmarks/ on the same machine
      for tree in . ${SPS_BASELINE:-}; do
        run "sps ($tree)" "${SPS_S:-280}" env ${SPS_PRECISION:+JAX_DEFAULT_MATMUL_PRECISION=$SPS_PRECISION} \
          ${SPS_XLA_FLAGS:+XLA_FLAGS="$SPS_XLA_FLAGS"} PYTHONPATH="$(realpath "$tree"):$PYTHONPATH" \
          python3 "$tree/benchmarks/train_sps.py" --seeds $seeds --envs 1 --chunk-steps 5000 --agent higl \
          ${SPS_WITH:+--one-program-with $SPS_WITH} --results-dir "$OUT" \
          --name "$sps_name$([ "$tree" = . ] || echo _baseline)"
      done ;;
    precision) run precision "${PRECISION_S:-90}" python3 -m benchmarks.matmul_precision --results-dir "$OUT" ;;
    bt_tick) run bt_tick "${BT_TICK_S:-90}" python3 -m benchmarks.bt_tick --batches 1,1024,65536,262144 \
      --compare-join --ops --profile --repeats 3 --dump-dir "$OUT/bt_tick_dump" --results-dir "$OUT"
      bundle bt_tick_dump ;;
    run_all) run run_all "${RUN_ALL_S:-280}" python3 benchmarks/run_all.py --results-dir "$OUT" ${RUN_ALL_ARGS:-} ;;
    ebt) run ebt "${EBT_S:-290}" python3 -m benchmarks.ebt --sections execution --batch "${EBT_BATCH:-65535}" \
      --components "${EBT_COMPONENTS:-shipped:ebt,fresh}" --backends "${EBT_BACKENDS:-kinematic,mjx}" --repeats 2 --results-dir "$OUT" \
      ${EBT_PROFILE:+--profile-dir "$OUT/ebt_profile"}
      bundle ebt_profile ;;
    *) echo "unknown step $step" | tee -a "$log" ;;
  esac
done
tail -n 40 "$log"
