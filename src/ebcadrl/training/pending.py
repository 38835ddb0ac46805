"""Episodes in flight: each env row's transitions, held until its episode ends.

Labels that look further than one step (TD(λ), ``algo.lmbda > 0``) need an episode's whole
trajectory, so its transitions enter the replay buffer when it ends, not as they are collected.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase


class PendingEpisodes:
    """The running episode of each of ``num_rows`` env rows, at most ``max_steps`` transitions each.

    ``add(step, done)`` takes one transition per row (a TensorDict ``[num_rows]``) and whether it ends
    the row's episode (``done``, ``num_rows`` bools in any shape), and returns the episodes that ended
    with it: their transitions ``[M]``, each episode contiguous and in time order, or ``None``.
    """

    def __init__(self, num_rows: int, max_steps: int) -> None:
        self.num_rows, self.max_steps = int(num_rows), int(max_steps)
        self.length = torch.zeros(self.num_rows, dtype=torch.long)
        self._data: TensorDict | None = None  # [num_rows, max_steps], allocated from the first step

    def add(self, step: TensorDictBase, done: torch.Tensor) -> TensorDict | None:
        if step.batch_size != torch.Size([self.num_rows]):
            raise ValueError(f"PendingEpisodes.add: expected a step [{self.num_rows}], got {step.batch_size}")
        if self._data is None:
            self._data = step.unsqueeze(1).expand(self.num_rows, self.max_steps).clone()
        if int(self.length.max()) >= self.max_steps:
            raise RuntimeError(f"an episode ran past {self.max_steps} steps without ending (env.time_limit?)")
        rows = torch.arange(self.num_rows)
        self._data[rows, self.length.to(self._data.device)] = step
        self.length += 1
        done = done.reshape(self.num_rows).cpu()
        if not bool(done.any()):
            return None
        ended = done.nonzero().squeeze(-1).tolist()
        episodes = torch.cat([self._data[b, : int(self.length[b])] for b in ended])
        self.length[done] = 0
        return episodes

    def state_dict(self) -> dict[str, Any]:
        """The held transitions, flat (``[Σ length]``, nested keys joined by ``.``), and the lengths."""
        state: dict[str, Any] = {"length": self.length.clone()}
        if self._data is not None:
            held = torch.cat([self._data[b, : int(n)] for b, n in enumerate(self.length.tolist())])
            state["transitions"] = held.flatten_keys(".").to_dict()
            # a copy: a view would save the whole [num_rows, max_steps] storage behind it
            state["template"] = self._data[0, :1].clone().flatten_keys(".").to_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.length = state["length"].clone().long()
        if "transitions" not in state:
            self._data = None
            return
        template = TensorDict(state["template"], [1]).unflatten_keys(".")
        self._data = template.expand(self.num_rows, self.max_steps).clone()
        held = TensorDict(state["transitions"], [int(self.length.sum())]).unflatten_keys(".")
        start = 0
        for b, n in enumerate(self.length.tolist()):
            self._data[b, :n] = held[start : start + n]
            start += n
