"""Read W&B's offline run files (``<run dir>/wandb/offline-run-*/run-<id>.wandb``) without the network.

An offline run is a log of protobuf records (run, config, history rows, summary updates, metric
definitions, artifacts). ``read_offline_run`` folds one file into an ``OfflineRun``: what ``wandb
sync`` would upload. The dashboard builder reads the keys a sweep's runs log from here, and the tests
check what training logs by reading the same files.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

_BLOCK = 32768  # LevelDB-style log: 32 KiB blocks of chunks, each with a 7-byte header
_FULL, _LAST = 1, 4


def read_wandb_records(path: str | Path) -> Iterator[Any]:
    """The protobuf ``Record`` messages of a ``.wandb`` file, in order (a 7-byte file header, then
    chunks of crc32 / length / type: FULL = 1, FIRST = 2, MIDDLE = 3, LAST = 4)."""
    from wandb.proto import wandb_internal_pb2

    data = Path(path).read_bytes()
    if data[:4] != b":W&B":
        raise ValueError(f"{path}: not a W&B run file (no ':W&B' header)")
    pos, pending = 7, b""
    while pos + 7 <= len(data):
        if _BLOCK - pos % _BLOCK < 7:  # too little room left in this block for a chunk header
            pos += _BLOCK - pos % _BLOCK
            continue
        length, kind = struct.unpack("<HB", data[pos + 4 : pos + 7])
        if length == 0 and kind == 0:
            break
        pending += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (_FULL, _LAST):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(pending)
            pending = b""
            yield record


def wait_until_written(folder: str | Path, timeout_s: float = 60.0) -> bool:
    """Wait until the offline run in ``folder`` (an ``offline-run-*`` folder) holds its ``exit``
    record: W&B's service may still be writing the file when ``finish()`` returns. Returns whether it
    did within ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    while True:
        for path in Path(folder).glob("*.wandb"):
            try:
                if any(r.WhichOneof("record_type") == "exit" for r in read_wandb_records(path)):
                    return True
            except Exception:  # a record being written: read again
                pass
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)


@dataclass
class OfflineRun:
    """One offline W&B run as its file holds it.

    history: the logged rows (``{key: value}``, media as W&B's JSON stubs); summary: the final summary
    (updates applied in order; media and W&B's own keys as nested dicts); metrics: ``{name:
    {"step_metric", "summary"}}`` from ``define_metric``; artifacts: ``[{"type", "name", "aliases",
    "metadata", "files"}]``."""

    path: Path
    run_id: str = ""
    project: str = ""
    group: str = ""
    job_type: str = ""
    name: str = ""
    notes: str = ""
    tags: list[str] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, dict[str, Any]] = field(default_factory=dict)
    artifacts: list[dict[str, Any]] = field(default_factory=list)

    def history_keys(self) -> set[str]:
        """Every key of any history row (W&B's own ``_step`` / ``_runtime`` / ``_timestamp`` left out)."""
        return {k for row in self.history for k in row if not k.startswith("_")}

    def rows_with(self, key: str) -> list[dict[str, Any]]:
        """The history rows that hold ``key``."""
        return [row for row in self.history if key in row]

    def config_value(self, dotted: str) -> Any:
        """A config value by its dotted key (``reward.collision.child``); ``KeyError`` when absent."""
        node: Any = self.config
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                raise KeyError(f"{dotted!r} is not in the config of W&B run {self.run_id}")
            node = node[part]
        return node


def _key(item: Any) -> str:
    return item.key or item.nested_key[0]


def _put(target: dict[str, Any], item: Any) -> None:
    """``target[key] = value``; a nested key (``["test/episodes", "nrows"]``, W&B's media stubs) goes
    into nested dicts."""
    path = [item.key] if item.key else list(item.nested_key)
    for part in path[:-1]:
        node = target.get(part)
        target[part] = node = node if isinstance(node, dict) else {}
        target = node
    target[path[-1]] = json.loads(item.value_json)


def read_offline_run(path: str | Path) -> OfflineRun:
    """Fold the ``.wandb`` file at ``path`` (or the one inside an ``offline-run-*`` folder) into an
    ``OfflineRun``."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.wandb"))
        if not files:
            raise ValueError(f"{path}: no .wandb file in this W&B run folder")
        path = files[0]
    run = OfflineRun(path=path)
    for record in read_wandb_records(path):
        kind = record.WhichOneof("record_type")
        if kind == "run":
            r = record.run
            run.run_id, run.project, run.group = r.run_id, r.project, r.run_group
            run.job_type, run.name, run.notes, run.tags = r.job_type, r.display_name, r.notes, list(r.tags)
            for item in r.config.update:
                run.config[_key(item)] = json.loads(item.value_json)
        elif kind == "config":
            for item in record.config.update:
                run.config[_key(item)] = json.loads(item.value_json)
        elif kind == "history":
            row: dict[str, Any] = {}
            for item in record.history.item:
                _put(row, item)
            run.history.append(row)
        elif kind == "summary":
            for item in record.summary.update:
                _put(run.summary, item)
            for item in record.summary.remove:
                run.summary.pop(_key(item), None)
        elif kind == "metric":
            m = record.metric
            entry = run.metrics.setdefault(m.name or m.glob_name, {"step_metric": "", "summary": set()})
            if m.step_metric:
                entry["step_metric"] = m.step_metric
            entry["summary"].update(f.name for f, on in m.summary.ListFields() if on)
        elif kind == "artifact":
            a = record.artifact
            run.artifacts.append({"type": a.type, "name": a.name, "aliases": list(a.aliases),
                                  "metadata": json.loads(a.metadata) if a.metadata else {},
                                  "files": [c.path for c in a.manifest.contents]})
    run.config.pop("_wandb", None)
    return run


def offline_runs(folder: str | Path) -> list[OfflineRun]:
    """Every offline W&B run under ``folder`` (a run dir or a sweep dir), ordered by path; an error
    naming ``folder`` when there is none."""
    folder = Path(folder)
    paths = sorted(folder.glob("**/wandb/offline-run-*/*.wandb"))
    if not paths:
        raise ValueError(f"{folder}: no offline W&B runs under it (train with logger=wandb "
                         "logger.mode=offline, or pass the run or sweep dir that holds them)")
    return [read_offline_run(p) for p in paths]
