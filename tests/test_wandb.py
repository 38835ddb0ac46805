"""What W&B receives, read back from the offline ``.wandb`` files (no fake logger, no network): a smoke
run's axes, summary, config, identity, media, table and model artifact; ``evaluate log=true``
re-attaching to the training run; a 2 × 2 reward-weight sweep end to end."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ebcadrl.training.wandb_run import hydra_metadata, run_identity, step_key, summary_op
from ebcadrl.wandb_offline import OfflineRun, offline_runs
from test_sweeps import multirun
from test_train import FAST, REPO, cli, finish

STEP_DROPPED = "less than the current step"  # W&B's warning when a row is logged behind its global step


def val_rows(run_dir: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((run_dir / "metrics" / "val.csv").open()))


def test_run_identity_from_presets_and_sweep():
    choices = {"model": "cadrl", "recipe": "fast", "hydra/launcher": "basic", "hydra/output": "default"}
    hydra = hydra_metadata(["+experiment=[cadrl,smoke]", "+recipe=fast", "seed=1"], choices)
    assert hydra["choices"] == {"experiment": ["cadrl", "smoke"], "hydra/launcher": "basic", "model": "cadrl",
                                "recipe": "fast"}
    identity = run_identity("cadrl", job_type="train", hydra=hydra, sweep="2026-01-01_00-00-00")
    assert identity.group == "cadrl-2026-01-01_00-00-00" and identity.job_type == "train"
    assert identity.tags == ["cadrl", "smoke", "recipe:fast", "sweep"]
    assert identity.notes == "+experiment=[cadrl,smoke] +recipe=fast seed=1"
    assert run_identity("cadrl", job_type="evaluate").group == "cadrl"
    assert run_identity("cadrl", job_type="train", group="mine").group == "mine"  # logger.group wins
    assert (step_key("val/WS"), summary_op("val/WS"), summary_op("val/CR"), summary_op("test/SR_lo")) == (
        "val/step", "max", "min", "none")


def check_logged_phases(run: OfflineRun) -> None:
    """Every logged key is declared against its phase's step; no row without its step."""
    for key in run.history_keys() - {k for k in run.history_keys() if k.endswith("/step")}:
        assert run.metrics.get(key, {}).get("step_metric") == step_key(key), key
        assert all(step_key(key) in row for row in run.rows_with(key)), key


def test_smoke_run_logs_axes_summary_config_media_table_and_model(tmp_path):
    out = finish(cli("+experiment=smoke", "logger=wandb", "logger.mode=offline", *FAST,
                     f"hydra.run.dir={tmp_path}"), timeout=300)
    assert STEP_DROPPED not in out
    (run,) = offline_runs(tmp_path)
    check_logged_phases(run)
    assert {k.split("/")[0] for k in run.history_keys()} == {"il", "val", "train", "perf", "test"}

    # identity and config: the resolved config, the overrides and the chosen presets
    assert (run.job_type, run.group, run.name) == ("train", "eb_cadrl", f"eb_cadrl-{tmp_path.name}")
    assert run.tags == ["eb_cadrl", "smoke"] and run.notes.startswith("+experiment=smoke logger=wandb")
    assert run.config_value("hydra.choices.experiment") == "smoke"
    assert "algo.episodes=12" in run.config_value("hydra.overrides")
    assert run.config_value("algo.episodes") == 12 and run.config_value("reward.collision.child") == -2.0

    # imitation against its epochs, RL phases against RL episodes
    assert [row["il/step"] for row in run.rows_with("il/loss")] == [1, 2]  # smoke: 2 imitation epochs
    val = val_rows(tmp_path)
    assert [row["val/step"] for row in run.rows_with("val/WS")] == [int(r["episode"]) for r in val]
    # one video per validation, the first at episode 0 (the imitation start), none dropped
    videos = run.rows_with("val/video")
    assert [row["val/step"] for row in videos] == [int(r["episode"]) for r in val]
    assert all(row["val/video"]["_type"] == "video-file" for row in videos)

    # summary: best validation values, the model selection's pick, no interval bounds
    ws = [float(r["WS"]) for r in val]
    best = max(range(len(ws)), key=lambda i: (ws[i], -i))  # the first of equal maxima, as the trainer keeps
    assert run.summary["val/WS"] == {"max": pytest.approx(max(ws))}
    assert run.summary["val/CR"] == {"min": pytest.approx(min(float(r["CR"]) for r in val))}
    assert run.summary["val/SR"] == {"max": pytest.approx(max(float(r["SR"]) for r in val))}
    assert run.summary["val/best_WS"] == pytest.approx(max(ws))
    assert run.summary["val/best_episode"] == int(val[best]["episode"])
    assert not [k for k in run.summary if k.endswith(("_lo", "_hi"))]
    assert "val/WS_lo" in run.history_keys() and "test/SR_hi" in run.history_keys()

    # the test episodes as a table, the best checkpoint as a model artifact
    assert run.summary["test/episode_table"]["_type"] == "table-file"
    assert run.summary["test/episode_table"]["nrows"] == 4
    (model,) = [a for a in run.artifacts if a["type"] == "model"]
    assert model["name"] == f"model-{run.run_id}" and "best" in model["aliases"]
    assert model["files"] == ["best.pt"] and model["metadata"]["episode"] == int(val[best]["episode"])

    # evaluate log=true: logged into the same W&B run, as its evaluation (issue 21, item 9)
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "ebcadrl.evaluate", f"run={tmp_path}", "episodes=3",
                           "progress=false", "log=true"], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    runs = offline_runs(tmp_path)
    assert len(runs) == 2 and {r.run_id for r in runs} == {run.run_id}  # re-attached, no new run
    evaluation = next(r for r in runs if r.path != run.path)
    assert evaluation.group == "eb_cadrl" and evaluation.name == run.name
    assert [row["test/step"] for row in evaluation.rows_with("test/SR")] == [int(val[best]["episode"])]
    assert evaluation.summary["test/episodes"] == 3 and evaluation.summary["test/episode_table"]["nrows"] == 3


def test_reward_weight_sweep_offline_end_to_end(tmp_path):
    """A 2 × 2 multirun over two collision weights: four runs in one group, distinct names, the swept
    values in each config, the best validation WS in each summary, the test table, the first video."""
    sweep = tmp_path / "sweep"
    out = multirun(sweep, sweep=("reward.collision.child=-1,-4", "reward.collision.bicycle=-1,-2"))
    assert STEP_DROPPED not in out
    runs = offline_runs(sweep)
    assert len(runs) == 4
    assert {r.group for r in runs} == {f"eb_cadrl-{sweep.name}"}
    assert len({r.name for r in runs}) == 4 and len({r.run_id for r in runs}) == 4
    swept = {(r.config_value("reward.collision.child"), r.config_value("reward.collision.bicycle"))
             for r in runs}
    assert swept == {(-1.0, -1.0), (-1.0, -2.0), (-4.0, -1.0), (-4.0, -2.0)}
    for run in runs:
        run_dir = run.path.parents[2]
        overrides = run.config_value("hydra.overrides")
        assert f"reward.collision.child={run.config_value('reward.collision.child'):g}" in overrides
        assert "sweep" in run.tags and run.job_type == "train"
        ws = [float(r["WS"]) for r in val_rows(run_dir)]
        assert run.summary["val/best_WS"] == pytest.approx(max(ws))
        assert run.summary["test/episode_table"]["nrows"] == 2
        assert run.rows_with("val/video")[0]["val/step"] == 0
        check_logged_phases(run)
