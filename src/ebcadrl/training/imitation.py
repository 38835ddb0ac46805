"""Imitation phase: ORCA-robot demonstrations labelled with Monte-Carlo returns, then regression."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from tqdm.auto import tqdm

from ebcadrl.metrics import EpisodeTracker
from ebcadrl.objectives.v_learning import discounted_returns
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.training.episodes import run_episodes
from ebcadrl.training.transitions import state_features


def transitions_from_step(td: TensorDictBase, entity_type: bool) -> TensorDict:
    """The learner's view of one batched env step ``td`` (batch ``[...]``): ``features``/``present``
    of s_t, and under ``"next"`` those of s_{t+1} with ``reward``, ``terminated``, ``truncated`` and
    ``done`` ``[..., 1]``."""
    features, present = state_features(td, entity_type)
    next_features, next_present = state_features(td["next"], entity_type)
    return TensorDict(
        {
            "features": features,
            "present": present,
            "next": {
                "features": next_features,
                "present": next_present,
                "reward": td["next", "reward"],
                "terminated": td["next", "terminated"],
                "truncated": td["next", "truncated"],
                "done": td["next", "done"],
            },
        },
        batch_size=td.batch_size,
    )


def collect_demonstrations(
    env: CrowdNavEnv,
    demonstrator: Callable[[TensorDictBase], TensorDictBase],
    num_episodes: int,
    *,
    entity_type: bool,
    discount: float,
    progress: bool = True,
) -> tuple[TensorDict, list]:
    """Play ``num_episodes`` scenes with the demonstrator; return their transitions ``[M]`` labelled
    with ``value_target [M, 1]`` = Σ_{t≥i} γ̄^(t−i)·r_t (``discount`` = γ̄), and the episode records."""
    steps: list[TensorDict] = []
    tracker = EpisodeTracker(env.batch_size[0], time_step=env.time_step, discount=discount, device=env.device)
    records: list = []

    def on_step(td: TensorDictBase, active: torch.Tensor) -> None:
        step = transitions_from_step(td, entity_type)
        step["done"] = td["next", "done"].squeeze(-1)
        step["active"] = active
        steps.append(step)
        records.extend(tracker.update(td["next"], td["robot", "position"], active=active))

    run_episodes(env, demonstrator, num_episodes, on_step, desc="demonstrations", progress=progress)
    rollout = torch.stack(steps, dim=1)  # [B, T]
    returns = discounted_returns(rollout["next", "reward"].squeeze(-1), rollout["done"], discount)
    rollout["value_target"] = returns.unsqueeze(-1)
    # Rows past the requested scenes play extra episodes whose (possibly unfinished) returns are dropped.
    data = rollout[rollout["active"]]
    del data["done"], data["active"]
    return data, records


def fit_value_network(
    network: nn.Module,
    data: TensorDictBase,
    *,
    epochs: int,
    lr: float,
    momentum: float,
    batch_size: int,
    progress: bool = True,
    generator: torch.Generator | None = None,
    precision: str = "float32",
) -> list[float]:
    """Regress ``V(features, present)`` on ``value_target`` (MSE, SGD with momentum) over ``data``
    ``[M]`` for ``epochs`` shuffled passes, forward in ``precision`` (``bfloat16``: autocast, the
    weights stay float32, as ``algo.precision`` runs the RL updates); returns each epoch's mean loss."""
    optimizer = torch.optim.SGD(network.parameters(), lr=lr, momentum=momentum)
    n = data.batch_size[0]
    losses = []
    bar = tqdm(range(epochs), desc="imitation fit", disable=not progress, leave=False, unit="epoch")
    for _ in bar:
        order = torch.randperm(n, generator=generator, device="cpu").to(data.device)
        total = 0.0
        for start in range(0, n, batch_size):
            batch = data[order[start : start + batch_size]]
            with torch.autocast(batch["features"].device.type, dtype=torch.bfloat16,
                                enabled=precision == "bfloat16"):
                value = network(batch["features"], batch["present"])
            loss = nn.functional.mse_loss(value.float(), batch["value_target"])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * batch.batch_size[0]
        losses.append(total / max(n, 1))
        bar.set_postfix(loss=f"{losses[-1]:.4f}")
    return losses
