#!/usr/bin/env bash
# Copy every job of the Table 1 sweep into experiments/table1/runs/ (same folder names): config,
# overrides, metrics, test episodes and the weights of best.pt / imitation.pt; a job that has not
# finished its test also keeps checkpoints/portable.pt, so that it continues on another machine:
#   cp -rn experiments/table1/runs/. multirun/table1/ && bash experiments/table1/run.sh
# usage: [WORLD=release] experiments/table1/collect.sh [sweep dir] [--finished]
#   WORLD=release: the release-world sweep (run.sh's), default multirun/table1_release, into runs_release/;
#   the default WORLD=paper: multirun/table1 into runs/
#   --finished: only the jobs that have finished their test (no portable checkpoints)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
case ${WORLD:=paper} in
  paper) default_sweep=multirun/table1; runs=runs ;;
  release) default_sweep=multirun/table1_release; runs=runs_release ;;
  *) echo "collect.sh: WORLD=$WORLD: expected paper or release" >&2; exit 2 ;;
esac
sweep=${1:-$default_sweep}
only_finished=${2:-}
for job in "$sweep"/*/*/; do
  job=${job%/}
  [ -f "$job/config.yaml" ] || continue
  [ "$only_finished" = "--finished" ] && [ ! -f "$job/eval/test/metrics.json" ] && continue
  dst="$here/$runs/$(basename "$(dirname "$job")")/$(basename "$job")"
  rm -rf "$dst"
  if [ -f "$job/eval/test/metrics.json" ]; then
    if [ ! -f "$job/eval/test/info.json" ]; then  # jobs trained before the trainer wrote it (66c01d3)
      python - "$job" <<'PY'
import json, sys, torch
from omegaconf import OmegaConf
job = sys.argv[1]
cfg = OmegaConf.load(f"{job}/config.yaml")
best = torch.load(f"{job}/checkpoints/best.pt", weights_only=True)
info = {"checkpoint": "best", "training_episode": best["episode"], "training_episodes": cfg.algo.episodes,
        "episodes": cfg.trainer.test_episodes}
open(f"{job}/eval/test/info.json", "w").write(json.dumps(info, indent=2) + "\n")
PY
    fi
    "$here/../collect_run.sh" "$job" "$dst"
  else
    "$here/../collect_run.sh" "$job" "$dst" --portable
  fi
done
