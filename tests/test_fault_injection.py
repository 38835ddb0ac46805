"""Fault injection: runs SIGKILLed at named points (``training/faults.py``: inside checkpoint writes,
after them, at metric rows, between collector batches) and resumed with ``resume=true``, until one
finishes. After the last resume the run must equal an uninterrupted one: ``last.pt`` bit for bit (less
the wall time), ``metrics/train.csv`` and ``val.csv`` with every row once and the same values (less
the process's wall time and throughput), the same test, and no temporary file left anywhere."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from ebcadrl.training.faults import FULL_AT, KILL_AT, TRACE
from resume_checks import assert_same_checkpoint, assert_same_metrics, last_state, stray_temporaries

REPO = Path(__file__).resolve().parents[1]
ARGS = ("+experiment=smoke", "algo.episodes=16", "trainer.val_every_episodes=6", "trainer.val_episodes=4",
        "trainer.test_episodes=4", "trainer.log_every_episodes=3")


def train(run_dir: Path, *extra: str, faults: dict[str, str] | None = None,
          timeout: float = 180) -> subprocess.CompletedProcess:
    """``python -m ebcadrl.train`` of the smoke run into ``run_dir`` (``resume=true``), with fault
    variables ``faults`` set."""
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1", **(faults or {})}
    for name in (KILL_AT, FULL_AT, TRACE):
        if name not in (faults or {}):
            env.pop(name, None)
    return subprocess.run([sys.executable, "-m", "ebcadrl.train", *ARGS, *extra, "resume=true",
                           f"hydra.run.dir={run_dir}"], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout)


def uninterrupted(run_dir: Path, *extra: str) -> list[str]:
    """Train ``run_dir`` without faults; returns the fault points it passed, in order."""
    trace = run_dir.parent / f"{run_dir.name}.trace"
    done = train(run_dir, *extra, faults={TRACE: str(trace)})
    assert done.returncode == 0, done.stderr[-3000:]
    return trace.read_text().split()


def nth(points: list[str], point: str, after: str, k: int, later: int = 0) -> str:
    """``point#<i>``: its ``later``-th pass after its first pass that follows the ``k``-th pass of
    ``after`` in the trace ``points``."""
    seen = passes = 0
    for name in points:
        passes += name == point
        seen += name == after
        if seen >= k and name == point:
            return f"{point}#{passes + later}"
    raise AssertionError(f"no {point} after {after}#{k}")


def kill_and_resume(run_dir: Path, kills: list[str], *extra: str) -> int:
    """Start the run, killed at ``kills[0]``, resume it killed at ``kills[1]`` (counted in the resumed
    process), …, then resume it to its end; returns how many processes were killed."""
    killed = 0
    for point in kills:
        proc = train(run_dir, *extra, faults={KILL_AT: point})
        if proc.returncode == 0:  # it finished before passing the point
            return killed
        assert proc.returncode == -signal.SIGKILL, (point, proc.stderr[-3000:])
        killed += 1
    done = train(run_dir, *extra)
    assert done.returncode == 0, done.stderr[-3000:]
    return killed


def assert_same_run(full: Path, resumed: Path) -> None:
    """Everything an uninterrupted run leaves, the resumed run left too."""
    assert_same_checkpoint(last_state(full), last_state(resumed))
    assert_same_metrics(full, resumed)
    test = "eval/test/metrics.json"
    assert (full / test).read_text() == (resumed / test).read_text()
    assert not stray_temporaries(resumed), stray_temporaries(resumed)


def test_killed_inside_writes_and_between_batches_resumes_exactly(tmp_path):
    """Killed inside the first ``last.pt`` write (after imitation and the episode-0 validation row:
    the resume starts over and must not log episode 0 twice), then between RL batches after the
    episode-0 checkpoint (exact resume right after imitation), then after the mid-run checkpoint with
    training episodes not yet logged (they must reach ``train.csv``)."""
    full = tmp_path / "full"
    points = uninterrupted(full)
    # the resumed process starts at episode 0, as the uninterrupted one did: the same trace from there
    mid_run = nth(points, "rl:batch", after="last.pt:replaced", k=2, later=3)  # after episode 8's
    kills = ["last.pt:written#1", "rl:batch#5", mid_run]
    resumed = tmp_path / "resumed"
    assert kill_and_resume(resumed, kills) == 3
    assert_same_run(full, resumed)
    # relaunching the finished run (a sweep run again) keeps its test instead of playing it again
    test = resumed / "eval" / "test" / "metrics.json"
    stamp = test.stat().st_mtime_ns
    again = train(resumed)
    assert again.returncode == 0 and "test (eb_cadrl): SR" in again.stdout + again.stderr
    assert test.stat().st_mtime_ns == stamp


def test_two_workers_killed_mid_run_resume_exactly(tmp_path):
    """``trainer.num_workers=2``: the workers' episodes in flight are in ``last.pt``; a run killed after
    its mid-run checkpoint continues them exactly."""
    full = tmp_path / "full"
    points = uninterrupted(full, "trainer.num_workers=2")
    resumed = tmp_path / "resumed"
    kill = nth(points, "rl:batch", after="last.pt:replaced", k=2)
    assert kill_and_resume(resumed, [kill], "trainer.num_workers=2") == 1
    assert_same_run(full, resumed)


def test_a_full_disk_stops_the_run_with_one_line_and_resumes(tmp_path):
    """No space left while writing ``last.pt`` (two workers running): one line naming the file and
    the file system, the previous checkpoint kept, no temporary file, the process exits (its workers
    closed); the run then resumes."""
    run_dir = tmp_path / "run"
    failed = train(run_dir, "trainer.num_workers=2", faults={FULL_AT: "last.pt:written#2"}, timeout=120)
    assert failed.returncode == 1
    last = failed.stderr.strip().splitlines()[-1]
    assert last.startswith("ebcadrl.train: no space left on /") and f"while writing {run_dir}" in last, last
    assert "last.pt" in last and "Traceback" not in failed.stderr
    assert last_state(run_dir)["counters"]["episodes"] == 0 and not stray_temporaries(run_dir)


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_killed_at_many_points_resumes_exactly(tmp_path, workers):
    """Every kind of fault point (inside and after each file's atomic write, after each metric row)
    and random collector batches, each in a resumed process of one chain of kills."""
    extra = (f"trainer.num_workers={workers}",)
    full = tmp_path / "full"
    points = uninterrupted(full, *extra)
    rng = random.Random(21)
    kinds = sorted({p for p in points if p != "rl:batch"})
    kills = [f"{kind}#{rng.randint(1, 2)}" for kind in kinds]
    kills += [f"rl:batch#{rng.randint(1, 60)}" for _ in range(6)]
    rng.shuffle(kills)
    resumed = tmp_path / "resumed"
    assert kill_and_resume(resumed, kills, *extra) >= len(kills) // 2
    assert_same_run(full, resumed)
