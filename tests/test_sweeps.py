"""Hydra multirun: one run dir and one W&B run per job, one W&B group per sweep, the sweep table."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ebcadrl.config import CONF_DIR, MAX_DIRNAME, short_dirname
from ebcadrl.report.cli import main as report_main
from ebcadrl.wandb_offline import read_wandb_records
from test_train import REPO

TINY = [
    "+experiment=smoke", "logger=wandb", "algo.il_episodes=4", "algo.il_epochs=1", "algo.episodes=4",
    "trainer.val_every_episodes=4", "trainer.val_episodes=2", "trainer.test_episodes=2",
    "trainer.eval_num_envs=2", "env.num_envs=2",
]


def multirun(sweep_dir: Path, *extra: str, sweep: tuple[str, ...]) -> str:
    """``python -m ebcadrl.train -m`` of the smoke run over ``sweep`` into ``sweep_dir``, offline W&B;
    returns its output."""
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "ebcadrl.train", "-m", *TINY, *sweep, f"hydra.sweep.dir={sweep_dir}", *extra],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
    return proc.stdout + proc.stderr


def wandb_run_groups(run_dir: Path) -> tuple[str, str]:
    """(run id, group) of the job's offline W&B run."""
    runs = list((run_dir / "wandb").glob("offline-run-*"))
    assert len(runs) == 1, runs
    for record in read_wandb_records(next(runs[0].glob("*.wandb"))):
        if record.WhichOneof("record_type") == "run":
            return record.run.run_id, record.run.run_group
    raise AssertionError(f"no run record in {runs[0]}")


def check_sweep_jobs(sweep: Path, jobs: int, swept: tuple[str, ...]) -> list[Path]:
    """Each of the ``jobs`` jobs finished in its own run dir, named after the ``swept`` keys (not how it
    was watched), into its own W&B run of the sweep's group; returns the run dirs."""
    runs = sorted(p.parent for p in sweep.glob("*/config.yaml"))
    assert len(runs) == jobs, runs
    assert len({p.name for p in runs}) == jobs
    assert all(all(f"{key}=" in p.name for key in swept) for p in runs)
    assert not any("logger" in p.name for p in runs)  # how a run is watched does not name it
    for run in runs:
        assert (run / "eval" / "test" / "metrics.json").is_file()
    ids_groups = [wandb_run_groups(run) for run in runs]
    assert len({run_id for run_id, _ in ids_groups}) == jobs  # each job finished its own run
    assert {group for _, group in ids_groups} == {f"eb_cadrl-{sweep.name}"}  # <method>-<sweep>
    return runs


def test_a_two_by_two_sweep_and_its_sweep_table(reward_sweep, tmp_path):
    """The basic launcher (the shared 2 × 2 reward sweep); ``ebcadrl.report`` tabulates it. joblib runs
    in ``test_resume_contract`` (a sweep past an invalid job)."""
    sweep, _ = reward_sweep
    check_sweep_jobs(sweep, 4, ("reward.collision.child", "reward.collision.bicycle"))
    out = tmp_path / "report"
    report_main([str(sweep), "--out", str(out)])
    tables = list(out.glob("sweep*.md"))
    assert tables, sorted(p.name for p in out.iterdir())
    text = tables[0].read_text()
    assert "reward.collision.child" in text and "-4" in text


def test_submitit_local_runs_each_job_in_its_own_dir_and_wandb_run(tmp_path):
    sweep = tmp_path / "sweep"
    # what W&B receives of each job is test_wandb's: here only that there is one run per job
    multirun(sweep, "hydra/launcher=submitit_local", "logger.video=false", "logger.log_model=false",
             sweep=("seed=0,1",))
    check_sweep_jobs(sweep, 2, ("seed",))


def test_launcher_presets_compose():
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        slurm = compose(config_name="config", overrides=["hydra/launcher=slurm"], return_hydra_config=True)
        assert slurm.hydra.launcher.gpus_per_node == 1 and slurm.hydra.launcher.array_parallelism == 32
        assert "SlurmLauncher" in slurm.hydra.launcher._target_
        local = compose(
            config_name="config", overrides=["hydra/launcher=local_parallel"], return_hydra_config=True
        )
        assert local.hydra.launcher.n_jobs == 2


def test_no_logger_key_names_a_sweep_job_dir():
    """Every key of ``LoggerConfig`` (how a run is watched) is left out of the job dirs' names."""
    from dataclasses import fields

    from ebcadrl.config import LoggerConfig

    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        cfg = compose(config_name="config", return_hydra_config=True)
    excluded = set(cfg.hydra.job.config.override_dirname.exclude_keys)
    assert {"logger"} | {f"logger.{f.name}" for f in fields(LoggerConfig)} <= excluded


def test_optuna_sweeper_maximises_validation_ws(tmp_path):
    """``hydra/sweeper=optuna_ws``: each trial samples the reward weights in their ranges and reports the
    job's best validation WS; the study's best value is the best of those."""
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="the `launchers` extra is not installed")
    sweep = tmp_path / "optuna"
    multirun(sweep, "hydra/sweeper=optuna_ws", "hydra.sweeper.n_trials=2", "logger=csv", sweep=())
    runs = sorted(p.parent for p in sweep.glob("*/config.yaml"))
    assert len(runs) == 2, runs
    best = []
    for run in runs:
        cfg = OmegaConf.load(run / "config.yaml")
        assert -4.0 <= cfg.reward.collision.child <= -1.0 and -3.0 <= cfg.reward.collision.bicycle <= -0.5
        best.append(max(float(row["WS"]) for row in csv.DictReader((run / "metrics" / "val.csv").open())))
    results = OmegaConf.load(sweep / "optimization_results.yaml")
    assert results.best_value == pytest.approx(max(best))


def test_short_dirname_keeps_short_names_and_cuts_long_ones_distinctly():
    short = "+experiment=eb_cadrl,seed=0"
    assert short_dirname(short) == short
    a = "reward.collision.adult=-1.1767797441090129," * 8
    b = a[:-2] + "8,"  # differs only after the cut: the hash tells them apart
    cut_a, cut_b = short_dirname(a), short_dirname(b)
    assert len(cut_a) == len(cut_b) == MAX_DIRNAME and cut_a != cut_b
    assert cut_a.startswith(a[: MAX_DIRNAME - 9])
