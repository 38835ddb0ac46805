#!/usr/bin/env bash
# Copy a run dir's record into a committed folder: config, overrides, metrics, test results, the
# weights of best.pt and imitation.pt (and, with --portable, checkpoints/portable.pt to continue it on
# another machine with resume=true). The 100 MB last.pt (exact replay buffer) is not copied.
# usage: experiments/collect_run.sh <run dir> <dest dir> [--portable]
# e.g.   experiments/collect_run.sh outputs/eb_cadrl/<run> experiments/recipe/runs/fast_a --portable
set -euo pipefail
src=$1; dst=$2
mkdir -p "$dst/checkpoints"
cp "$src/config.yaml" "$dst/"
[ -f "$src/info.json" ] && cp "$src/info.json" "$dst/"
[ -d "$src/.hydra" ] && mkdir -p "$dst/.hydra" && cp "$src/.hydra/overrides.yaml" "$src/.hydra/config.yaml" "$dst/.hydra/"
[ -d "$src/metrics" ] && cp -r "$src/metrics" "$dst/"
[ -d "$src/eval" ] && cp -r "$src/eval" "$dst/"
for f in best.pt imitation.pt; do [ -f "$src/checkpoints/$f" ] && cp "$src/checkpoints/$f" "$dst/checkpoints/"; done
if [ "${3:-}" = "--portable" ]; then cp "$src/checkpoints/portable.pt" "$dst/checkpoints/"; fi
du -sh "$dst"
