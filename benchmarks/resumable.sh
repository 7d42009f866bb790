# Sourced by the long-run scripts (paper_runs.sh, precision_runs.sh): `one ROOT NAME ARGS...`
# finishes the run ROOT/NAME: skipped when finished, resumed from its last checkpoint (exact),
# else started with ARGS and a checkpoint every 300 s. An error stops the script.
# A run keeps the code it started with: ROOT/.code-NAME names that pinned `aac` (a worktree's
# venv), so a later pin for new runs never resumes an older run on other code.
AAC=${AAC:-runs/paper-code/.venv/bin/aac}
[ -x "$AAC" ] || { echo "no pinned code at $AAC: git worktree add <dir> <commit> and make its venv"; exit 2; }

one() {
    local dir=$1/$2 name=$2 record=$1/.code-$2; shift 2
    mkdir -p "$(dirname "$dir")"
    if grep -qs '"status": "finished"' "$dir/run.json"; then echo "$name: finished"; return; fi
    local aac=$AAC
    [ -f "$record" ] && aac=$(cat "$record")
    [ -x "$aac" ] || { echo "$name: its pinned code $aac is gone: recreate that worktree and venv"; exit 2; }
    echo "$(date -u +%FT%TZ) $name: $( [ -f "$dir/checkpoint.pt" ] && echo resume || echo start) with $aac"
    local rc=0
    if [ -f "$dir/checkpoint.pt" ]; then
        "$aac" train --resume "$dir" -q || rc=$?
    else
        rm -rf "$dir"
        echo "$aac" > "$record"
        "$aac" train "$@" --set checkpoint_seconds=300 --run-dir "$dir" -q || rc=$?
    fi
    [ "$rc" -eq 0 ] || { echo "$(date -u +%FT%TZ) $name: stopped (exit $rc)"; exit 1; }
}
