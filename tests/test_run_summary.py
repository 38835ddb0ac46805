"""The header a training run starts with and the footer it ends with (``training/run_summary.py``)."""

from __future__ import annotations

from ebcadrl.config import Config
from ebcadrl.training.run_summary import run_footer, run_header


def test_the_header_names_the_run_its_presets_scene_phases_and_hardware(tmp_path):
    cfg = Config()
    cfg.policy.precision, cfg.algo.precision = "bfloat16", "float32"
    cfg.entities.child.count = [3, 8]
    lines = run_header(cfg, tmp_path, device="cpu",
                       choices={"experiment": "eb_cadrl", "recipe": "fast", "model": "sarl"})
    assert lines[0] == f"run dir: {tmp_path}"
    assert lines[1] == "method: eb_cadrl (presets: experiment=eb_cadrl, recipe=fast), seed 0"
    assert lines[2].startswith("scene: square_crossing 11 m, 8 adult, 8 bicycle, 3–8 child, 3 obstacle;")
    assert ("phases: imitation 3000 demonstrations × 50 epochs; RL 50000 episodes × 100 updates of 100 on "
            "64 envs") in lines[3]
    assert lines[4] == "device: cpu, 1 thread; precision: acting bfloat16, updates float32"


def test_the_footer_says_where_the_results_are_and_how_to_upload_them(tmp_path):
    assert run_footer(tmp_path) == [f"results in {tmp_path}:"]
    for folder in ("metrics", "eval/test", "checkpoints", "wandb/offline-run-20261217_100009-abc"):
        (tmp_path / folder).mkdir(parents=True)
    lines = run_footer(tmp_path)
    assert lines[1:4] == ["  metrics/ (train.csv, val.csv)", "  eval/test/ (metrics.json, episodes.csv)",
                          "  checkpoints/ (best.pt, last.pt, imitation.pt)"]
    offline = tmp_path / "wandb" / "offline-run-20261217_100009-abc"
    assert lines[4] == f"  W&B offline run: {offline}; upload with: wandb sync {offline}"
