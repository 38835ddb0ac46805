"""Exact resume in-process: a run stopped right after a checkpoint and resumed ends with the same
``last.pt`` (weights, optimizer, replay, counters, RNG, simulator or workers) and the same metric rows
as an uninterrupted run."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

import ebcadrl.training.checkpoint as checkpoint_mod
import ebcadrl.training.trainer as trainer_mod
from ebcadrl.config import CONF_DIR, register_configs, to_objects
from ebcadrl.train import run
from resume_checks import assert_same_checkpoint, assert_same_metrics, last_state, stray_temporaries

register_configs()
ARGS = ("+experiment=smoke", "algo.episodes=16", "trainer.val_every_episodes=6", "trainer.val_episodes=4",
        "trainer.test_episodes=4", "trainer.log_every_episodes=3")
_uninterrupted: dict[int, Path] = {}


def compose_cfg(*overrides: str):
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        return to_objects(compose(config_name="config", overrides=list(overrides)))


class Stopped(Exception):
    """Stands for a kill at a fault point (the run does nothing more)."""


def stop_at(monkeypatch, point: str, k: int) -> None:
    """Make the ``k``-th pass of the fault point ``point`` end the run."""
    passed: Counter[str] = Counter()

    def fault(name: str) -> None:
        passed[name] += 1
        if name == point and passed[name] == k:
            raise Stopped(name)

    monkeypatch.setattr(checkpoint_mod, "fault_point", fault)
    monkeypatch.setattr(trainer_mod, "fault_point", fault)


def uninterrupted(tmp_path_factory, workers: int) -> Path:
    """The uninterrupted run with ``trainer.num_workers=workers`` (once per session)."""
    if workers not in _uninterrupted:
        path = tmp_path_factory.mktemp(f"uninterrupted{workers}")
        run(compose_cfg(*ARGS, f"trainer.num_workers={workers}"), path)
        _uninterrupted[workers] = path
    return _uninterrupted[workers]


def test_two_workers_resume_exactly_from_the_checkpoint_after_imitation(tmp_path, tmp_path_factory,
                                                                        monkeypatch):
    """Stopped right after the first checkpoint (imitation done, no RL yet), two workers. The other
    checkpoints (one env or two workers, mid-run, inside writes) are killed and resumed in
    ``test_fault_injection.py``; ``-m slow`` kills every fault point."""
    workers = 2
    full = uninterrupted(tmp_path_factory, workers)
    args = (*ARGS, f"trainer.num_workers={workers}")
    stop_at(monkeypatch, "last.pt:replaced", 1)
    with pytest.raises(Stopped):
        run(compose_cfg(*args), tmp_path)
    stopped = last_state(tmp_path)
    assert stopped["counters"]["episodes"] == 0 and stopped["counters"]["il_done"]
    monkeypatch.undo()
    run(compose_cfg(*args, "resume=true"), tmp_path)
    assert_same_checkpoint(last_state(full), last_state(tmp_path))
    assert_same_metrics(full, tmp_path)
    assert (full / "eval/test/metrics.json").read_text() == (tmp_path / "eval/test/metrics.json").read_text()
    assert not stray_temporaries(tmp_path)
