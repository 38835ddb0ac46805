"""Imitation phase: ORCA-robot demonstrations labelled with Monte-Carlo returns, then regression."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from tqdm.auto import tqdm

from ebcadrl.metrics import EpisodeTracker
from ebcadrl.objectives.v_learning import VLearningLoss, discounted_returns, next_key
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.training.episodes import run_episodes
from ebcadrl.training.transitions import transitions_from_step


def collect_demonstrations(
    env: CrowdNavEnv,
    demonstrator: Callable[[TensorDictBase], TensorDictBase],
    num_episodes: int,
    *,
    keys: VLearningLoss._AcceptedKeys,
    entity_type: bool,
    discount: float,
    progress: bool = True,
) -> tuple[TensorDict, list]:
    """Play ``num_episodes`` scenes with the demonstrator; return their transitions ``[M]`` laid out
    under ``keys`` (the loss's ``tensor_keys``) and labelled with ``value_target [M, 1]`` =
    Σ_{t≥i} γ̄^(t−i)·r_t (``discount`` = γ̄), and the episode records."""
    steps: list[TensorDict] = []
    playing: list[torch.Tensor] = []  # per step, the rows still playing a requested scene [B]
    tracker = EpisodeTracker(env.batch_size[0], time_step=env.time_step, discount=discount, device=env.device)
    records: list = []

    def on_step(td: TensorDictBase, active: torch.Tensor) -> None:
        steps.append(transitions_from_step(td, entity_type, keys))
        playing.append(active)
        records.extend(tracker.update(td["next"], td["robot", "position"], active=active))

    run_episodes(env, demonstrator, num_episodes, on_step, desc="demonstrations", progress=progress)
    rollout = torch.stack(steps, dim=1)  # [B, T]
    done = rollout.get(next_key(keys.done)).squeeze(-1)
    returns = discounted_returns(rollout.get(next_key(keys.reward)).squeeze(-1), done, discount)
    rollout.set(keys.value_target, returns.unsqueeze(-1))
    # Rows past the requested scenes play extra episodes whose (possibly unfinished) returns are dropped.
    return rollout[torch.stack(playing, dim=1)], records


def fit_value_network(
    network: nn.Module,
    data: TensorDictBase,
    *,
    keys: VLearningLoss._AcceptedKeys,
    epochs: int,
    lr: float,
    momentum: float,
    batch_size: int,
    progress: bool = True,
    generator: torch.Generator | None = None,
    precision: str = "float32",
) -> list[float]:
    """Regress ``V(features, present)`` on ``value_target`` (MSE, SGD with momentum; the entries of
    ``data [M]`` under ``keys``, the loss's ``tensor_keys``) for ``epochs`` shuffled passes, forward in
    ``precision`` (``bfloat16``: autocast, the weights stay float32, as ``algo.precision`` runs the RL
    updates); returns each epoch's mean loss."""
    optimizer = torch.optim.SGD(network.parameters(), lr=lr, momentum=momentum)
    n = data.batch_size[0]
    losses = []
    bar = tqdm(range(epochs), desc="imitation fit", disable=not progress, leave=False, unit="epoch")
    for _ in bar:
        order = torch.randperm(n, generator=generator, device="cpu").to(data.device)
        total = 0.0
        for start in range(0, n, batch_size):
            batch = data[order[start : start + batch_size]]
            features = batch.get(keys.features)
            with torch.autocast(features.device.type, dtype=torch.bfloat16, enabled=precision == "bfloat16"):
                value = network(features, batch.get(keys.present))
            loss = nn.functional.mse_loss(value.float(), batch.get(keys.value_target))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * batch.batch_size[0]
        losses.append(total / max(n, 1))
        bar.set_postfix(loss=f"{losses[-1]:.4f}")
    return losses
