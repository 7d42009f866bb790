#!/usr/bin/env bash
# The background queue, in order: issue 42's OR runs (anchor_runs.sh), then issue 45's DMC runs
# (dmc_runs.sh), then the paper runs' leftovers (paper_runs.sh: ib70-aac-300k). Start or resume it
# at the start of every session:
#   mkdir -p runs; (nohup setsid nice -n 19 bash benchmarks/queue.sh >> runs/queue.log 2>&1 &)
# Each script skips what is finished and resumes the rest; a script still running from an earlier
# start holds its lock, and this one waits for it before going on. One run at a time on both cores.
set -u
cd "$(dirname "$0")/.."
for step in "anchor runs/anchor" "dmc runs/dmc" "paper runs/paper"; do
    set -- $step
    mkdir -p "$2"
    flock "$2/.lock" true  # an invocation started earlier holds it while it trains: wait for it
    echo "$(date -u +%FT%TZ) queue: $1"
    bash "benchmarks/$1_runs.sh" >> "$2/log.txt" 2>&1 || { echo "$(date -u +%FT%TZ) queue: $1 failed (see $2/log.txt)"; exit 1; }
done
echo "$(date -u +%FT%TZ) queue: all done"
