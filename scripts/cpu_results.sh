#!/usr/bin/env bash
# The CPU result files of trained runs, each written by its command (nothing edited by hand):
#   bash scripts/cpu_results.sh HIGL_RUN HIGL_SAFE_RUN [EPISODES_PER_GOAL] [NAME_SUFFIX] [CHECKPOINT]
# CHECKPOINT: latest (default) or best (each run's best evaluation, RUN_DIR@best); Fig. 5 always
# shows the runs' whole curves.
# -> experiments/results/figure5_<suffix>.{json,png}   Fig. 5 curves of both runs
#    experiments/results/table1_<suffix>.{md,csv,json} Table I (the EBT row: the Fig. 3 tree
#                                                       executing HIGL_SAFE_RUN's model)
#    experiments/results/ebt_execution.json            the EBT on the five goals (tree executor)
#    experiments/results/explain_ebt_3_6.5/            one explained EBT episode to (3, 6.5)
set -euo pipefail
higl=$1 safe=$2 eps=${3:-100} suffix=${4:-cpu} ckpt=${5:-latest}
case $ckpt in
  latest) at="" ;;
  best) at="@best" ;;
  *) echo "CHECKPOINT must be latest or best, got $ckpt" >&2; exit 2 ;;
esac
res=experiments/results
ebt-jax figure5 --from-run "$higl" "$safe" --name "figure5_$suffix" --device cpu
ebt-jax table1 --higl-run "$higl$at" --higl-safe-run "$safe$at" --episodes-per-goal "$eps" \
  --name "table1_$suffix" --device cpu
ebt-jax eval "$safe$at" --executor tree --episodes "$eps" --out "$res/ebt_execution.json"
ebt-jax explain "$safe$at" --goal 3 6.5 --out "$res/explain_ebt_3_6.5"
