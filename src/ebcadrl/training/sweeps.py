"""Sweeps that survive bad jobs: a failed job is recorded and the sweep goes on; at its end the failures
are listed and the command exits non-zero.

In a multirun, the programs (``ebcadrl.train``, ``ebcadrl.evaluate``, ``ebcadrl.render``) run each job
through ``run_job``, which records its failure (``record_failure``) instead of letting it end the
launcher (a ``SystemExit`` ends the basic launcher, and a joblib worker with the jobs it runs). The
jobs may run in other processes (joblib, submitit) or on other machines (SLURM), so each failure is a
file in ``<sweep dir>/failed_jobs/``; ``SweepFailures``, a Hydra callback that ``conf/config.yaml``
registers, clears that folder when the sweep starts and reports it when the sweep ends.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

log = logging.getLogger(__name__)

FAILED_DIR = "failed_jobs"
T = TypeVar("T")


def record_failure(sweep_dir: str | Path, job_num: int, overrides: list[str], message: str) -> Path:
    """Write one failed job's line (number, overrides, the error) to ``<sweep_dir>/failed_jobs/``."""
    folder = Path(sweep_dir) / FAILED_DIR
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{job_num}.txt"
    first_line = message.strip().splitlines()[0] if message.strip() else "failed"
    path.write_text(f"#{job_num} {' '.join(overrides)}: {first_line}\n")
    return path


def failures(sweep_dir: str | Path) -> list[str]:
    """The recorded failures of the sweep in ``sweep_dir``, by job number."""
    folder = Path(sweep_dir) / FAILED_DIR
    if not folder.is_dir():
        return []
    paths = sorted(folder.glob("*.txt"), key=lambda p: int(p.stem) if p.stem.isdigit() else -1)
    return [p.read_text().strip() for p in paths]


def run_job(program: str, hc: DictConfig, job: Callable[[], T], *, refusals: tuple[type[Exception], ...],
            failed: T) -> T:
    """Run one Hydra job of ``program`` (``hc``: its ``HydraConfig``); returns what ``job`` returns.

    A single run ends at a refusal (one of ``refusals``, its message the one line to print); in a
    multirun any failure is logged and recorded, and ``failed`` returned, so that the sweep goes on."""
    if hc.mode.name != "MULTIRUN":
        try:
            return job()
        except refusals as err:
            raise SystemExit(f"{program}: {err}") from None
    try:
        return job()
    except refusals as err:
        message = str(err)
        log.error("%s: %s", program, message)
    except Exception as err:  # any failure of one job: the sweep's other jobs still run
        log.exception("%s: job %s failed", program, hc.job.num)
        message = f"{type(err).__name__}: {err}"
    record_failure(hc.sweep.dir, hc.job.num, list(hc.overrides.task), message)
    return failed


class SweepFailures(Callback):
    """Hydra callback: clears the sweep's failure records at its start, lists them at its end and then
    exits with status 1 if any job failed."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """Forget the failures of an earlier launch of the same sweep dir (a relaunch retries them)."""
        shutil.rmtree(Path(config.hydra.sweep.dir) / FAILED_DIR, ignore_errors=True)

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        """Log the failed jobs and exit non-zero when there are any."""
        failed = failures(config.hydra.sweep.dir)
        if not failed:
            return
        log.error("%d sweep job(s) failed (the others ran):\n  %s", len(failed), "\n  ".join(failed))
        logs = "file" in config.hydra.job_logging.get("handlers", {})  # train's jobs; evaluate's log no file
        where = ", each job's log in its job dir" if logs else ""
        raise SystemExit(f"ebcadrl.{config.hydra.job.name}: {len(failed)} sweep job(s) failed "
                         f"(listed above{where})")
