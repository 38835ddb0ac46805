"""The one logger factory (docs/design.md §7): W&B (offline by default), CSV, TensorBoard or none."""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger, get_logger

from ebcadrl.config import LOGGER_BACKENDS
from ebcadrl.training.wandb_run import declare_metrics, is_wandb
from ebcadrl.wandb_offline import wait_until_written

WANDB_MODES = ("offline", "online", "disabled")


def make_logger(
    backend: str,
    run_dir: str | Path,
    *,
    name: str,
    mode: str,
    project: str,
    group: str | None = None,
    config: dict[str, Any] | None = None,
    run_id: str | None = None,
    job_type: str | None = None,
    tags: list[str] | None = None,
    notes: str | None = None,
) -> Logger | None:
    """A TorchRL logger writing under ``run_dir`` (``logger.backend``, ``logger.mode`` …).

    W&B: ``mode=offline`` keeps everything in ``run_dir/wandb`` (upload later with ``wandb sync``),
    ``online`` streams, ``disabled`` writes nothing. ``run_id`` re-attaches a resumed run (or an
    evaluation of it) to its W&B run; ``job_type``, ``tags``, ``notes`` and ``group`` identify a new one
    (``wandb_run.run_identity``). Returns ``None`` for ``none``.
    """
    if backend not in LOGGER_BACKENDS:
        raise ValueError(f"logger.backend must be one of {LOGGER_BACKENDS}, got {backend!r}")
    run_dir = Path(run_dir)
    if backend == "none":
        return None
    if backend == "wandb":
        if mode not in WANDB_MODES:
            raise ValueError(f"logger.mode must be one of {WANDB_MODES}, got {mode!r}")
        if os.environ.get("WANDB_MODE") == "disabled":
            mode = "disabled"
        kwargs: dict[str, Any] = {
            "project": project,
            "group": group,
            "config": config or {},
            "mode": mode,
            "log_env_packages": False,
        }
        for key, value in (("job_type", job_type), ("tags", tags), ("notes", notes)):
            if value:
                kwargs[key] = value
        if run_id is not None:
            kwargs["id"] = run_id
        return get_logger("wandb", logger_name=str(run_dir), experiment_name=name, wandb_kwargs=kwargs)
    logger = get_logger(backend, logger_name=str(run_dir / backend), experiment_name=name)
    if config:
        logger.log_hparams(config)
    return logger


def log_scalars(logger: Logger | None, values: dict[str, float], step: int) -> None:
    """Log a flat dict of numbers at ``step`` in one call (one W&B history row, each key against its
    ``<phase>/step``, see ``wandb_run``); skips non-numbers."""
    if logger is None:
        return
    numbers = {k: float(v) for k, v in values.items() if isinstance(v, (int, float))}
    if numbers:
        declare_metrics(logger, list(numbers))
        logger.log_metrics(numbers, step=step)


def logger_run_id(logger: Logger | None) -> str | None:
    """The W&B run id (to resume into the same run), else ``None``."""
    if not is_wandb(logger):
        return None
    return getattr(logger.experiment, "id", None)


def close_logger(logger: Logger | None) -> None:
    """Finish the run: a Hydra multirun shares one process, and an unfinished W&B run would be reused."""
    if logger is None:
        return
    if is_wandb(logger):
        run = logger.experiment
        folder = Path(run.dir).parent
        run.finish()
        # offline, W&B's service finishes writing the run file after finish() returns: wait for it, so
        # that what reads the file next (wandb sync, the dashboard builder, a test) reads all of it
        if folder.name.startswith("offline-run-") and not wait_until_written(folder):
            warnings.warn(f"W&B is still writing {folder} a minute after the run finished", stacklevel=2)


RUN_ID_FILE = "wandb_run_id.txt"


def write_run_id(run_dir: str | Path, logger: Logger | None) -> None:
    """Remember the W&B run id in ``run_dir`` so that ``resume=true`` continues the same W&B run."""
    run_id = logger_run_id(logger)
    if run_id:
        (Path(run_dir) / RUN_ID_FILE).write_text(run_id)


def read_run_id(run_dir: str | Path) -> str | None:
    """The W&B run id a previous job of this run dir wrote, if any."""
    path = Path(run_dir) / RUN_ID_FILE
    return path.read_text().strip() if path.is_file() else None
