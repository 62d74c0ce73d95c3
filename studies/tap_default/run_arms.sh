#!/usr/bin/env bash
# Runs (or resumes) every arm of the issue-36 study in order, one run at a time: cpu_v1 first (it has no ant run yet),
# then the four one-change arms, then cpu (its ant seeds come from the bf16 table, loeo.REUSED). Rerun to resume:
# finished runs are skipped.
#
#   MINARI_DATASETS_PATH=$PWD/../shared/datasets bash studies/tap_default/run_arms.sh [JOBS]
set -euo pipefail
jobs=${1:-1}
for arm in cpu_v1 seq24 dropout u5000 constant_lr cpu; do
  python -m sb3_tap.zoo sweep "studies/tap_default/sweeps/$arm.yml" --jobs "$jobs"
done
