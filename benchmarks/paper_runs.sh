#!/usr/bin/env bash
# The paper's runs (issue 24), started or resumed, from the pinned code in runs/paper-code* (git
# worktrees with their own venvs; see benchmarks/results/paper/README.md).
#   nohup nice -n 19 bash benchmarks/paper_runs.sh >> runs/paper/log.txt 2>&1 &
# Run it again at the start of every session: finished runs are skipped, the others resume from
# their last checkpoint (every 300 s), a run with no checkpoint starts afresh.
#
# The headline run goes alone on both cores. The rest go in two lanes side by side, each run on
# one torch thread: on this 2-core machine two 1-thread AAC trainings side by side made 1.03x,
# 1.18x and 1.22x the steps of one 2-thread training in three rounds (newsvendor, bf16;
# `python benchmarks/thread_lanes.py --repeats 2`, benchmarks/results/throughput/thread-lanes-s7.jsonl,
# plus one round by hand; 1-member SAC runs not measured). A run keeps its thread count on resume (config.yaml).
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code-aced50e/.venv/bin/aac}  # new runs; each older run keeps its own (runs/paper/.code-NAME)
. benchmarks/resumable.sh
P="--seed 0 --precision bf16"

one runs/paper newsvendor-aac-500k --domain newsvendor --steps 500000 $P

L="$P --threads 1"  # a lane's failed run ends that lane only; the script's exit says whether any failed
(   one runs/paper inventory-aac-500k --domain inventory --steps 500000 $L
    for sp in 70 100; do
        one runs/paper ib$sp-aac-100k --domain industrial-benchmark --env-kwargs setpoint=$sp --steps 100000 $L
    done ) &
aac=$!
(   one runs/paper newsvendor-sac-500k --domain newsvendor --algo sac --steps 500000 $L
    one runs/paper inventory-sac-500k --domain inventory --algo sac --steps 500000 $L
    for sp in 70 100; do
        one runs/paper ib$sp-sac-100k --domain industrial-benchmark --env-kwargs setpoint=$sp --algo sac --steps 100000 $L
    done ) &
sac=$!
rc=0
wait $aac || rc=1
wait $sac || rc=1
exit $rc
