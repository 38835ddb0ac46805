"""Greedy evaluation of a policy on the fixed scenes of a split: episode records and the summary."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from tensordict import TensorDictBase

from ebcadrl.metrics import EpisodeRecord, EpisodeTracker, summarize
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.training.episodes import run_episodes


def evaluate_policy(
    env: CrowdNavEnv,
    policy: Callable[[TensorDictBase], TensorDictBase],
    num_episodes: int,
    *,
    discount: float,
    ws_weights: Mapping[str, float] | None = None,
    progress: bool = True,
    desc: str = "eval",
) -> tuple[list[EpisodeRecord], dict[str, float]]:
    """Play scenes ``0 … num_episodes − 1`` of ``env``'s split; return the records (scene order) and
    ``summarize``'s metrics, plus ``env_steps`` (all simulated steps, inactive rows included)."""
    tracker = EpisodeTracker(
        env.batch_size[0],
        time_step=env.time_step,
        discount=discount,
        danger_distance=env.cfg.danger_distance,
        device=env.device,
    )
    records: list[EpisodeRecord] = []

    def on_step(td: TensorDictBase, active) -> None:
        records.extend(tracker.update(td["next"], td["robot", "position"], active=active))

    steps = run_episodes(env, policy, num_episodes, on_step, desc=desc, progress=progress)
    records.sort(key=lambda r: r.scene_id)
    summary = summarize(records, ws_weights)
    summary["env_steps"] = float(steps)
    return records, summary
