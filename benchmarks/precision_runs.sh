#!/usr/bin/env bash
# Issue 23 item 7: the same seeds in fp32 and bf16, so the precision default rests on a
# measured learning comparison (not only on speed). Started or resumed one run at a time,
# from the pinned code in runs/paper-code (the engine the paper runs use):
#   nohup setsid nice -n 19 bash benchmarks/precision_runs.sh >> runs/precision/log.txt 2>&1 &
# Finished runs are skipped, the others resume from their last checkpoint (every 300 s).
# Then `python benchmarks/precision_compare.py` evaluates them and writes the table.
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code/.venv/bin/aac}  # both precisions on the same pinned code (becab50)
. benchmarks/resumable.sh
hold runs/precision

for seed in 0 1 2; do
    for p in bf16 fp32; do
        one runs/precision pendulum-s$seed-$p --domain gym:Pendulum-v1 --steps 20000 --population 4 \
            --set search_space.c.max=8 --seed $seed --precision $p
    done
done
# three epochs at the paper's settings (M 20 x epoch 500 x 3 = 30,000 steps)
for p in bf16 fp32; do
    one runs/precision inventory-s0-$p --domain inventory --steps 30000 --seed 0 --precision $p
done
