#!/usr/bin/env bash
# Issue 42's runs: heuristic-anchored AAC against the paper's AAC (--anchor none) on both OR
# domains, three training seeds each at 100k steps, then the ablations that say which part carries
# a gain. Started, or resumed, with
#   mkdir -p runs/anchor; (nohup setsid nice -n 19 bash benchmarks/anchor_runs.sh >> runs/anchor/log.txt 2>&1 &)
# at the start of every session (benchmarks/queue.sh does it): finished runs are skipped, the others
# resume from their last checkpoint (every 300 s), exactly; see resumable.sh. One run at a time.
# Every anchored run takes the base-stock parameters of the paper table's tuned row
# (benchmarks/results/paper/DOMAIN-aac-500k/baseline-base-stock.json), so the heuristic each run
# starts from is the one its results are paired against. A finished run is packaged at once by
# paper_results.py (eval.json on the paper table's fresh seeds: 1,000 Newsvendor episodes, 100
# inventory; policy.onnx, sweep-k, report) into benchmarks/results/anchor/NAME/, for the session
# to commit; a run packaged there is not trained again. The table: python benchmarks/anchor_table.py
#
# "anchored2" is the configuration the lever screen chose (benchmarks/results/anchor/levers.md):
# a correction of at most ±10 units on Newsvendor with features standardized by their measured
# mean/std, ±5 per stage on the inventory chain with features scaled by their bounds. The first
# configuration ("anchored": ±50 / ±20, bounds) lost 4.3 ×1e-4 to base-stock on Newsvendor after
# 30k steps and is not run further (runs/anchor/newsvendor-anchored-100k-s0 keeps its 3 epochs).
#
# Session 21's screen (levers.md) found what the long runs now start with, on code pinned at ee87aae
# (correction_penalty, newsvendor's fractile heuristic in a form onnxruntime runs): on Newsvendor, the anchor is the fractile
# rule (the one-period newsvendor quantile with or-gym's purchase term; untuned it beats the tuned
# base-stock by +0.345 ± 0.032 ×1e-4 on the 1,000 fresh episodes), the correction penalized
# (correction_penalty=1) and persistence fixed at k = 1 (a held order costs the rule); on inventory,
# the base-stock anchor with the same penalty (seed 0 only, since the horizon rule below replaced it).
# anchored2's seed 0 (stopped at step 15,160 on a machine since replaced) runs again from step 0,
# last, as the unpenalized row.
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code-5dc3b3d/.venv/bin/aac}  # obs_scaling: measured, fitness/anchor in the metrics
RUNS=${ANCHOR_RUNS:-runs/anchor} RESULTS=${ANCHOR_RESULTS:-benchmarks/results/anchor}
. benchmarks/resumable.sh
hold "$RUNS"
P="--precision auto --threads 2"
STEPS=100000
base() { echo "benchmarks/results/paper/$1-aac-500k/baseline-base-stock.json"; }
anchored() {  # DOMAIN: the anchored2 flags
    case $1 in
        newsvendor) echo "--anchor base-stock --anchor-params $(base "$1") --set anchor_scale=10 --set obs_scaling=measured" ;;
        inventory) echo "--anchor base-stock --anchor-params $(base "$1") --set anchor_scale=5 --set obs_scaling=bounds" ;;
    esac
}
penalized() {  # DOMAIN: the flags of session 21's configurations
    case $1 in
        newsvendor) echo "--anchor fractile --anchor-params benchmarks/results/anchor/newsvendor-fractile.json --set anchor_scale=10 --set obs_scaling=measured --set correction_penalty=1 --set fixed_hparams.k=1" ;;
        inventory) echo "--anchor base-stock --anchor-params $(base "$1") --set anchor_scale=5 --set obs_scaling=bounds --set correction_penalty=1" ;;
    esac
}
bad=0
# once packaged, the exported ONNX is played in upstream or-gym 0.5.0 (issue 42's check) by the
# main venv's python (make install puts or-gym there; the pinned venvs do not have it)
after_packaging() {  # NAME PYTHON
    local d=${1%%-*} py=${CHECK_PY:-.venv/bin/python}
    case $d in newsvendor | inventory) ;; *) return 0 ;; esac
    "$py" benchmarks/orgym_onnx_check.py "$RESULTS/$1/policy.onnx" --domain "$d" --episodes 100 \
        --eval "$RESULTS/$1/eval.json" --json > "$RESULTS/$1/orgym-check.json" 2>> "$RUNS/$1.log" \
        || { echo "$(date -u +%FT%TZ) $1: upstream or-gym check failed (see $RUNS/$1.log)"; rm -f "$RESULTS/$1/orgym-check.json"; }
}
run() { packaged "$RUNS" "$RESULTS" "$1" -- "${@:2}"; }  # NAME ARGS...
run_pinned21() { local AAC=${AAC_SESSION21:-runs/anchor-code-ee87aae/.venv/bin/aac}; pin "$AAC" || exit 2; run "$@"; }
# inventory's end-of-horizon rule (base-stock-horizon, with the periods left observed) came later
# in session 21, on 77ec716: tuned, +39.8 ± 0.7 over base-stock alone; the short anchored run +41.0
horizon="--anchor base-stock-horizon --anchor-params benchmarks/results/anchor/inventory-base-stock-horizon.json --env-kwargs observe_periods_left=true --set anchor_scale=5 --set obs_scaling=bounds --set correction_penalty=1"
run_horizon() { local AAC=${AAC_HORIZON:-runs/anchor-code-77ec716/.venv/bin/aac}; pin "$AAC" || exit 2; run "$@"; }

for seed in 0 1 2; do  # seed by seed, so each domain banks a seed early
    run_pinned21 "newsvendor-fractile-100k-s$seed" --domain newsvendor --steps $STEPS --seed $seed $P $(penalized newsvendor)
    run_horizon "inventory-horizon-100k-s$seed" --domain inventory --steps $STEPS --seed $seed $P $horizon
done
# the paper's AAC (--anchor none) beside them, three seeds per domain, as the issue asks first
for seed in 0 1 2; do
    for d in newsvendor inventory; do
        run "$d-none-100k-s$seed" --domain "$d" --steps $STEPS --seed $seed $P
    done
done
# which part carries the chosen configurations' gain (seed 0): the residual action alone (the same
# anchor and penalty, raw observations; on the same pinned code), the scaling alone (no anchor)
run_pinned21 "newsvendor-residual-only-100k-s0" --domain newsvendor --steps $STEPS --seed 0 $P $(penalized newsvendor | sed 's/--set obs_scaling=[a-z]*//')
run_horizon "inventory-residual-only-100k-s0" --domain inventory --steps $STEPS --seed 0 $P $(echo "$horizon" | sed 's/--set obs_scaling=[a-z]*//')
run "newsvendor-scaling-only-100k-s0" --domain newsvendor --steps $STEPS --seed 0 $P --set obs_scaling=measured
run "inventory-scaling-only-100k-s0" --domain inventory --steps $STEPS --seed 0 $P --set obs_scaling=bounds
# a domain none of us tuned: the lot-sizing template's (s,S) rule (its plugin into the pinned venv
# first; the anchored run tunes (s,S) by CMA-ES when it starts)
"$(dirname "$AAC")/python" -c "import aac_lotsizing" 2>/dev/null || "$(dirname "$AAC")/python" -m pip install -q ./examples/lot-sizing-plugin
run "lot-sizing-anchored-100k-s0" --domain lot-sizing --steps $STEPS --seed 0 $P --anchor "(s,S)" --set obs_scaling=measured
run "lot-sizing-none-100k-s0" --domain lot-sizing --steps $STEPS --seed 0 $P
# the 500k rows, after the 100k comparisons as the issue orders them (a 500k row is 10-21 h on one
# machine, and a new machine loses it): the chosen configuration at 500k on one seed of each
# domain. A finished 100k run is copied and trained on to 500k by `aac train --resume DIR --steps
# 500000`, which goes on exactly as a run started for 500k would have (the selection its last
# epoch skipped is made first; session 22's benchmarks/extension_check.sh found both pinned codes'
# runs continued bit for bit by 5923696).
# The row goes on from whichever seed's finished 100k run is on this machine (the lowest), not
# from seed 0 always: machines are replaced between sessions, so the seed-0 runs are usually gone,
# and training one again costs 100k steps (2.6-5.3 h) that a seed already here does not. Once a
# 500k row is begun or packaged, its seed stays. Where no finished 100k run is here (a new
# machine), REMAKE trains seed 0 again first (same code, seed and flags) and says whether it is the
# package's run, epoch by epoch. anchor_table.py's seed_500k chooses the same seed.
seed_500k() {  # DOMAIN CONFIG: the 500k row's seed, or nothing where seed 0 must be trained again
    local s
    for s in 0 1 2; do
        if [ -f "$RESULTS/$1-$2-500k-s$s/eval.json" ] || [ -d "$RUNS/$1-$2-500k-s$s" ]; then echo $s; return; fi
    done
    for s in 0 1 2; do
        if grep -qs '"status": "finished"' "$RUNS/$1-$2-100k-s$s/run.json"; then echo $s; return; fi
    done
}
extend_pinned() { extended "$RUNS" "$RESULTS" "$1" "$2" "$3" "${AAC_EXTEND:-runs/anchor-code-5923696/.venv/bin/aac}"; }
s=$(seed_500k newsvendor fractile)
[ -n "$s" ] || { s=0; REMAKE=1 run_pinned21 newsvendor-fractile-100k-s0 --domain newsvendor --steps $STEPS --seed 0 $P $(penalized newsvendor); }
extend_pinned "newsvendor-fractile-500k-s$s" "newsvendor-fractile-100k-s$s" 500000
s=$(seed_500k inventory horizon)
[ -n "$s" ] || { s=0; REMAKE=1 run_horizon inventory-horizon-100k-s0 --domain inventory --steps $STEPS --seed 0 $P $horizon; }
extend_pinned "inventory-horizon-500k-s$s" "inventory-horizon-100k-s$s" 500000
# the earlier configurations, for the record: inventory's plain base-stock anchor with the penalty
# (or-gym's observation exactly), and anchored2 (no penalty) on both domains
run_pinned21 "inventory-penalized-100k-s0" --domain inventory --steps $STEPS --seed 0 $P $(penalized inventory)
run "newsvendor-anchored2-100k-s0" --domain newsvendor --steps $STEPS --seed 0 $P $(anchored newsvendor)
run "inventory-anchored2-100k-s0" --domain inventory --steps $STEPS --seed 0 $P $(anchored inventory)
exit $bad
