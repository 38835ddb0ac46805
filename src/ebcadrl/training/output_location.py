"""Output folders are checked before anything is run: a path that is a file, lies below a file, cannot
be created or is not writable ends the command with one line naming the key, instead of a traceback
after the work. A write that fails anyway, after a program printed its results, ends with one line
too (``results_printed_above``).

``OutputLocationCheck`` is a Hydra callback that ``conf/config.yaml`` registers; it runs at the start
of a run (``hydra.run.dir``) or a sweep (``hydra.sweep.dir``), before Hydra makes the folder; the
programs that play a policy check their ``out=`` before playing it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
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


def check_output_location(folder: str | Path, key: str, *, create: bool = True) -> None:
    """``ValueError`` (a program's refusal: one line naming ``key``) when ``folder`` cannot hold a run's
    files; ``create`` as for ``output_location_problem``."""
    if (problem := output_location_problem(folder, create)) is not None:
        raise ValueError(f"{key}={folder}: {problem}; choose another folder with {key}=<folder>")


@contextmanager
def results_printed_above(path: str | Path | None = None) -> Iterator[None]:
    """Writing results after printing them: an ``OSError`` in the block becomes a refusal (``ValueError``)
    of one line naming the file (the error's, else ``path``) and saying the results are printed above,
    rather than a traceback."""
    try:
        yield
    except OSError as err:
        # imageio-ffmpeg's errors have no strerror and a message of many lines (the ffmpeg command)
        reason = err.strerror or next(iter(str(err).splitlines()), "") or type(err).__name__
        raise ValueError(f"could not write {err.filename or path or 'the results'} ({reason}); the results "
                         "are printed above") from None


def _exit_unless_usable(folder: str, key: str) -> None:
    """``SystemExit`` (Hydra's callbacks end the command) with ``check_output_location``'s line."""
    try:
        check_output_location(folder, key)
    except ValueError as err:
        raise SystemExit(f"ebcadrl: {err}") from None


class OutputLocationCheck(Callback):
    """Checks the run's (or the sweep's) output folder before Hydra creates it."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        _exit_unless_usable(config.hydra.run.dir, "hydra.run.dir")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        _exit_unless_usable(config.hydra.sweep.dir, "hydra.sweep.dir")

