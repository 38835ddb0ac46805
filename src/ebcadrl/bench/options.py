"""The bench's run-wide settings (``BenchOptions``) and the sections, precisions and batch sizes it knows."""

from __future__ import annotations

from dataclasses import dataclass

import torch

SECTIONS = ("sim", "lookahead", "train", "eval")
PRECISIONS = ("float32", "bfloat16")
DEFAULT_BATCHES = {"sim": (1, 16, 256, 1024), "lookahead": (1, 16, 256)}
QUICK_BATCHES = {"sim": (1, 16), "lookahead": (1, 4)}


@dataclass
class BenchOptions:
    """Run-wide settings (see ``build_parser`` for their meaning and defaults)."""

    device: torch.device
    threads: int
    quick: bool
    batches: tuple[int, ...] | None  # None: each section's default
    target_s: float  # seconds per timed repeat
    repeats: int
    warmup: int  # untimed calls before calibration
    precision: str  # acting precision of the train and eval sections
    update_precision: str  # precision of the SGD updates in the train section (algo.precision)
    train_envs: tuple[int, ...]
    train_seconds: float  # RL budget per entry of train_envs
    replay_fill: int  # transitions in the replay buffer while timing updates
    eval_envs: tuple[int, ...]
    eval_rounds: int  # episodes per env row in eval
    weights: str | None  # value-network checkpoint of the train and eval sections (None: random init)
    epsilon: float | None = None  # the training loop's fixed exploration rate (None: the schedule's start)
    schedule: int = 0  # train: ≥ 2 runs the loop at that many ε along the schedule (schedule_epsilons)
    compile: bool = False  # also time the compiled variants (ORCA, frozen network; train: updates, acting)
    budget_s: float | None = None  # seconds for the whole command (None: no limit; bench.budget)
    deadline: float | None = None  # time.perf_counter() by which the running section must end

    def section_batches(self, section: str) -> tuple[int, ...]:
        """Batch sizes of ``section``: ``--batches`` or the section's (quick) default."""
        if self.batches is not None:
            return self.batches
        return (QUICK_BATCHES if self.quick else DEFAULT_BATCHES)[section]
