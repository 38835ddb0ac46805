"""Run folders: which folders are runs, and what the report reads from one (config, test metrics and
episodes, validation and training histories, Hydra overrides, the world)."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from ebcadrl.config import move_renamed_keys
from ebcadrl.metrics import EpisodeRecord, read_episodes_csv
from ebcadrl.report.worlds import World, run_world


@dataclass
class Run:
    """What one run folder holds. val: ``metrics/val.csv`` columns (``episode`` + summary keys);
    train: per metric key (episodes, values) of the training history; overrides: ``.hydra/overrides.yaml``;
    world: the world it was trained and tested in (``worlds.run_world`` of its config)."""

    path: Path
    config: dict[str, Any]
    test: dict[str, float] | None
    records: list[EpisodeRecord] | None
    val: dict[str, np.ndarray]
    train: dict[str, tuple[np.ndarray, np.ndarray]]
    train_source: str | None
    overrides: list[str] | None
    world: World

    @property
    def method(self) -> str:
        return str(self.config.get("method", "unknown"))

    @property
    def seed(self) -> Any:
        return self.config.get("seed")


def is_run_dir(path: Path) -> bool:
    """A folder with ``config.yaml`` and test metrics or a validation history."""
    return (path / "config.yaml").is_file() and (
        (path / "eval" / "test" / "metrics.json").is_file() or (path / "metrics" / "val.csv").is_file()
    )


def find_runs(paths: Iterable[str | Path]) -> list[Path]:
    """Every run folder given or below a given folder (a run's own subfolders are not searched)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.is_dir():
            raise ValueError(f"{p}: not a directory")
        if is_run_dir(p):
            found.append(p)
            continue
        below = sorted(d for d in p.rglob("config.yaml") if is_run_dir(d.parent))
        # rglob also descends into runs; keep the outermost run of nested ones.
        runs = [d.parent for d in below]
        found += [r for r in runs if not any(o != r and o in r.parents for o in runs)]
    unique = list(dict.fromkeys(p.resolve() for p in found))
    if not unique:
        raise ValueError(
            f"no runs found under {', '.join(map(str, paths))} (a run folder has config.yaml and "
            "eval/test/metrics.json or metrics/val.csv)"
        )
    return unique


def _read_table_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV with a header as float columns (unparsable cells → NaN)."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}

    def num(x: str | None) -> float:
        try:
            return float(x) if x not in (None, "") else math.nan
        except ValueError:
            return math.nan

    return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}


def read_training_history(run_dir: Path) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], str | None]:
    """Training curves of a run: ``metrics/train.csv`` (columns ``episode`` + metric keys, optionally
    prefixed ``train/``), else the TorchRL CSV logger's ``csv/<name>/scalars/train/<key>.csv``
    (``step,value`` lines). Returns {key: (episodes, values)} and the source's name (None: no data)."""
    path = run_dir / "metrics" / "train.csv"
    if path.is_file():
        cols = _read_table_csv(path)
        x = cols.get("episode", cols.get("step"))
        if x is not None:
            out = {k.removeprefix("train/"): (x, v) for k, v in cols.items() if k not in ("episode", "step")}
            return out, "metrics/train.csv"
    out = {}
    for f in sorted(run_dir.glob("csv/*/scalars/train/*.csv")):
        data = np.loadtxt(f, delimiter=",", ndmin=2)
        if data.size:
            out[f.stem] = (data[:, 0], data[:, 1])
    return (out, "csv logger") if out else ({}, None)


def load_run(path: Path) -> Run:
    """Read everything the report uses from one run folder."""
    recorded = OmegaConf.load(path / "config.yaml")
    if not isinstance(recorded, DictConfig):
        raise ValueError(f"{path}/config.yaml is not a mapping")
    config = OmegaConf.to_container(move_renamed_keys(recorded), resolve=False)
    test_dir = path / "eval" / "test"
    metrics, episodes = test_dir / "metrics.json", test_dir / "episodes.csv"
    val_csv = path / "metrics" / "val.csv"
    test = json.loads(metrics.read_text()) if metrics.is_file() else None
    records = read_episodes_csv(episodes) if episodes.is_file() else None
    val = _read_table_csv(val_csv) if val_csv.is_file() else {}
    train, train_source = read_training_history(path)
    ov_path = path / ".hydra" / "overrides.yaml"
    overrides = [str(o) for o in OmegaConf.load(ov_path)] if ov_path.is_file() else None
    return Run(path, config, test, records, val, train, train_source, overrides, run_world(config))
