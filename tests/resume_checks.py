"""What a resumed run must share with an uninterrupted one: its final checkpoint and its metric rows."""

from __future__ import annotations

import csv
from pathlib import Path

import torch

# Columns that measure this process, not the run: wall time and throughput.
PROCESS_COLUMNS = ("wall_s", "perf/")


def last_state(run_dir: Path) -> dict:
    """``checkpoints/last.pt`` of ``run_dir``."""
    return torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)


def assert_same_tensors(a, b, where: str) -> None:
    """``a`` and ``b`` (nested dicts, lists and tensors) are equal bit for bit."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            assert_same_tensors(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same_tensors(x, y, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b), where
    else:
        assert a == b or (a != a and b != b), (where, a, b)  # NaN-safe


def _filled(storage: dict, length: int) -> dict:
    """The replay storage's first ``length`` slots (the rest is allocated, never written memory)."""
    return {k: _filled(v, length) if isinstance(v, dict) else v[:length] for k, v in storage.items()}


def assert_same_checkpoint(a: dict, b: dict) -> None:
    """Two ``last.pt`` states are the same run: everything bit for bit but the wall time."""
    ca, cb = dict(a["counters"]), dict(b["counters"])
    ca.pop("wall_s"), cb.pop("wall_s")
    assert ca == cb
    a, b = dict(a), dict(b)
    for state in (a, b):
        replay = state["replay"] = dict(state["replay"])
        storage = replay["_storage"] = dict(replay["_storage"])
        storage["_storage"] = _filled(storage["_storage"], storage["_len"])
    for key in sorted(set(a) | set(b)):
        if key != "counters":
            assert_same_tensors(a.get(key), b.get(key), key)


def metric_rows(run_dir: Path, name: str) -> list[dict[str, str]]:
    """The rows of ``metrics/<name>`` less the process's own columns."""
    with (run_dir / "metrics" / name).open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [{k: v for k, v in row.items() if not k.startswith(PROCESS_COLUMNS)} for row in rows]


def assert_same_metrics(full: Path, resumed: Path) -> None:
    """``train.csv`` and ``val.csv``: every row of the uninterrupted run, once, with its values."""
    for name in ("train.csv", "val.csv"):
        a, b = metric_rows(full, name), metric_rows(resumed, name)
        episodes = [int(r["episode"]) for r in b]
        assert len(episodes) == len(set(episodes)), f"{name}: duplicated rows {episodes}"
        assert [r["episode"] for r in a] == [r["episode"] for r in b], f"{name}: missing or extra rows"
        assert a == b, name


def stray_temporaries(run_dir: Path) -> list[Path]:
    """Temporary files of atomic writes anywhere under ``run_dir``."""
    return sorted(run_dir.rglob(".*.tmp"))
