#!/usr/bin/env bash
# The paper-scale experiment (protocol PROTOCOL, default "paper_qvel": "paper" with amendment 1,
# HIGL's observation velocities; 3 rows from 2 trained agents x 8 seeds x 500k steps on MJX in
# the chosen physics), in pieces of <= 5 minutes, each worth having alone:
#   on the GPU host, .whl/ copied along:  bash scripts/gpu_paper.sh            # train for BUDGET s, resumable
#                             PIECE=table1 bash scripts/gpu_paper.sh   # once the runs are done
#                             PIECE=figure5 bash scripts/gpu_paper.sh
#   (PACK=1 archives $OUT's results into one .tgz; BUDGET s of training per piece, default 240;
#    AGENTS="higl": train only these of the protocol's agents; RECORDS_FROM="higl=T.json": the
#    table1 piece reads these rows from an earlier table of the protocol instead of executing them;
#    SHIP="higl_safe ebt": the table1 piece also writes these shipped agents, from the runs of
#    their rows, to $OUT/shipped)
# A piece resumes the runs under RUNS (kept on a warm machine between calls); metrics, logs and
# results go to $OUT. CPU dry run (a test): PROTOCOL=tiny PIECE=all bash scripts/gpu_paper.sh
set -u
. scripts/gpu_env.sh
PROTOCOL=${PROTOCOL:-paper_qvel}; PIECE=${PIECE:-train}; BUDGET=${BUDGET:-240}; RUNS=${RUNS:-runs/protocol}
# compiled programs kept on the machine between pieces (a piece then starts training at once)
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-${RUNS%/}_xla_cache}
export JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=${JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS:-1}
log="$OUT/gpu_paper_${PIECE}.log"
python3 experiments/protocol.py estimate --protocol "$PROTOCOL" 2>&1 | tee -a "$log"
t0=$(date +%s)
if [ "$PIECE" = train ] || [ "$PIECE" = all ]; then
  python3 experiments/protocol.py train --protocol "$PROTOCOL" --runs-root "$RUNS" \
    --time-budget-s "$BUDGET" ${AGENTS:+--agents $AGENTS} 2>&1 | grep -v "import warp\|mujoco_warp" >> "$log"
  python3 experiments/protocol.py status --protocol "$PROTOCOL" --runs-root "$RUNS" | tee -a "$log"
  for d in "$RUNS/$PROTOCOL"/*/; do
    a=$(basename "$d"); mkdir -p "$OUT/runs/$a"; cp "$d"config.json "$d"metrics_seed*.jsonl "$OUT/runs/$a/" 2> /dev/null
  done
fi
if [ "$PIECE" = table1 ] || [ "$PIECE" = all ]; then
  python3 -m ebt_jax.cli table1 --protocol "$PROTOCOL" --protocol-runs-root "$RUNS" \
    --out-dir "$OUT" ${RECORDS_FROM:+--records-from $RECORDS_FROM} 2>&1 | grep -v "import warp\|mujoco_warp" >> "$log"
  for a in ${SHIP:-}; do
    run=$(python3 -c "from ebt_jax.results import protocol as p; print(p.get('$PROTOCOL', '$RUNS').run_dir(p.get('$PROTOCOL').row_agent('$a')))" 2> /dev/null | tail -n 1)
    python3 -m ebt_jax.shipped.make --run "$run" --agent "$a" --out-dir "$OUT/shipped" 2>&1 | grep -v "import warp\|mujoco_warp" >> "$log"
  done
fi
if [ "$PIECE" = figure5 ] || [ "$PIECE" = all ]; then
  python3 -m ebt_jax.cli figure5 --protocol "$PROTOCOL" --protocol-runs-root "$RUNS" \
    --out "$OUT" 2>&1 | grep -v "import warp\|mujoco_warp" >> "$log"
fi
echo "piece $PIECE: $(( $(date +%s) - t0 )) s wall-clock" | tee -a "$log"
# PACK=1: everything in $OUT but the logs goes into one archive (for machines that return few files)
[ "${PACK:-0}" = 1 ] && ( cd "$OUT" && find . -mindepth 1 -maxdepth 1 ! -name "*.log" ! -name gpu.txt ! -name "*.tgz" -printf "%P\n" \
  | tar czf "results_${PIECE}_$(date +%H%M%S).tgz" -T - --remove-files )
tail -n 30 "$log"
