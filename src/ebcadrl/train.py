"""``python -m ebcadrl.train +experiment=eb_cadrl``: imitation, then Parallel Deep V-learning, then test.

Builds every component top to bottom from the Hydra config (envs, value network, lookahead policy,
exploration, loss, target updater, optimizer, replay buffer, logger), hands them to ``Trainer`` and
writes everything to the Hydra run dir. Before anything is written the config is checked and the run
dir's contract applied (``training/run_dir.py``: resume, overwrite, refusals). A job that fails ends a
single run with a one-line error; in a multirun it is recorded and the sweep goes on
(``training/sweeps.py``).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ebcadrl.config import CONF_DIR, Config, check_presets, register_configs, to_objects, validate_config
from ebcadrl.runtime import configure_torch, resolve_device
from ebcadrl.training.builders import build_trainer
from ebcadrl.training.checkpoint import CheckpointError, OutputError
from ebcadrl.training.loggers import close_logger
from ebcadrl.training.run_dir import RunDirError, prepare_run_dir, record_run
from ebcadrl.training.run_summary import run_footer, run_header
from ebcadrl.training.sweeps import run_job
from ebcadrl.training.trainer import TrainingDiverged
from ebcadrl.training.wandb_run import hydra_metadata

log = logging.getLogger(__name__)

register_configs()


def run(cfg: Config, run_dir: Path, *, sweep_group: str | None = None,
        hydra: dict | None = None) -> tuple[dict[str, float], float]:
    """Train one job into ``run_dir``; returns (the test metrics, the best validation WS). ``hydra``:
    the job's overrides and config-group choices (``wandb_run.hydra_metadata``), for the W&B run.

    The best validation WS is NaN when the job never validated (``trainer.val_episodes=0``)."""
    configure_torch(cfg.trainer.threads, cfg.seed)
    trainer = build_trainer(cfg, run_dir, sweep_group=sweep_group, hydra=hydra)
    choices = (hydra or {}).get("choices")
    for line in run_header(trainer.cfg, run_dir, device=str(trainer.device), choices=choices):
        log.info(line)
    try:
        summary = trainer.run()
    finally:  # every exit: the test's end, an error, a divergence
        close_logger(trainer.logger)
        trainer.close()
    row = ", ".join(f"{k} {summary[k]:.3f}" for k in ("SR", "CR", "Time", "WS") if k in summary)
    log.info("test (%s): %s", cfg.method, row)
    for line in run_footer(run_dir):
        log.info(line)
    best_ws = trainer.counters.best_ws
    return summary, (best_ws if math.isfinite(best_ws) else math.nan)


class JobRefused(Exception):
    """A job that cannot start or go on; its message is the one line to print."""


def start(dcfg: DictConfig, run_dir: Path, overrides: list[str]) -> Config:
    """Check the requested run (presets, schema, values, the run dir's contract), then record it in
    ``run_dir``; nothing is written before every check has passed."""
    try:
        check_presets(overrides, CONF_DIR)
        cfg = to_objects(dcfg)
        validate_config(cfg)
        resolve_device(cfg.trainer.device)  # here, not in validate_config: evaluation may run elsewhere
    except ValueError as err:
        raise JobRefused(f"invalid configuration: {err}") from None
    try:
        prepare_run_dir(dcfg, run_dir)
    except RunDirError as err:
        raise JobRefused(str(err)) from None
    record_run(dcfg, run_dir, HydraConfig.instance().cfg)
    return cfg


def train_job(dcfg: DictConfig, hc: DictConfig) -> float:
    """One job: start it, train it; returns the best validation WS."""
    run_dir = Path(hc.runtime.output_dir)
    multirun = hc.mode.name == "MULTIRUN"
    cfg = start(dcfg, run_dir, list(hc.overrides.task))
    try:
        _, best_val_ws = run(cfg, run_dir, sweep_group=Path(hc.sweep.dir).name if multirun else None,
                             hydra=hydra_metadata(hc.overrides.task, hc.runtime.choices))
    except (TrainingDiverged, CheckpointError, OutputError) as err:
        raise JobRefused(str(err)) from None
    return float(best_val_ws)


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def main(dcfg: DictConfig) -> float:
    """Hydra entry point; returns the best validation WS, the objective of ``hydra/sweeper=optuna_ws``
    (the test split never chooses anything). In a multirun a failed job is logged and recorded and
    returns NaN, so that the sweep goes on (``training/sweeps.py`` lists the failures at its end)."""
    hc = HydraConfig.get()
    return run_job("ebcadrl.train", hc, lambda: train_job(dcfg, hc), refusals=(JobRefused,), failed=math.nan)


if __name__ == "__main__":
    main()
