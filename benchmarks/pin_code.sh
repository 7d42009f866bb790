#!/usr/bin/env bash
# pin_code.sh DIR: make DIR, named runs/<anything>-<commit>, a git worktree of this repository at
# <commit> with its own venv holding the pinned aactool and the plugins the paper runs use, unless
# DIR/.venv/bin/aac is there already. The long-run scripts call it when their pinned code is
# missing (a new machine keeps main's commits but not runs/), so that one command restarts them.
# PIN_INSTALL replaces the venv step (the tests: no torch install).
set -eu
cd "$(dirname "$0")/.."
dir=${1%/}
commit=${dir##*-}
[ -x "$dir/.venv/bin/aac" ] && exit 0
git cat-file -e "$commit^{commit}" 2>/dev/null || { echo "pin_code.sh: $dir names commit $commit, which this repository does not have"; exit 2; }
git worktree prune
[ -e "$dir/.git" ] || { rm -rf "$dir"; git worktree add --detach "$dir" "$commit" >/dev/null; }
echo "$(date -u +%FT%TZ) pinned code: $dir at $(git -C "$dir" rev-parse --short HEAD); making its venv"
cd "$dir"
if [ -n "${PIN_INSTALL:-}" ]; then
    eval "$PIN_INSTALL"
else
    python -m venv .venv
    .venv/bin/pip install -q torch==2.13.0
    .venv/bin/pip install -q -e . -e domains/aac-orgym -e domains/aac-industrial-benchmark matplotlib onnx onnxscript onnxruntime
fi
[ -x .venv/bin/aac ] || { echo "pin_code.sh: no .venv/bin/aac in $dir after the install"; exit 2; }
