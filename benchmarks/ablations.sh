#!/usr/bin/env bash
# Issue 24's "if AAC falls short" ablations: short AAC runs against each of the published code's
# choices (jakegrigsby/deep_control), one setting changed at a time, then all of them at once.
#   nohup setsid nice -n 19 bash benchmarks/ablations.sh >> runs/ablations/log.txt 2>&1 &
#   python benchmarks/ablation_table.py            # the table: runs/ablations/, else the packaged results
# benchmarks/paper_runs.sh runs it in its queue, after the AAC IB runs and before the 500k-step
# AAC inventory run: each ablation fits into a session (a new machine loses the run in progress),
# the ~12 h inventory run does not.
# Inventory: 5 epochs of the paper preset (M 20 x 500 steps = 50,000 steps, ~1 h each on 2 cores).
# Industrial Benchmark (setpoint 70) reward_scale and self-regularizer: its epochs are 1,000 steps, so 5 epochs would
# be the paper run's whole 100k budget; ABLATION_IB_EPOCHS (default 2) sets how many.
# One long job at a time on 2 cores; like paper_runs.sh it skips finished runs and resumes the
# others, from the paper runs' pinned code (4d6ce91 has the published choices as settings, 75429d9,
# and flushes denormals, c711aeb), made again by pin_code.sh on a new machine. A finished run is
# packaged at once into benchmarks/results/ablations/NAME/ (config.yaml, metrics.jsonl, eval.json:
# best member and ensemble on 100 fresh episodes; `ablation_table.py --package`), for the session
# to commit; a run packaged there is not trained again, even where runs/ablations is gone.
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/paper-code-4d6ce91/.venv/bin/aac}
R=${ABLATION_RUNS:-runs/ablations} OUT=${ABLATION_RESULTS:-benchmarks/results/ablations}  # other roots: the tests
. benchmarks/resumable.sh
hold "$R"
P="--seed 0 --precision auto --threads ${ABLATION_THREADS:-2}"  # paper_runs.sh: its lanes' thread count
INV="--domain inventory --steps $((5 * 20 * 500)) $P"
IB="--domain industrial-benchmark --env-kwargs setpoint=70 --steps $((${ABLATION_IB_EPOCHS:-2} * 20 * 1000)) $P"
# Integer perturbations: ours draw from the open interval (-delta, delta) (Appendix C's footnote),
# so a +-1, c +-4, k +-1; the published code's randint(-delta, delta) includes the ends: +-2, +-5,
# +-2, which our rule gives for deltas 3, 6, 3.
DELTAS="--set search_space.a.delta=3 --set search_space.c.delta=6 --set search_space.k.delta=3"
# The published self-regularizer anchors Q(s', a') to the same critics on the same batch, so its
# term is identically zero (shared/DESIGN.md): sr_anchor=none; ours anchors to the step's start.
PUBLISHED="--set log_std_bound=tanh --set weight_init=orthogonal --set alpha_grad=alpha --set sr_anchor=none $DELTAS"
bad=0

ablate() {  # NAME ARGS...: train (or resume) the run, then package it; one packaged already is left alone
    local name=$1 py
    if [ -f "$OUT/$name/eval.json" ]; then echo "$name: packaged already in $OUT/$name/"; return 0; fi
    one "$R" "$@"  # a failed training ends the script (exit 1)
    py=$(dirname "$(cat "$R/.code-$name" 2>/dev/null || echo "$AAC")")/python
    echo "$(date -u +%FT%TZ) $name: packaging (ablation_table.py --package, output in $R/$name.log)"
    if "$py" benchmarks/ablation_table.py --runs "$R" --package "$name" --out "$OUT" --episodes 100 >> "$R/$name.log" 2>&1; then
        echo "$(date -u +%FT%TZ) $name: packaged in $OUT/$name/ (commit it)"
    else
        echo "$(date -u +%FT%TZ) $name: packaging failed (see $R/$name.log)"; bad=1
    fi
}

# IB first: AAC IB 70 at 100k steps scored below our SAC (session 13), which is what they explain;
# the SAC run (~40 min) before the third IB one, so that it is banked within session 14
ablate ib70-reward-scale-0.01 $IB                              # the domain preset
ablate ib70-reward-scale-1 $IB --set reward_scale=1            # the published code's raw rewards
# AAC trained in bf16 and our SAC baselines in fp32 (auto on session 10's CPU, which had no bf16
# units): the same SAC at the same 100k steps in bf16 tells the precision from the algorithm
ablate ib70-sac-bf16 --domain industrial-benchmark --env-kwargs setpoint=70 --algo sac --steps 100000 \
    --seed 0 --precision bf16 --threads "${ABLATION_THREADS:-2}"
ablate ib70-sr-anchor-none $IB --set sr_anchor=none            # the published (inert) self-regularizer
ablate inventory-paper $INV                                    # ours: the paper's text
ablate inventory-log-std-tanh $INV --set log_std_bound=tanh    # tanh-mapped log-std, not clamped
ablate inventory-init-orthogonal $INV --set weight_init=orthogonal
ablate inventory-alpha-grad-alpha $INV --set alpha_grad=alpha  # -alpha (log pi + H), not -log alpha (...)
ablate inventory-int-steps-2-5 $INV $DELTAS                    # integer perturbations +-2/+-5, not +-1/+-4
ablate inventory-sr-anchor-none $INV --set sr_anchor=none
ablate inventory-published $INV $PUBLISHED
# The yardstick: the reference again from another training seed. The fresh episodes are shared, so
# the eval noise of a paired difference is ~0.1 on inventory (ablation_table.py); what a one-seed
# ablation cannot tell from its setting is how much another seed of the same settings moves.
ablate inventory-paper-seed-1 ${INV/--seed 0/--seed 1}
# Session 17: the 500k-step inventory run held gamma and h at the paper range's edge (gamma 0.632 and
# h 1.75 for most members: benchmarks/search_edges.py). Widened, the population may go further:
# gamma down to 0.22 and target entropy down to -2.5|A|. Added after that run finished; trained in
# session 17 (04:24-04:38 UTC) with ib70-aac-300k stopped for it (a checkpoint) and resumed after.
ablate inventory-wide-g-h $INV --set search_space.g.max=-0.25 --set search_space.h.max=2.5
exit $bad
