#!/usr/bin/env bash
# Table 1 at full scale (experiments/table1/README.md): the six methods with the fast recipe on the
# paper's scene, each tested on the 1000 test scenes with its best checkpoint by validation WS.
# Two jobs at a time, one core each; ~30 min per job on one core of a 2-core Intel Xeon with AMX.
# Rerunning continues unfinished jobs from their checkpoints (resume=true).
# WORLD=release runs the same sweep in the authors' release world (env=release entities=release: walls,
# no obstacle discs) under multirun/table1_release; WORLD=paper (the default) is the paper's disc scene.
set -euo pipefail
case ${WORLD:=paper} in
  paper) world=(); default_sweep=multirun/table1 ;;
  release) world=(env=release entities=release); default_sweep=multirun/table1_release ;;
  *) echo "run.sh: WORLD=$WORLD: expected paper or release" >&2; exit 2 ;;
esac
SWEEP=${SWEEP:-$default_sweep}
common=(+recipe=fast "${world[@]}" logger=csv trainer.progress=false resume=true hydra/launcher=local_parallel)
# Every method's first seed, two jobs at a time.
python -m ebcadrl.train -m seed=0 +experiment=eb_cadrl,sarl_gp,eb_cadrl_no_type,cadrl,lstm_rl,sarl \
    "${common[@]}" hydra.sweep.dir="$SWEEP/seed0" "$@"
# The second and third seeds of the three entity-aware comparisons: one multirun per seed, side by
# side, one job at a time each (so that a seed's jobs keep one core between them).
pids=()
for seed in 1 2; do
  python -m ebcadrl.train -m seed=$seed +experiment=eb_cadrl,sarl_gp,eb_cadrl_no_type \
      "${common[@]}" hydra.launcher.n_jobs=1 hydra.sweep.dir="$SWEEP/seed$seed" "$@" &
  pids+=($!)
done
status=0
for pid in "${pids[@]}"; do wait "$pid" || status=$?; done
exit $status
