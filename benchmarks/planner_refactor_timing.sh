#!/bin/bash
# Old/new planner timing on the committed benchmark model, interleaved because the machine is shared: ROUNDS rounds,
# each timing fp32 then bf16, old then new code (new first in even rounds), one process per cell, one torch thread,
# DEC decisions of one env after 5 warm-up ones (benchmarks/planner_refactor_check.py --time). Writes a CSV of the
# median wall-clock and CPU ms per decision of every cell with the 1-minute load average after it.
#   OLD_TREE=/tmp/exp_tree NEW_TREE=$PWD ROUNDS=8 DEC=60 OUT=timing.csv bash benchmarks/planner_refactor_timing.sh
# PLANNING="beam_width:4 expansion:2" times a small search instead of the model's saved settings.
OLD_TREE=${OLD_TREE:-/tmp/exp_tree}; NEW_TREE=${NEW_TREE:-/tmp/wt_planner}
ROUNDS=${ROUNDS:-8}; DEC=${DEC:-60}; OUT=${OUT:-timing.csv}; PLANNING=${PLANNING:-}
SCRIPT="$NEW_TREE/benchmarks/planner_refactor_check.py"
export MINARI_DATASETS_PATH=${MINARI_DATASETS_PATH:-/work/shared/datasets} OMP_NUM_THREADS=1
echo "round,precision,code,median_ms,median_cpu_ms,load1" > "$OUT"
for r in $(seq 1 "$ROUNDS"); do
  for prec in fp32 bf16; do
    if [ $((r % 2)) -eq 1 ]; then order="old new"; else order="new old"; fi
    for code in $order; do
      if [ "$code" = old ]; then tree=$OLD_TREE; else tree=$NEW_TREE; fi
      ms=$(PYTHONPATH=$tree nice -n 19 python "$SCRIPT" --time "$prec" --decisions "$DEC" --planning $PLANNING | tail -1 \
           | python -c "import json, sys; t = json.load(sys.stdin); print(f\"{t['median_ms']},{t['median_cpu_ms']}\")")
      echo "$r,$prec,$code,$ms,$(cut -d' ' -f1 /proc/loadavg)" >> "$OUT"
    done
  done
done
