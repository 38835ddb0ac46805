"""Play the first ``n`` scenes of an env's split to the end, batched, with a progress bar; greedily, with
their episode records and Table 1 summary (``evaluate_policy``: validation, test, ``ebcadrl.evaluate``)."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from ebcadrl.metrics import EpisodeRecord, EpisodeTracker, summarize
from ebcadrl.sim.env import CrowdNavEnv

StepCallback = Callable[[TensorDictBase, torch.Tensor], None]


def run_episodes(
    env: EnvBase,
    policy: Callable[[TensorDictBase], TensorDictBase],
    num_episodes: int,
    on_step: StepCallback,
    *,
    desc: str | None = None,
    progress: bool = True,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
) -> int:
    """Run scenes ``0 … num_episodes − 1`` of ``env``'s split to their ends; returns the env steps taken.

    Every row of the batched env plays scene after scene (each reset takes the next scene id), so the
    scenes played — and, for a deterministic policy, their episodes — do not depend on the batch size.
    After every step ``on_step(td, active)`` gets the stepped TensorDict (root: observation and
    action; ``"next"``: next observation, reward, done, info) and ``active`` ``[B]`` bool, the rows
    playing one of the requested scenes (rows already past them are still simulated, then ignored).
    """
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    env.next_scene_id = 0
    td = env.reset()
    finished, steps = 0, 0
    bar = tqdm(total=num_episodes, desc=desc, disable=not progress, leave=False, unit="ep")
    with set_exploration_type(exploration), torch.no_grad():
        while finished < num_episodes:
            td = policy(td)
            td, next_root = env.step_and_maybe_reset(td)
            active = td["info", "scene_id"] < num_episodes
            on_step(td, active)
            done_now = int((td["next", "done"].squeeze(-1) & active).sum())
            finished += done_now
            steps += td.batch_size.numel()
            bar.update(done_now)
            td = next_root
    bar.close()
    return steps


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
