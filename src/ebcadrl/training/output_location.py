"""The output folder is checked before Hydra makes it: a path that is a file, lies below a file, cannot
be created or is not writable ends the command with one line naming the key, instead of Hydra's
traceback from inside its job runner.

``OutputLocationCheck`` is a Hydra callback that ``conf/config.yaml`` registers; it runs at the start
of a run (``hydra.run.dir``) or a sweep (``hydra.sweep.dir``), before anything is written there.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig


def output_location_problem(folder: str | Path, create: bool = True) -> str | None:
    """Why ``folder`` cannot hold a run's files, or ``None`` when it can. ``create``: make ``folder``
    (and its parents) when missing, as Hydra would right after; else only check that its first existing
    parent is a writable folder."""
    path = Path(folder)
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        return f"{existing} is a file, not a folder"
    if create:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            return f"cannot create it ({err.strerror}: {err.filename})"
        existing = path
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"{existing} is not writable"
    return None


def check_output_location(folder: str | Path, key: str) -> None:
    """``SystemExit`` with one line naming ``key`` when ``folder`` cannot hold a run's files."""
    if (problem := output_location_problem(folder)) is not None:
        raise SystemExit(f"ebcadrl: {key}={folder}: {problem}; choose another output folder with "
                         f"{key}=<folder>")


class OutputLocationCheck(Callback):
    """Checks the run's (or the sweep's) output folder before Hydra creates it."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        check_output_location(config.hydra.run.dir, "hydra.run.dir")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        check_output_location(config.hydra.sweep.dir, "hydra.sweep.dir")
