"""``python -m ebcadrl.train +experiment=eb_cadrl``: imitation, then Parallel Deep V-learning, then test.

Builds every component top to bottom from the Hydra config (envs, value network, lookahead policy,
exploration, loss, target updater, optimizer, replay buffer, logger), hands them to ``Trainer`` and
writes everything to the Hydra run dir.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ebcadrl.config import Config, register_configs, to_objects, validate_config
from ebcadrl.training.builders import build_trainer, configure_torch
from ebcadrl.training.loggers import close_logger

CONF_DIR = str(Path(__file__).resolve().parents[2] / "conf")
log = logging.getLogger(__name__)

register_configs()


def run(cfg: Config, run_dir: Path, *, sweep_group: str | None = None) -> dict[str, float]:
    """Train one job into ``run_dir``; returns the test metrics."""
    configure_torch(cfg)
    trainer = build_trainer(cfg, run_dir, sweep_group=sweep_group)
    try:
        summary = trainer.run()
    finally:
        close_logger(trainer.logger)
    row = ", ".join(f"{k} {summary[k]:.3f}" for k in ("SR", "CR", "Time", "WS") if k in summary)
    log.info("test (%s): %s", cfg.method, row)
    return summary


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def main(dcfg: DictConfig) -> float:
    """Hydra entry point; returns validation-free test WS (for sweepers that maximise it)."""
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    sweep_group = Path(hc.sweep.dir).name if hc.mode.name == "MULTIRUN" else None
    cfg = to_objects(dcfg)
    try:
        validate_config(cfg)
    except ValueError as err:
        raise SystemExit(f"ebcadrl.train: invalid configuration: {err}") from None
    OmegaConf.save(dcfg, run_dir / "config.yaml", resolve=True)
    summary = run(cfg, run_dir, sweep_group=sweep_group)
    return float(summary["WS"])


if __name__ == "__main__":
    main()
