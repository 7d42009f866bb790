#!/usr/bin/env bash
# The paper's runs (issue 24), started or resumed one at a time, from the pinned code in
# runs/paper-code (a git worktree with its own venv; see benchmarks/results/paper/README.md).
#   nohup nice -n 19 bash benchmarks/paper_runs.sh >> runs/paper/log.txt 2>&1 &
# Run it again at the start of every session: finished runs are skipped, the others resume from
# their last checkpoint (every 300 s), a run with no checkpoint starts afresh.
set -u
cd "$(dirname "$0")/.."
AAC=runs/paper-code/.venv/bin/aac
[ -x "$AAC" ] || { echo "no pinned code: git worktree add runs/paper-code <commit> and make its venv"; exit 2; }
mkdir -p runs/paper

one() {
    local name=$1; shift
    local dir=runs/paper/$name
    if grep -qs '"status": "finished"' "$dir/run.json"; then echo "$name: finished"; return; fi
    echo "$(date -u +%FT%TZ) $name: $( [ -f "$dir/checkpoint.pt" ] && echo resume || echo start)"
    if [ -f "$dir/checkpoint.pt" ]; then
        "$AAC" train --resume "$dir" -q
    else
        rm -rf "$dir"
        "$AAC" train "$@" --seed 0 --precision bf16 --set checkpoint_seconds=300 --run-dir "$dir" -q
    fi || { echo "$(date -u +%FT%TZ) $name: stopped (exit $?)"; exit 1; }
}

one newsvendor-aac-500k --domain newsvendor --steps 500000
one inventory-aac-500k --domain inventory --steps 500000
one newsvendor-sac-500k --domain newsvendor --algo sac --steps 500000
one inventory-sac-500k --domain inventory --algo sac --steps 500000
for sp in 70 100; do
    one ib$sp-aac-100k --domain industrial-benchmark --env-kwargs setpoint=$sp --steps 100000
    one ib$sp-sac-100k --domain industrial-benchmark --env-kwargs setpoint=$sp --algo sac --steps 100000
done
