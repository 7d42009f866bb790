#!/usr/bin/env bash
# Issue 24's "if AAC falls short" ablations: short AAC runs against each of the published code's
# choices (jakegrigsby/deep_control), one setting changed at a time, then all of them at once.
#   nohup setsid nice -n 19 bash benchmarks/ablations.sh >> runs/ablations/log.txt 2>&1 &
#   python benchmarks/ablation_table.py            # the table, from runs/ablations/*/metrics.jsonl
# Inventory: 5 epochs of the paper preset (M 20 x 500 steps = 50,000 steps, ~1 h each on 2 cores).
# Industrial Benchmark (setpoint 70) reward_scale: its epochs are 1,000 steps, so 5 epochs would
# be the paper run's whole 100k budget; ABLATION_IB_EPOCHS (default 2) sets how many.
# Run it when no paper run is training (one long job at a time on 2 cores); like paper_runs.sh
# it skips finished runs and resumes the others, from pinned code: a worktree at c711aeb or later
# (75429d9 made the published choices settings, c711aeb flushes denormals as the paper runs do),
# with its venv:
#   git worktree add runs/ablation-code <commit> && (cd runs/ablation-code && python -m venv .venv &&
#     . .venv/bin/activate && pip install torch==2.13.0 && pip install -e . -e domains/aac-orgym \
#     -e domains/aac-industrial-benchmark)
set -u
cd "$(dirname "$0")/.."
AAC=${AAC:-runs/ablation-code/.venv/bin/aac}
. benchmarks/resumable.sh
hold runs/ablations
P="--seed 0 --precision bf16"
R=runs/ablations
INV="--domain inventory --steps $((5 * 20 * 500)) $P"
IB="--domain industrial-benchmark --env-kwargs setpoint=70 --steps $((${ABLATION_IB_EPOCHS:-2} * 20 * 1000)) $P"
# Integer perturbations: ours draw from the open interval (-delta, delta) (Appendix C's footnote),
# so a +-1, c +-4, k +-1; the published code's randint(-delta, delta) includes the ends: +-2, +-5,
# +-2, which our rule gives for deltas 3, 6, 3.
DELTAS="--set search_space.a.delta=3 --set search_space.c.delta=6 --set search_space.k.delta=3"
PUBLISHED="--set log_std_bound=tanh --set weight_init=orthogonal --set alpha_grad=alpha $DELTAS"

one $R inventory-paper $INV                                    # ours: the paper's text
one $R inventory-log-std-tanh $INV --set log_std_bound=tanh    # tanh-mapped log-std, not clamped
one $R inventory-init-orthogonal $INV --set weight_init=orthogonal
one $R inventory-alpha-grad-alpha $INV --set alpha_grad=alpha  # -alpha (log pi + H), not -log alpha (...)
one $R inventory-int-steps-2-5 $INV $DELTAS                    # integer perturbations +-2/+-5, not +-1/+-4
one $R inventory-published $INV $PUBLISHED
one $R ib70-reward-scale-0.01 $IB                              # the domain preset
one $R ib70-reward-scale-1 $IB --set reward_scale=1            # the published code's raw rewards
