"""``--log``: the report's tables and figures as one W&B run (``job_type`` ``report``), so that a
dashboard shows Table 1, the ablation and the figures beside the runs they come from."""

from __future__ import annotations

from pathlib import Path

from ebcadrl.training.loggers import close_logger, make_logger
from ebcadrl.training.wandb_run import is_wandb, log_csv_table, log_media

TABLES = ("table1", "ablation", "sweep")


def log_report(out: Path, *, mode: str = "offline", project: str = "ebcadrl") -> Path | None:
    """Log the report written in ``out``: each ``<table>.csv`` as a ``wandb.Table`` under
    ``report/<table>`` and each ``.png`` figure as a ``wandb.Image`` under ``report/<figure>``, to a new
    W&B run named ``report-<out folder>`` whose files go to ``out/wandb``. Returns the offline run's
    folder (``None`` when W&B is online or disabled)."""
    logger = make_logger("wandb", out, name=f"report-{out.name}", mode=mode, project=project,
                         job_type="report", tags=["report"], config={"report": str(out)})
    if not is_wandb(logger):
        return None
    import wandb

    try:
        for name in TABLES:
            if (out / f"{name}.csv").is_file():
                log_csv_table(logger, f"report/{name}", out / f"{name}.csv", step=0)
        for png in sorted(out.glob("*.png")):
            log_media(logger, f"report/{png.stem}", wandb.Image(str(png)), step=0)
        run_dir = Path(logger.experiment.dir).parent
    finally:
        close_logger(logger)
    return run_dir if mode == "offline" and run_dir.name.startswith("offline-run-") else None
