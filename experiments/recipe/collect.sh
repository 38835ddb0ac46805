#!/usr/bin/env bash
# Copy a run dir's record into experiments/recipe/runs/<name>: config, overrides, metrics, test results,
# the weights of best.pt (and, with --portable, checkpoints/portable.pt to continue it elsewhere).
# usage: experiments/recipe/collect.sh <run dir> <name> [--portable]
set -euo pipefail
src=$1; name=$2; dst="$(dirname "$0")/runs/$name"
mkdir -p "$dst/checkpoints"
cp "$src/config.yaml" "$dst/"
[ -d "$src/.hydra" ] && mkdir -p "$dst/.hydra" && cp "$src/.hydra/overrides.yaml" "$src/.hydra/config.yaml" "$dst/.hydra/"
[ -d "$src/metrics" ] && cp -r "$src/metrics" "$dst/"
[ -d "$src/eval" ] && cp -r "$src/eval" "$dst/"
for f in best.pt imitation.pt; do [ -f "$src/checkpoints/$f" ] && cp "$src/checkpoints/$f" "$dst/checkpoints/"; done
if [ "${3:-}" = "--portable" ]; then cp "$src/checkpoints/portable.pt" "$dst/checkpoints/"; fi
du -sh "$dst"
