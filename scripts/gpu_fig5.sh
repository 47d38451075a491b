#!/usr/bin/env bash
# One device call (< 5 min by default): the paper preset on MJX for one agent and 4 seeds, under a
# wall-clock budget, with the walls="higl" default. Its metrics JSONL come back under $OUT; curves
# are made here with `python experiments/figure5.py --from-run ...`. A follow-up call on the still
# warm machine continues it: RESUME=1 bash scripts/gpu_fig5.sh AGENT BUDGET.
set -u
AGENT=${1:-higl_safe}; BUDGET=${2:-230}
. scripts/gpu_env.sh
RUN=/tmp/runs/gpu_paper_$AGENT
EXTRA=""; [ "${RESUME:-0}" = 1 ] && EXTRA="--resume"
timeout $((BUDGET + 120)) python3 -m ebt_jax.cli train paper-$AGENT --num-seeds 4 --out-dir "$RUN" \
  --time-budget-s "$BUDGET" $EXTRA 2>&1 | tee "$OUT/train_$AGENT.log"
for i in 0 1 2 3; do cp "$RUN/metrics_seed$i.jsonl" "$OUT/${AGENT}_metrics_seed$i.jsonl" 2>/dev/null; done
cp "$RUN/config.json" "$OUT/${AGENT}_config.json" 2>/dev/null
