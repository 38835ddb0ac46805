#!/usr/bin/env bash
# GPU check (sweeps issue): on one CUDA GPU, in well under 8 minutes:
#   1. the suite's CUDA-marked tests (CPU/CUDA parity of ORCA, env, lookahead, …),
#   2. the benchmark on CUDA at B up to 4096,
#   3. 2,000 RL episodes of eb_cadrl at full scene size (27 entities, paper network, 100 updates of
#      batch 100 per episode), printing env steps/s and updates/s.
# Writes every figure to one JSON file (default experiments/results/gpu_check.json).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-experiments/results/gpu_check.json}
PY=${PY:-.venv/bin/python}
WORK=$(mktemp -d)
export WANDB_MODE=disabled

nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$WORK/gpu.txt"
set +e
$PY -m pytest -q -m cuda tests 2>&1 | tee "$WORK/pytest.txt"
TESTS_RC=${PIPESTATUS[0]}
set -e
$PY -m ebcadrl.bench all --device cuda --batches 1,16,256,1024,4096 --json "$WORK/bench.json"
timeout 330 $PY -m ebcadrl.train +experiment=eb_cadrl trainer.device=cuda logger=none trainer.progress=false \
  env.num_envs=256 algo.il_episodes=256 algo.il_epochs=1 algo.episodes=2000 \
  trainer.val_every_episodes=1000000 trainer.test_episodes=100 trainer.eval_num_envs=100 \
  trainer.log_every_episodes=100 hydra.run.dir="$WORK/train" || echo "training stopped by the time limit"

$PY - "$WORK" "$OUT" "$TESTS_RC" <<'PY'
import csv, json, sys
from pathlib import Path
work, out, rc = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
result = {"gpu": (work / "gpu.txt").read_text().strip(), "cuda_tests_rc": rc,
          "cuda_tests": (work / "pytest.txt").read_text().strip().splitlines()[-1],
          "bench": json.loads((work / "bench.json").read_text())}
train_csv = work / "train" / "metrics" / "train.csv"
if train_csv.is_file():
    rows = list(csv.DictReader(train_csv.open()))
    result["train"] = {"episodes": int(rows[-1]["episode"]),
                       "env_steps_per_s": float(rows[-1]["perf/env_steps_per_s"]),
                       "updates_per_s": float(rows[-1]["perf/updates_per_s"])}
    print(f"RL: {result['train']['episodes']} episodes, {result['train']['env_steps_per_s']:.1f} env steps/s, "
          f"{result['train']['updates_per_s']:.1f} updates/s")
out.parent.mkdir(parents=True, exist_ok=True)
out.write_text(json.dumps(result, indent=2))
print(f"wrote {out}")
PY
