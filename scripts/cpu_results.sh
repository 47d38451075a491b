#!/usr/bin/env bash
# The CPU result files of trained runs, each written by its command (nothing edited by hand):
#   bash scripts/cpu_results.sh HIGL_RUN HIGL_SAFE_RUN [EPISODES_PER_GOAL] [NAME_SUFFIX]
# -> experiments/results/figure5_<suffix>.{json,png}   Fig. 5 curves of both runs
#    experiments/results/table1_<suffix>.{md,csv,json} Table I (the EBT row: the Fig. 3 tree
#                                                       executing HIGL_SAFE_RUN's model)
#    experiments/results/ebt_execution.json            the EBT on the five goals (tree executor)
#    experiments/results/explain_ebt_3_6.5/            one explained EBT episode to (3, 6.5)
set -euo pipefail
higl=$1 safe=$2 eps=${3:-100} suffix=${4:-cpu}
res=experiments/results
ebt-jax figure5 --from-run "$higl" "$safe" --name "figure5_$suffix" --device cpu
ebt-jax table1 --higl-run "$higl" --higl-safe-run "$safe" --episodes-per-goal "$eps" \
  --name "table1_$suffix" --device cpu
ebt-jax eval "$safe" --executor tree --episodes "$eps" --out "$res/ebt_execution.json"
ebt-jax explain "$safe" --goal 3 6.5 --out "$res/explain_ebt_3_6.5"
