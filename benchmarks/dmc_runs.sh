#!/usr/bin/env bash
# Issue 45's first DeepMind Control result: cheetah-run, seed 0, 100k samples with the paper's DMC
# settings (AAC: 5 epochs of 20 members x 1,000 steps), and our SAC at the same samples. Queued after
# the OR runs (benchmarks/queue.sh); resumable like them (resumable.sh): finished runs are skipped,
# the others resume from their last checkpoint. A finished run is packaged by paper_results.py
# (eval.json on 10 fresh episodes from seed 2**31 with per-episode returns, policy.onnx, sweep-k,
# report) into benchmarks/results/dmc/NAME/, then `aac eval --video` adds a short MP4 of the best
# member (needs EGL; skipped with a line where it cannot render).
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code-cf1de12/.venv/bin/aac}
RUNS=${DMC_RUNS:-runs/dmc} RESULTS=${DMC_RESULTS:-benchmarks/results/dmc}
. benchmarks/resumable.sh
hold "$RUNS"
P="--precision auto --threads 2 --seed 0 --steps 100000"
bad=0

run() {  # NAME ARGS...
    local name=$1 py
    if [ -f "$RESULTS/$name/eval.json" ]; then echo "$name: packaged already in $RESULTS/$name/"; return 0; fi
    one "$RUNS" "$@"
    py=$(dirname "$(cat "$RUNS/.code-$name" 2>/dev/null || echo "$AAC")")/python
    echo "$(date -u +%FT%TZ) $name: packaging (paper_results.py, output in $RUNS/$name.log)"
    if "$py" benchmarks/paper_results.py "$name" --runs "$RUNS" --out "$RESULTS" --episodes 10 --sweep-episodes 10 \
            >> "$RUNS/$name.log" 2>&1; then
        MUJOCO_GL=egl "$(dirname "$py")/aac" eval "$RUNS/$name" --video "$RESULTS/$name" --video-episodes 1 \
            >> "$RUNS/$name.log" 2>&1 || echo "$(date -u +%FT%TZ) $name: no video (see $RUNS/$name.log)"
        echo "$(date -u +%FT%TZ) $name: packaged in $RESULTS/$name/ (commit it)"
    else
        echo "$(date -u +%FT%TZ) $name: packaging failed (see $RUNS/$name.log)"; bad=1
    fi
}

run cheetah-run-sac-100k --domain dmc:cheetah-run --algo sac $P
run cheetah-run-aac-100k --domain dmc:cheetah-run $P
exit $bad
