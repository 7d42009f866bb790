#!/usr/bin/env bash
# Issue 42's runs: heuristic-anchored AAC against the paper's AAC (--anchor none) on both OR
# domains, three training seeds each at 100k steps, then the ablations that say which part carries
# a gain. Started, or resumed, with
#   mkdir -p runs/anchor; (nohup setsid nice -n 19 bash benchmarks/anchor_runs.sh >> runs/anchor/log.txt 2>&1 &)
# at the start of every session: finished runs are skipped, the others resume from their last
# checkpoint (every 300 s), exactly; see resumable.sh. One run at a time on both cores.
# Every anchored run takes the base-stock parameters of the paper table's tuned row
# (benchmarks/results/paper/DOMAIN-aac-500k/baseline-base-stock.json), so the heuristic each run
# starts from is the one its results are paired against. A finished run is packaged at once by
# paper_results.py (eval.json on the paper table's fresh seeds: 1,000 Newsvendor episodes, 100
# inventory; policy.onnx, sweep-k, report) into benchmarks/results/anchor/NAME/, for the session
# to commit; a run packaged there is not trained again. The table: python benchmarks/anchor_table.py
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code-cf1de12/.venv/bin/aac}  # the first commit with --anchor
RUNS=${ANCHOR_RUNS:-runs/anchor} RESULTS=${ANCHOR_RESULTS:-benchmarks/results/anchor}
. benchmarks/resumable.sh
hold "$RUNS"
P="--precision auto --threads 2"
STEPS=100000
base() { echo "benchmarks/results/paper/$1-aac-500k/baseline-base-stock.json"; }
ANCHORED="--anchor base-stock --set obs_scaling=bounds"
bad=0

run() {  # NAME ARGS...: train (or resume) the run, then package it; one packaged already is left alone
    local name=$1 py
    if [ -f "$RESULTS/$name/eval.json" ]; then echo "$name: packaged already in $RESULTS/$name/"; return 0; fi
    one "$RUNS" "$@"  # a failed training ends the script (exit 1)
    py=$(dirname "$(cat "$RUNS/.code-$name" 2>/dev/null || echo "$AAC")")/python
    echo "$(date -u +%FT%TZ) $name: packaging (paper_results.py, output in $RUNS/$name.log)"
    if "$py" benchmarks/paper_results.py "$name" --runs "$RUNS" --out "$RESULTS" >> "$RUNS/$name.log" 2>&1; then
        echo "$(date -u +%FT%TZ) $name: packaged in $RESULTS/$name/ (commit it)"
    else
        echo "$(date -u +%FT%TZ) $name: packaging failed (see $RUNS/$name.log)"; bad=1
    fi
}

# seed 0 of both configurations on both domains first: one session banks about one of them
for seed in 0 1 2; do
    for d in newsvendor inventory; do
        run "$d-anchored-100k-s$seed" --domain "$d" --steps $STEPS --seed $seed $P $ANCHORED --anchor-params "$(base $d)"
        run "$d-none-100k-s$seed" --domain "$d" --steps $STEPS --seed $seed $P
    done
done
# which part carries it (seed 0): the residual action alone (raw observations), the scaling alone
for d in newsvendor inventory; do
    run "$d-residual-only-100k-s0" --domain "$d" --steps $STEPS --seed 0 $P --anchor base-stock --anchor-params "$(base $d)"
    run "$d-scaling-only-100k-s0" --domain "$d" --steps $STEPS --seed 0 $P --set obs_scaling=bounds
done
# a domain none of us tuned: the lot-sizing template's (s,S) rule (its plugin into the pinned venv first;
# the anchored run tunes (s,S) by CMA-ES when it starts). Appended below the loops above, which a running
# invocation has already read: bash reads a script as it goes, so nothing above this line may change.
"$(dirname "$AAC")/python" -c "import aac_lotsizing" 2>/dev/null || "$(dirname "$AAC")/python" -m pip install -q ./examples/lot-sizing-plugin
run "lot-sizing-anchored-100k-s0" --domain lot-sizing --steps $STEPS --seed 0 $P --anchor "(s,S)" --set obs_scaling=bounds
run "lot-sizing-none-100k-s0" --domain lot-sizing --steps $STEPS --seed 0 $P
exit $bad
