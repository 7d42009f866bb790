#!/usr/bin/env bash
# The paper's runs (issue 24), started or resumed one at a time, from the pinned code in
# runs/paper-code (a git worktree with its own venv; see benchmarks/results/paper/README.md).
#   nohup nice -n 19 bash benchmarks/paper_runs.sh >> runs/paper/log.txt 2>&1 &
# Run it again at the start of every session: finished runs are skipped, the others resume from
# their last checkpoint (every 300 s), a run with no checkpoint starts afresh.
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code-aced50e/.venv/bin/aac}  # new runs; each older run keeps its own (runs/paper/.code-NAME)
. benchmarks/resumable.sh
P="--seed 0 --precision bf16"

one runs/paper newsvendor-aac-500k --domain newsvendor --steps 500000 $P
one runs/paper inventory-aac-500k --domain inventory --steps 500000 $P
one runs/paper newsvendor-sac-500k --domain newsvendor --algo sac --steps 500000 $P
one runs/paper inventory-sac-500k --domain inventory --algo sac --steps 500000 $P
for sp in 70 100; do
    one runs/paper ib$sp-aac-100k --domain industrial-benchmark --env-kwargs setpoint=$sp --steps 100000 $P
    one runs/paper ib$sp-sac-100k --domain industrial-benchmark --env-kwargs setpoint=$sp --algo sac --steps 100000 $P
done
