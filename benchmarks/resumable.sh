# Sourced by the long-run scripts (paper_runs.sh, precision_runs.sh): `one ROOT NAME ARGS...`
# finishes the run ROOT/NAME: skipped when finished, resumed from its last checkpoint (exact),
# else started with ARGS and a checkpoint every 300 s. An error stops the script.
AAC=${AAC:-runs/paper-code/.venv/bin/aac}
[ -x "$AAC" ] || { echo "no pinned code: git worktree add runs/paper-code <commit> and make its venv"; exit 2; }

one() {
    local dir=$1/$2; local name=$2; shift 2
    mkdir -p "$(dirname "$dir")"
    if grep -qs '"status": "finished"' "$dir/run.json"; then echo "$name: finished"; return; fi
    echo "$(date -u +%FT%TZ) $name: $( [ -f "$dir/checkpoint.pt" ] && echo resume || echo start)"
    if [ -f "$dir/checkpoint.pt" ]; then
        "$AAC" train --resume "$dir" -q
    else
        rm -rf "$dir"
        "$AAC" train "$@" --set checkpoint_seconds=300 --run-dir "$dir" -q
    fi || { echo "$(date -u +%FT%TZ) $name: stopped (exit $?)"; exit 1; }
}
