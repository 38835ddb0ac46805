"""What a W&B run holds beyond scalars: its identity (group, job type, tags, notes, Hydra choices),
declared x-axes and summaries, media, tables, the summary's best values and the model artifact.

Every W&B key is ``<phase>/<name>``; TorchRL's ``WandbLogger`` logs each phase against its own step key
``<phase>/step`` (never W&B's global step): RL episodes for ``train/``, ``val/``, ``test/``, ``perf/``
and the evaluations' ``<split>/``, imitation epochs for ``il/``. Every function here is a no-op for a
logger that is not W&B.
"""

from __future__ import annotations

import csv
import io
import os
import tempfile
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from hydra.core.override_parser.overrides_parser import OverridesParser

from ebcadrl.viz.video import write_mp4

# Config groups whose choice names a preset: they become the run's tags (``+experiment=smoke`` → smoke).
PRESET_GROUPS = ("experiment", "recipe", "study")
# The summary keeps the best validation values, not the last ones (W&B's default).
SUMMARY_OPS = {"val/WS": "max", "val/SR": "max", "val/CR": "min"}
INTERVAL_SUFFIXES = ("_lo", "_hi")  # 95% interval bounds: in the history, not in the summary
BEST_WS, BEST_EPISODE = "val/best_WS", "val/best_episode"
VIDEO_KEY = "val/video"  # a validation scene played greedily, at each validation
TABLE_SUFFIX = "episode_table"  # ``test/episode_table``: the test episodes (``episodes.csv``)
_HYDRA_CHOICES_KEPT = ("hydra/launcher", "hydra/sweeper")  # the other hydra/* choices are Hydra's plumbing

_declared: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # logger -> keys already defined


def is_wandb(logger: Any) -> bool:
    """Whether ``logger`` is TorchRL's ``WandbLogger`` (matched by name: wandb is imported lazily)."""
    return logger is not None and type(logger).__name__ == "WandbLogger"


def step_key(key: str) -> str:
    """The x-axis of ``key``: ``val/WS`` → ``val/step`` (TorchRL's per-phase step keys)."""
    phase, sep, _ = key.rpartition("/")
    return f"{phase}{sep}step" if sep else "step"


def summary_op(key: str) -> str | None:
    """How the summary keeps ``key``: ``max`` / ``min`` for the validation table metrics, ``none``
    for interval bounds, ``None`` for W&B's default (the last value)."""
    if key.endswith(INTERVAL_SUFFIXES):
        return "none"
    return SUMMARY_OPS.get(key)


def declare_metrics(logger: Any, keys: Sequence[str]) -> None:
    """``define_metric`` each of ``keys`` not yet declared on ``logger``'s run: its ``<phase>/step``
    x-axis and its summary op (W&B merges these with the definitions TorchRL adds on first log)."""
    if not is_wandb(logger):
        return
    done = _declared.setdefault(logger, set())
    for key in keys:
        if key in done or key.endswith("/step") or key == "step":
            continue
        logger.experiment.define_metric(key, step_metric=step_key(key), summary=summary_op(key))
        done.add(key)


# ------------------------------------------------------------------------------------------- identity
@dataclass
class RunIdentity:
    """How a run is found in W&B: ``group`` (method and sweep), ``job_type``, ``tags`` (method and
    presets), ``notes`` (the overrides) and ``hydra`` (``{"overrides": [...], "choices": {...}}``, logged
    in the run config so that runs can be filtered by preset)."""

    group: str
    job_type: str
    tags: list[str] = field(default_factory=list)
    notes: str = ""
    hydra: dict[str, Any] = field(default_factory=dict)


def hydra_metadata(overrides: Sequence[str], choices: Mapping[str, Any]) -> dict[str, Any]:
    """``{"overrides": [...], "choices": {group: option}}`` of a Hydra job (``hydra.overrides.task``,
    ``hydra.runtime.choices``). A preset list (``+experiment=[cadrl,smoke]``), which Hydra leaves out
    of the choices, is read from the overrides."""
    kept = {k: v for k, v in choices.items()
            if v is not None and (not k.startswith("hydra/") or k in _HYDRA_CHOICES_KEPT)}
    for override in OverridesParser.create().parse_overrides(list(overrides)):
        group = override.key_or_group
        if group in PRESET_GROUPS and group not in kept:
            value = override.value()
            kept[group] = list(value) if isinstance(value, list) else value
    return {"overrides": list(overrides), "choices": dict(sorted(kept.items()))}


def run_identity(method: str, *, job_type: str, hydra: Mapping[str, Any] | None = None,
                 sweep: str | None = None, group: str | None = None) -> RunIdentity:
    """The identity of a job of ``method``: group ``<method>-<sweep>`` for a sweep's job, ``<method>``
    otherwise (``group`` wins when given: ``logger.group``); tags are the method and the chosen presets."""
    hydra = dict(hydra or {})
    tags = [method]
    for group_name in PRESET_GROUPS:
        chosen = hydra.get("choices", {}).get(group_name)
        for preset in chosen if isinstance(chosen, list) else [chosen] if chosen else []:
            tag = str(preset) if group_name == "experiment" else f"{group_name}:{preset}"
            if tag not in tags:
                tags.append(tag)
    if sweep:
        tags.append("sweep")
    return RunIdentity(
        group=group or (f"{method}-{sweep}" if sweep else method),
        job_type=job_type,
        tags=[t[:64] for t in tags],  # W&B's limit on a tag
        notes=" ".join(hydra.get("overrides", [])),
        hydra=hydra,
    )


# ------------------------------------------------------------------------------- media, tables, summary
def log_media(logger: Any, key: str, value: Any, step: int) -> None:
    """Log a W&B media object (``wandb.Video``, ``wandb.Image``, ``wandb.Table``) at ``<phase>/step =
    step``, in a row of its own; never through W&B's global step, which only moves forward."""
    if not is_wandb(logger):
        return
    declare_metrics(logger, [key])
    logger.log_metrics({key: value}, step=step)


def log_csv_table(logger: Any, key: str, path: str | Path, step: int) -> None:
    """The CSV at ``path`` (e.g. ``eval/test/episodes.csv``) as a ``wandb.Table`` at ``step``; numbers
    stay numbers."""
    if not is_wandb(logger):
        return
    import wandb

    with Path(path).open(newline="") as f:
        reader = csv.reader(f)
        columns = next(reader)
        rows = [[_number(cell) for cell in row] for row in reader]
    log_media(logger, key, wandb.Table(columns=columns, data=rows), step)


def _number(cell: str) -> Any:
    try:
        value = float(cell)
    except ValueError:
        return cell
    return int(value) if value.is_integer() and "." not in cell and "e" not in cell.lower() else value


def update_summary(logger: Any, values: Mapping[str, Any]) -> None:
    """Set ``values`` in the run's summary (e.g. the best validation WS and its episode)."""
    if is_wandb(logger):
        logger.experiment.summary.update(dict(values))


def log_model(logger: Any, path: str | Path, *, metadata: Mapping[str, Any], aliases: Sequence[str]) -> None:
    """The checkpoint at ``path`` as a W&B ``model`` artifact ``model-<run id>`` with ``metadata``."""
    if not is_wandb(logger) or not Path(path).is_file():
        return
    import wandb

    run = logger.experiment
    artifact = wandb.Artifact(f"model-{run.id}", type="model", metadata=dict(metadata))
    artifact.add_file(str(path))
    run.log_artifact(artifact, aliases=list(aliases))


def log_episode_video(logger, frames: Sequence[np.ndarray], step: int, *, key: str = VIDEO_KEY,
                      fps: float = 4.0) -> None:
    """Log ``frames`` (``[H, W, 3]`` uint8) as a W&B video at ``<phase>/step = step`` (the phase of
    ``key``: ``val/step``, RL episodes); nothing for other loggers.

    The MP4 is encoded here (imageio-ffmpeg), so W&B needs no moviepy."""
    if not is_wandb(logger) or not frames:
        return
    import wandb

    fd, tmp = tempfile.mkstemp(suffix=".mp4")
    os.close(fd)
    try:
        write_mp4(frames, tmp, fps)
        data = io.BytesIO(Path(tmp).read_bytes())
    finally:
        os.unlink(tmp)
    log_media(logger, key, wandb.Video(data, format="mp4", fps=int(round(fps))), step)
