"""Deep V-learning loss (paper section 3.3, Algorithms 1–2) and the Monte-Carlo labels for imitation.

The value network is any ``nn.Module`` ``V(features [..., N, F], present [..., N] bool) → [..., 1]``.
A stored transition is a TensorDict with the state s_t (``features``, ``present``), the next state
s_{t+1} under ``"next"``, the per-step reward ``("next", "reward") [..., 1]`` and
``("next", "terminated")`` and ``("next", "truncated")`` ``[..., 1]`` bool; with store-time labels also
``value_target [..., 1]``.

TD label (one step, target network V̂, per-step discount γ̄ = γ^(Δt·v_pref))::

    y = r + γ̄ · V̂(s') · (1 − stop)

``stop`` is ``terminated`` (a collision or the goal), and also ``truncated`` (a timeout) with
``timeouts="terminal"``, the default: the paper's reward pays R_prox *as the timeout's final payoff*,
so bootstrapping it too counts the goal's proximity twice (the authors' network, Bellman-consistent
elsewhere in our simulator to |δ| < 0.01, gets timeout labels 0.75 above its values that way:
``experiments/recipe/``), and the release and CrowdNav label every episode's last step ``y = r``.
``timeouts="bootstrap"`` is the textbook treatment of a time limit that is not part of the task.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives import HardUpdate, LossModule
from torchrl.objectives.utils import distance_loss
from torchrl.objectives.value.functional import vec_td_lambda_return_estimate

LABEL_MODES = ("store", "sample")
LOSS_FUNCTIONS = ("l2", "smooth_l1")
TIMEOUT_LABELS = ("terminal", "bootstrap")


def step_discount(gamma: float, time_step: float, v_pref: float) -> float:
    """Per-step discount γ̄ = γ^(Δt·v_pref): ``gamma`` per second of travel at ``v_pref`` [m/s],
    ``time_step`` Δt [s]. Returns a float in (0, 1]."""
    return float(gamma) ** (float(time_step) * float(v_pref))


def discounted_returns(reward: torch.Tensor, done: torch.Tensor, gamma_bar: float) -> torch.Tensor:
    """Monte-Carlo returns ``G_i = Σ_{t≥i, same episode} γ̄^(t−i)·r_t`` along the last dim.

    Args:
        reward: ``[..., T]`` per-step rewards, time last. Several episodes may follow each other in
            one row.
        done: ``[..., T]`` bool, True at the last step of an episode (terminated or truncated): the
            return restarts after it. A row's unfinished tail is summed up to the end of the row.
        gamma_bar: per-step discount γ̄.

    Returns:
        ``[..., T]`` returns, same dtype and device as ``reward``.
    """
    if reward.shape != done.shape:
        raise ValueError(f"reward {tuple(reward.shape)} and done {tuple(done.shape)} must have one shape")
    if reward.ndim == 0:
        raise ValueError("reward needs a time dimension")
    # One reverse sweep over time, vectorised over the leading dims: O(T) steps, exact, O(B·T) memory
    # (a closed form through γ̄^(−t) overflows for long rows).
    keep = (~done.bool()).to(reward.dtype)
    out = torch.empty_like(reward)
    running = torch.zeros_like(reward[..., 0])
    for t in range(reward.shape[-1] - 1, -1, -1):
        running = reward[..., t] + gamma_bar * running * keep[..., t]
        out[..., t] = running
    return out


def monte_carlo_returns(rewards: torch.Tensor, gamma_bar: float) -> torch.Tensor:
    """Returns ``G_i = Σ_{t≥i} γ̄^(t−i)·r_t`` of one episode per row: ``rewards [..., T] → [..., T]``.
    These are the imitation-learning labels of every visited state."""
    return discounted_returns(rewards, torch.zeros_like(rewards, dtype=torch.bool), gamma_bar)


def target_updater(loss: LossModule, every: int) -> HardUpdate:
    """A ``HardUpdate`` that copies online → target params on every ``every``-th ``step()`` call.

    TorchRL's ``HardUpdate(loss, value_network_update_interval=K)`` copies on every (K+1)-th call
    (its counter runs 0..K), so this passes ``K = every − 1``.
    """
    if int(every) < 1:
        raise ValueError(f"every must be a positive int, got {every}")
    return HardUpdate(loss, value_network_update_interval=int(every) - 1)


def _next(key: NestedKey) -> tuple[str, ...]:
    """``key`` under ``"next"``, flat: ``("a", "b") → ("next", "a", "b")``."""
    return unravel_key(("next", key))


class VLearningLoss(LossModule):
    """Regression of V(s_t) on TD labels, with a target network for the labels.

    Args:
        value_network: ``V(features [..., N, F], present [..., N]) → [..., 1]``. Its parameters are
            the online parameters (shared storage: training the loss trains this module); a detached
            copy is kept as the target network, refreshed by a target updater (``target_updater`` or
            TorchRL's ``HardUpdate`` / ``SoftUpdate``).
        gamma_bar: per-step discount γ̄ = γ^(Δt·v_pref), see ``step_discount``.
        labels: ``"store"``: the batch carries ``value_target``, computed by ``td_targets`` when the
            transitions were stored (the paper's Algorithm 2); ``"sample"``: computed at sampling time
            from the current target network and written into the input TensorDict.
        loss_function: ``"l2"`` (MSE, the paper) or ``"smooth_l1"``.
        timeouts: ``"terminal"`` (a timeout's label is its reward, see the module docstring) or
            ``"bootstrap"`` (a timeout bootstraps like any unfinished step).
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"`` for ``loss_value``.

    ``forward(td)`` returns a TensorDict with ``loss_value`` (scalar for mean/sum, to backprop) and
    detached diagnostics ``td_error`` (mean |V − y|), ``value`` (mean V), ``target`` (mean y). It
    also writes the per-sample |V − y| ``[..., 1]`` into the input under the ``priority`` key, for
    prioritized replay.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable TensorDict keys (``set_keys``); next-state entries are read under ``"next"``.

        Attributes:
            features: entity rows ``[..., N, F]`` of s_t, and of s_{t+1} under ``"next"``.
            present: ``[..., N]`` bool presence mask of those rows.
            reward: per-step reward ``[..., 1]``, read as ``("next", reward)``.
            terminated: ``[..., 1]`` bool, read as ``("next", terminated)``.
            truncated: ``[..., 1]`` bool (a timeout), read as ``("next", truncated)`` with
                ``timeouts="terminal"``.
            done: ``[..., 1]`` bool, the episode's last step, read as ``("next", done)`` by
                ``td_lambda_targets``.
            value_target: TD label ``[..., 1]`` (read in "store" mode, written in "sample" mode).
            priority: per-sample |V − y| ``[..., 1]``, written to the input.
        """

        features: NestedKey = "features"
        present: NestedKey = "present"
        reward: NestedKey = "reward"
        terminated: NestedKey = "terminated"
        truncated: NestedKey = "truncated"
        done: NestedKey = "done"
        value_target: NestedKey = "value_target"
        priority: NestedKey = "td_error"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_value", "td_error", "value", "target"]

    value_network: nn.Module
    value_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        value_network: nn.Module,
        gamma_bar: float,
        labels: str = "store",
        loss_function: str = "l2",
        reduction: str = "mean",
        timeouts: str = "terminal",
    ) -> None:
        if labels not in LABEL_MODES:
            raise ValueError(f"labels must be one of {LABEL_MODES}, got {labels!r}")
        if loss_function not in LOSS_FUNCTIONS:
            raise ValueError(f"loss_function must be one of {LOSS_FUNCTIONS}, got {loss_function!r}")
        if timeouts not in TIMEOUT_LABELS:
            raise ValueError(f"timeouts must be one of {TIMEOUT_LABELS}, got {timeouts!r}")
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")
        if not 0.0 < float(gamma_bar) <= 1.0:
            raise ValueError(f"gamma_bar must be in (0, 1], got {gamma_bar}")
        super().__init__()
        self._in_keys = None
        self.gamma_bar = float(gamma_bar)
        self.labels = labels
        self.loss_function = loss_function
        self.reduction = reduction
        self.timeouts = timeouts
        self.convert_to_functional(value_network, "value_network", create_target_params=True)

    def _set_in_keys(self) -> None:
        k = self.tensor_keys
        keys = [k.features, k.present]
        if self.labels == "store":
            keys.append(k.value_target)
        else:
            keys += [_next(k.features), _next(k.present), _next(k.reward), _next(k.terminated)]
            if self.timeouts == "terminal":
                keys.append(_next(k.truncated))
        self._in_keys = keys

    @property
    def in_keys(self) -> list[NestedKey]:
        """Entries ``forward`` reads: the state, plus ``value_target`` ("store") or the next state,
        reward and terminated flag ("sample")."""
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    def _value(self, params: TensorDictParams, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        # preserve_module_state=False: the default re-wraps the target buffers as trainable
        # Parameters, and writes those back into the target TensorDictParams.
        with params.to_module(self.value_network, preserve_module_state=False):
            return self.value_network(features, present)

    def _bootstrap(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(reward, stop, V̂(s'))`` ``[..., 1]`` each, no grad: V̂ from the TARGET parameters, set to 0
        where ``stop`` (``terminated``, or ``truncated`` too with ``timeouts="terminal"``)."""
        k = self.tensor_keys
        reward = tensordict.get(_next(k.reward))
        stop = tensordict.get(_next(k.terminated)).bool()
        if self.timeouts == "terminal":
            stop = stop | tensordict.get(_next(k.truncated)).bool()
        with torch.no_grad():
            next_value = self._value(
                self.target_value_network_params,
                tensordict.get(_next(k.features)),
                tensordict.get(_next(k.present)),
            )
        if next_value.shape != reward.shape or stop.shape != reward.shape:
            raise ValueError(
                f"V(s') {tuple(next_value.shape)}, reward {tuple(reward.shape)} and terminated "
                f"{tuple(stop.shape)} must have one shape [..., 1]"
            )
        # Select rather than multiply: V̂ of a terminal state may be anything, even non-finite.
        return reward, stop, next_value.masked_fill(stop, 0.0)

    def td_targets(self, tensordict: TensorDictBase) -> torch.Tensor:
        """TD labels ``y = r + γ̄·V̂_target(s')·(1 − stop)`` ``[..., 1]``, no grad, from the TARGET
        parameters. Reads the next state, ``("next", reward)``, ``("next", terminated)`` and, with
        ``timeouts="terminal"``, ``("next", truncated)`` (``stop`` = either)."""
        reward, _, next_value = self._bootstrap(tensordict)
        return (reward + self.gamma_bar * next_value).to(next_value.dtype)

    def td_lambda_targets(self, episodes: TensorDictBase, lmbda: float) -> torch.Tensor:
        """TD(λ) labels ``[T, 1]`` of whole episodes' transitions ``[T]`` in time order, no grad, from
        the TARGET parameters: ``y_t = r_t + γ̄·[(1 − λ)·V̂(s_{t+1}) + λ·y_{t+1}]`` within an episode and
        ``y_t = r_t + γ̄·V̂(s_{t+1})·(1 − stop)`` at its last step (``("next", done)`` marks it; ``stop``
        as in ``td_targets``). λ = 0 gives ``td_targets``' labels, λ = 1 the Monte-Carlo return
        (bootstrapped at a timeout with ``timeouts="bootstrap"``)."""
        if not 0.0 <= float(lmbda) <= 1.0:
            raise ValueError(f"lmbda must be in [0, 1], got {lmbda}")
        if episodes.batch_dims != 1:
            raise ValueError(f"td_lambda_targets takes transitions [T], got {tuple(episodes.batch_size)}")
        done = episodes.get(_next(self.tensor_keys.done)).bool()
        if not bool(done[-1]):
            raise ValueError("td_lambda_targets: the last transition must end an episode (('next', 'done'))")
        if float(lmbda) == 0.0:  # TorchRL's vectorised estimate fails on λ = 0; it is the one-step label
            return self.td_targets(episodes)
        reward, stop, next_value = self._bootstrap(episodes)
        labels = vec_td_lambda_return_estimate(
            self.gamma_bar, float(lmbda), next_value[None], reward[None], done[None], terminated=stop[None]
        )
        return labels[0].to(next_value.dtype)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Loss on a batch of transitions ``[...]``; see the class docstring for the outputs."""
        k = self.tensor_keys
        value = self._value(self.value_network_params, tensordict.get(k.features), tensordict.get(k.present))
        if self.labels == "sample":
            target = self.td_targets(tensordict)
            tensordict.set(k.value_target, target)
        else:
            target = tensordict.get(k.value_target, default=None)
            if target is None:
                raise KeyError(
                    f"labels='store' needs {k.value_target!r} in the batch: label transitions with "
                    "VLearningLoss.td_targets when storing them, or use labels='sample'"
                )
            target = target.detach().to(value.dtype)
        if value.shape != target.shape:
            raise ValueError(f"V(s) {tuple(value.shape)} and target {tuple(target.shape)} differ in shape")

        loss = distance_loss(value, target, self.loss_function)
        loss = self._reduce_loss(loss, tensordict, reduction=self.reduction)
        value = value.detach()
        error = (value - target).abs()
        tensordict.set(k.priority, error)
        return TensorDict(
            {"loss_value": loss, "td_error": error.mean(), "value": value.mean(), "target": target.mean()},
            batch_size=[],
        )
