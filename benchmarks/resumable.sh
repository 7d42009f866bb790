# Sourced by the long-run scripts (paper_runs.sh, precision_runs.sh, ablations.sh):
# `hold ROOT` makes this invocation the only one working in ROOT (a second would resume or
# restart runs the first is training: it says so and exits 0);
# `one ROOT NAME ARGS...` finishes the run ROOT/NAME: skipped when finished, resumed from its
# last checkpoint (exact), else started with ARGS and a checkpoint every 300 s. An error stops
# the script (or the worker subshell that called it). The script's own output says when each run
# starts, resumes, finishes or stops; a training's epoch table goes to ROOT/NAME.log (two
# workers' tables, interleaved in one log, could not be told apart).
# A run keeps the code it started with: ROOT/.code-NAME names that pinned `aac` (a worktree's
# venv), so a later pin for new runs never resumes an older run on other code.
# A pinned `aac` at DIR/.venv/bin/aac that is missing (a new machine) is made by pin_code.sh,
# from the commit DIR's name ends in.
AAC=${AAC:-runs/paper-code/.venv/bin/aac}

# Where the kernel groups processes by session for scheduling (sched_autogroup_enabled = 1), `nice`
# ranks them only within their session: runs at nice 19 still took one of the 2 cores from a test
# suite started in another shell. A script that leads its own session (`nohup setsid nice -n 19
# bash ...`) gives its session's group its own niceness, so the runs yield to other sessions too.
# (Not done in a shared session, where it would slow the shell that started it.)
if [ "$(ps -o sid= -p $$ | tr -d ' ')" = "$$" ] && [ -w /proc/self/autogroup ]; then
    echo "$(nice)" > /proc/self/autogroup 2>/dev/null || echo "autogroup niceness not set: the runs take a full core from other sessions" >&2
fi

pin() {  # AAC: there, or made by pin_code.sh where its path names a pinned worktree's venv
    [ -x "$1" ] && return 0
    case $1 in
        */.venv/bin/aac) bash "$(dirname "${BASH_SOURCE[0]}")/pin_code.sh" "${1%/.venv/bin/aac}" ;;
        *) return 1 ;;
    esac
}
pin "$AAC" || { echo "no pinned code at $AAC: git worktree add <dir> <commit> and make its venv"; exit 2; }

hold() {
    mkdir -p "$1"
    exec 9>"$1/.lock"  # inherited by the trainings, so it is held while any of them lives
    flock -n 9 || { echo "$(date -u +%FT%TZ) $1 is in use by another invocation (its .lock is held): nothing to do"; exit 0; }
}

one() {
    local dir=$1/$2 name=$2 record=$1/.code-$2 log=$1/$2.log; shift 2
    mkdir -p "$(dirname "$dir")"
    if grep -qs '"status": "finished"' "$dir/run.json"; then echo "$name: finished"; return; fi
    local aac=$AAC
    [ -f "$record" ] && aac=$(cat "$record")
    pin "$aac" || { echo "$name: its pinned code $aac is gone: recreate that worktree and venv"; exit 2; }
    echo "$(date -u +%FT%TZ) $name: $( [ -f "$dir/checkpoint.pt" ] && echo resume || echo start) with $aac"
    local rc=0
    if [ -f "$dir/checkpoint.pt" ]; then
        "$aac" train --resume "$dir" -q >> "$log" 2>&1 || rc=$?
    else
        local pid
        pid=$(grep -so '"pid": [0-9]*' "$dir/run.json" | grep -o '[0-9]*$')
        if [ -n "$pid" ] && grep -qs '"status": "running"' "$dir/run.json" && kill -0 "$pid" 2>/dev/null; then
            echo "$(date -u +%FT%TZ) $name: its training (pid $pid) is still alive, in its warm-up: left alone"; exit 1
        fi
        rm -rf "$dir"
        echo "$aac" > "$record"
        "$aac" train "$@" --set checkpoint_seconds=300 --run-dir "$dir" -q >> "$log" 2>&1 || rc=$?
    fi
    [ "$rc" -eq 0 ] || { echo "$(date -u +%FT%TZ) $name: stopped (exit $rc; its output: $log)"; tail -n 3 "$log"; exit 1; }
    local status
    status=$(grep -so '"status": "[a-z]*"' "$dir/run.json" | head -n 1 | cut -d'"' -f4)
    echo "$(date -u +%FT%TZ) $name: ${status:-exited 0 without a run.json status}"
}

# `packaged ROOT RESULTS NAME [PACKAGE_ARGS...] -- TRAIN_ARGS...` finishes ROOT/NAME (`one`), then
# packages it by paper_results.py (PACKAGE_ARGS passed on) into RESULTS/NAME/ for the session to
# commit; a run packaged there already is left alone, unless REMAKE is set and the run itself is
# not here (a new machine): then it is trained again, not packaged again, and `same_training` says
# whether it is the package's run (a row that goes on from it needs the run). A failed packaging
# says so and sets bad=1 (the script goes on to its next run). Where the script defines
# `after_packaging NAME PYTHON`, it is called once a run is packaged (dmc_runs.sh: the video).
packaged() {
    local root=$1 results=$2 name=$3 py; shift 3
    local pkg=()
    while [ $# -gt 0 ] && [ "$1" != "--" ]; do pkg+=("$1"); shift; done
    shift  # the --
    if [ -f "$results/$name/eval.json" ]; then
        if [ -n "${REMAKE:-}" ] && ! grep -qs '"status": "finished"' "$root/$name/run.json"; then
            echo "$(date -u +%FT%TZ) $name: packaged, but its run is not here (a new machine): trained again for the runs that go on from it"
            one "$root" "$name" "$@"
            same_training "$root/$name" "$results/$name"
        else
            echo "$name: packaged already in $results/$name/"
        fi
        return 0
    fi
    one "$root" "$name" "$@"  # a failed training ends the script (exit 1)
    py=$(dirname "$(cat "$root/.code-$name" 2>/dev/null || echo "$AAC")")/python
    echo "$(date -u +%FT%TZ) $name: packaging (paper_results.py, output in $root/$name.log)"
    if "$py" benchmarks/paper_results.py "$name" --runs "$root" --out "$results" "${pkg[@]}" >> "$root/$name.log" 2>&1; then
        if declare -F after_packaging > /dev/null; then after_packaging "$name" "$py"; fi
        echo "$(date -u +%FT%TZ) $name: packaged in $results/$name/ (commit it)"
    else
        echo "$(date -u +%FT%TZ) $name: packaging failed (see $root/$name.log)"; bad=1
    fi
}

# `same_training RUN PACKAGE`: says whether a run trained again (REMAKE=1 packaged ..., where a new
# machine lost the run a later row goes on from) has its package's fitness at every epoch. Read by
# aactool's own read_metrics, in the main venv's python (CHECK_PY, as anchor_runs.sh's check).
same_training() {
    "${CHECK_PY:-.venv/bin/python}" - "$(basename "$1")" "$1" "$2" <<'PY'
import sys
from aactool.rundir import read_metrics
name, run, package = sys.argv[1:]
new, old = ([(r.get("epoch"), r.get("steps"), r.get("fitness")) for r in read_metrics(d)] for d in (run, package))
if not new or not old:
    print(f"{name}: cannot compare with its package (no metrics.jsonl in {run if not new else package})")
elif new == old:
    print(f"{name}: trained again, the same fitness at all {len(new)} epochs as its package")
else:
    at = next((n[0] for n, o in zip(new, old) if n != o), min(len(new), len(old)) + 1)
    print(f"{name}: trained again, NOT the package's run: fitness differs from epoch {at} on "
          "(what goes on from it extends the new run; its eval.json says so by its own numbers)")
PY
}

# `extended ROOT RESULTS NAME FROM STEPS AAC [PACKAGE_ARGS...]`: ROOT/NAME is the finished run
# ROOT/FROM copied and trained on to STEPS steps in all by AAC (`aac train --resume DIR --steps N`,
# which goes on exactly as a run started for STEPS would have), then finished and packaged as
# `packaged` does. FROM itself is left as it is; until FROM has finished, NAME waits (it says so).
# Once copied, NAME goes on without FROM (FROM may be gone, e.g. NAME alone brought to a new machine).
extended() {
    local root=$1 results=$2 name=$3 from=$4 steps=$5 aac=$6; shift 6
    if [ -f "$results/$name/eval.json" ]; then echo "$name: packaged already in $results/$name/"; return 0; fi
    if [ ! -d "$root/$name" ] && ! grep -qs '"status": "finished"' "$root/$from/run.json"; then
        echo "$name: waits for $from to finish"; return 0  # (a copy begun goes on without FROM)
    fi
    pin "$aac" || { echo "$name: no pinned code at $aac"; exit 2; }
    if [ ! -d "$root/$name" ]; then  # the copy is "stopped" until its own training finishes it
        rm -rf "$root/$name.tmp" && cp -a "$root/$from" "$root/$name.tmp"
        sed -i 's/"status": "finished"/"status": "stopped"/' "$root/$name.tmp/run.json"
        # not the copy's own: FROM's trackers' runs, and FROM's packaging outputs
        rm -rf "$root/$name.tmp"/{wandb_run_id,mlflow_run_id,tensorboard,sweep-k.json,sweep-k.png,report.html}
        local old_code done_steps
        old_code=$(cat "$root/.code-$from" 2>/dev/null || echo "$AAC"); old_code=${old_code%/.venv/bin/aac}
        done_steps=$(grep -s '^total_steps:' "$root/$from/config.yaml" | tr -dc 0-9)
        printf '%s\n' "${old_code##*-}: steps 0-$done_steps ($from)" \
            "$(basename "${aac%/.venv/bin/aac}" | sed 's/.*-//'): steps $done_steps-$steps (aac train --resume --steps $steps)" \
            > "$root/.history-$name"
        echo "$aac" > "$root/.code-$name" && mv "$root/$name.tmp" "$root/$name"
    fi
    if ! grep -qs "^total_steps: $steps\$" "$root/$name/config.yaml"; then
        echo "$(date -u +%FT%TZ) $name: $from trained on to $steps steps with $aac"
        local rc=0
        "$aac" train --resume "$root/$name" --steps "$steps" -q >> "$root/$name.log" 2>&1 || rc=$?
        if [ "$rc" -eq 2 ]; then  # refused (bad input): it would be every time, so the script goes on
            echo "$(date -u +%FT%TZ) $name: refused: $(tail -n 1 "$root/$name.log")"; bad=1; return 0
        fi
        [ "$rc" -eq 0 ] || { echo "$(date -u +%FT%TZ) $name: stopped (exit $rc; its output: $root/$name.log)"; tail -n 3 "$root/$name.log"; exit 1; }
    fi
    packaged "$root" "$results" "$name" "$@" --  # resumed to the end where it is not finished yet
}
