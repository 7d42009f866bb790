#!/usr/bin/env bash
# The paper's runs (issue 24), started or resumed, from the pinned code in runs/paper-code* (git
# worktrees with their own venvs; see benchmarks/results/paper/README.md).
#   nohup setsid nice -n 19 bash benchmarks/paper_runs.sh >> runs/paper/log.txt 2>&1 &
# Run it again at the start of every session: finished runs are skipped, the others resume from
# their last checkpoint (every 300 s), a run with no checkpoint starts afresh. On a new machine
# the pinned worktree and venv are made again first (resumable.sh -> pin_code.sh).
#
# The headline run goes alone on both cores. The other seven then go through one queue, shortest
# first (issue 24's short ablations, benchmarks/ablations.sh, before the ~12 h AAC inventory run),
# one run at a time on both cores (`--threads 2`; PAPER_LANES=2: two workers side by side,
# one thread each). Two 1-thread AAC trainings side by side made 1.03x, 1.18x and 1.22x the steps
# of one 2-thread training (newsvendor, bf16; `python benchmarks/thread_lanes.py --repeats 2`,
# benchmarks/results/throughput/thread-lanes-s7.jsonl), so two lanes finish the queue a little
# sooner in all, but each run takes about twice as long: a new machine loses the runs in progress
# (sessions 10 and 12 began on one), and a session of 3 h could not finish either of two 100k-step
# AAC IB runs side by side (0.44 population steps/s each, bf16, Xeon with avx512_bf16; 5,000 are
# needed), so one lane banks the runs that fit into a session. A run keeps its thread count on
# resume (config.yaml), which bit-exact resume needs.
# A worker takes the next run in QUEUE that no worker of this invocation has taken.
# Precision `auto`: bf16 where the CPU has AMX or avx512_bf16, else fp32 (an AMD EPYC with
# neither ran batched bf16 matmuls at 1.3 GFLOP/s against 121 in fp32); config.yaml records
# which, and a resume keeps it. A worker whose run fails stops; another goes on; the exit says whether any failed.
# Unless a run failed, the runs in progress at a stop are the first unfinished ones in QUEUE
# (one per worker), so the next invocation resumes exactly those. One invocation at a time (`hold`: a
# second one, started while the first still trains, says so and exits).
# A finished run is packaged at once (`paper_results.py`: evaluation on fresh seeds, policy
# export, sweep over k, report) into benchmarks/results/paper/NAME/ of this work tree, for the
# next session to commit; a run whose eval.json is there already is left as it is.
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code-4d6ce91/.venv/bin/aac}  # new runs; each older run keeps its own (runs/paper/.code-NAME)
RUNS=${PAPER_RUNS:-runs/paper} RESULTS=${PAPER_RESULTS:-benchmarks/results/paper}  # other roots: the tests
ABL_RUNS=${ABLATION_RUNS:-runs/ablations} ABL_RESULTS=${ABLATION_RESULTS:-benchmarks/results/ablations}
. benchmarks/resumable.sh

package() {  # NAME: paper_results.py with the python of the run's own pinned code; 1 if it failed
    local name=$1 py
    py=$(dirname "$(cat "$RUNS/.code-$name" 2>/dev/null || echo "$AAC")")/python
    echo "$(date -u +%FT%TZ) $name: packaging (paper_results.py, output in $RUNS/$name.log)"
    if "$py" benchmarks/paper_results.py "$name" --runs "$RUNS" --out "$RESULTS" >> "$RUNS/$name.log" 2>&1; then
        echo "$(date -u +%FT%TZ) $name: packaged in $RESULTS/$name/ (commit it)"
    else
        echo "$(date -u +%FT%TZ) $name: packaging failed (see $RUNS/$name.log)"
        return 1
    fi
}

recover() {  # NAME: a run whose packaging a shutdown cut off after the export, its run directory gone
    local name=$1 py  # (a new machine): its population rebuilt from policy.onnx (paper_recover.py)
    py=$(dirname "$AAC")/python
    echo "$(date -u +%FT%TZ) $name: trained and exported, not evaluated, its run directory gone: recovering its population from $RESULTS/$name/policy.onnx"
    "$py" benchmarks/paper_recover.py "$name" --runs "$RUNS" --results "$RESULTS" >> "$RUNS/$name.log" 2>&1 || {
        echo "$(date -u +%FT%TZ) $name: recovery failed (see $RUNS/$name.log)"; return 1; }
    echo "$AAC" > "$RUNS/.code-$name"
}

finish() {  # NAME ARGS...: train (or resume) the run, then package it; a run packaged already is left
    local name=$1                        # alone, even where its run directory is gone (a new machine)
    if [ -f "$RESULTS/$name/eval.json" ]; then echo "$name: packaged already in $RESULTS/$name/"; return 0; fi
    if [ -f "$RESULTS/$name/policy.onnx" ] && [ -f "$RESULTS/$name/policy.json" ] \
            && [ ! -f "$RUNS/$name/final.pt" ] && [ ! -f "$RUNS/$name/checkpoint.pt" ]; then
        recover "$name" || return 1
        package "$name" || return 1
        # the lost packaging's sweep ran on the same fresh seeds: the same returns, or the recovery is wrong
        "$(dirname "$AAC")/python" benchmarks/paper_recover.py "$name" --results "$RESULTS" \
            --check "$RUNS/$name/sweep-k.before.json" || { echo "$(date -u +%FT%TZ) $name: recovered sweep differs"; return 1; }
        return 0
    fi
    one "$RUNS" "$@"  # a failed training ends the caller (exit 1)
    package "$name"
}

main() {  # in a function, so that bash has read the whole script before it runs any of it
    hold "$RUNS"
    rm -rf "$RUNS"/.claims-*  # left by an invocation that was killed; none other can be alive now
    local P="--seed 0 --precision auto" rc=0  # bf16 where the CPU has bf16 matmul units, else fp32
    finish newsvendor-aac-500k --domain newsvendor --steps 500000 $P || rc=1

    local lanes=${PAPER_LANES:-1}  # workers side by side, 2/lanes torch threads per run (2 cores)
    L="$P --threads $(( 2 / lanes ))"
    local IB="--domain industrial-benchmark --steps 100000 --env-kwargs setpoint"
    QUEUE=(  # the shortest first, so that what can finish within a session is banked before a new machine:
        # on this AMD EPYC (fp32, 1 thread) a 1-member SAC IB epoch (1,000 steps) took ~20 s
        "ib70-sac-100k $IB=70 --algo sac"
        "ib100-sac-100k $IB=100 --algo sac"
        "newsvendor-sac-500k --domain newsvendor --algo sac --steps 500000"
        "inventory-sac-500k --domain inventory --algo sac --steps 500000"
        "ib70-aac-100k $IB=70"
        "ib100-aac-100k $IB=100"
        "ablations"  # issue 24's "if AAC falls short" (ablations.sh): AAC IB 70 scored below our SAC
        "inventory-aac-500k --domain inventory --steps 500000"
        # not paper rows: the budget check of the ablations' README. AAC IB 70 at 100k steps (5 epochs
        # per member, the paper's settings imply ~50) scored below our SAC, and no published choice
        # tried explains it; three times the budget says whether AAC is only slower to get there, and
        # SAC given the same three times (~1.2 h, so first) is what it must then pass
        "ib70-sac-300k --domain industrial-benchmark --steps 300000 --env-kwargs setpoint=70 --algo sac"
        "ib70-aac-300k --domain industrial-benchmark --steps 300000 --env-kwargs setpoint=70"
    )
    claims=$RUNS/.claims-$$
    mkdir -p "$claims"
    local workers=() w i
    for ((i = 0; i < lanes; i++)); do worker & workers+=($!); done
    for w in "${workers[@]}"; do wait "$w" || rc=1; done
    rm -rf "$claims"
    return $rc
}

worker() {  # the next job of QUEUE that no worker has claimed, until none is left; 1 if a packaging failed
    local job name bad=0
    for job in "${QUEUE[@]}"; do
        set -- $job
        name=$1; shift
        mkdir "$claims/$name" 2>/dev/null || continue  # taken by the other worker (mkdir is atomic)
        if [ "$name" = ablations ]; then  # ten short runs of its own, each packaged when it finishes
            echo "$(date -u +%FT%TZ) ablations: benchmarks/ablations.sh (its log: $ABL_RUNS/log.txt)"
            mkdir -p "$ABL_RUNS"
            ABLATION_RUNS=$ABL_RUNS ABLATION_RESULTS=$ABL_RESULTS ABLATION_THREADS=${L##*--threads } AAC=$AAC \
                bash benchmarks/ablations.sh \
                >> "$ABL_RUNS/log.txt" 2>&1 && echo "$(date -u +%FT%TZ) ablations: all packaged in $ABL_RESULTS/" || {
                echo "$(date -u +%FT%TZ) ablations: a run or its packaging failed (see $ABL_RUNS/log.txt)"; bad=1; }
            continue
        fi
        finish "$name" $L "$@" || bad=1  # a job's own options after $L: the last one given wins
    done
    return $bad
}

main "$@"
exit $?
