"""``python -m ebcadrl.train +experiment=eb_cadrl``: imitation, then Parallel Deep V-learning, then test.

Builds every component top to bottom from the Hydra config (envs, value network, lookahead policy,
exploration, loss, target updater, optimizer, replay buffer, logger), hands them to ``Trainer`` and
writes everything to the Hydra run dir.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ebcadrl.config import Config, register_configs, to_objects, validate_config
from ebcadrl.training.builders import build_trainer, configure_torch
from ebcadrl.training.loggers import close_logger
from ebcadrl.training.wandb_run import hydra_metadata

CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")
log = logging.getLogger(__name__)

register_configs()


def run(cfg: Config, run_dir: Path, *, sweep_group: str | None = None,
        hydra: dict | None = None) -> tuple[dict[str, float], float]:
    """Train one job into ``run_dir``; returns (the test metrics, the best validation WS). ``hydra``:
    the job's overrides and config-group choices (``wandb_run.hydra_metadata``), for the W&B run.

    The best validation WS is NaN when the job never validated (``trainer.val_episodes=0``)."""
    configure_torch(cfg)
    trainer = build_trainer(cfg, run_dir, sweep_group=sweep_group, hydra=hydra)
    try:
        summary = trainer.run()
    finally:
        close_logger(trainer.logger)
    row = ", ".join(f"{k} {summary[k]:.3f}" for k in ("SR", "CR", "Time", "WS") if k in summary)
    log.info("test (%s): %s", cfg.method, row)
    best_ws = trainer.counters.best_ws
    return summary, (best_ws if math.isfinite(best_ws) else math.nan)


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def main(dcfg: DictConfig) -> float:
    """Hydra entry point; returns the best validation WS, the objective of ``hydra/sweeper=optuna_ws``
    (the test split never chooses anything)."""
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    sweep_group = Path(hc.sweep.dir).name if hc.mode.name == "MULTIRUN" else None
    cfg = to_objects(dcfg)
    try:
        validate_config(cfg)
    except ValueError as err:
        raise SystemExit(f"ebcadrl.train: invalid configuration: {err}") from None
    OmegaConf.save(dcfg, run_dir / "config.yaml", resolve=True)
    hydra_meta = hydra_metadata(hc.overrides.task, hc.runtime.choices)
    _, best_val_ws = run(cfg, run_dir, sweep_group=sweep_group, hydra=hydra_meta)
    return float(best_val_ws)


if __name__ == "__main__":
    main()
