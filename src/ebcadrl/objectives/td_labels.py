"""The labels ``VLearningLoss`` regresses on, as TorchRL value estimators (``ValueEstimators.TD0``,
``ValueEstimators.TDLambda``; ``VLearningLoss.make_value_estimator`` picks one).

Both read the next state, ``("next", reward)``, ``("next", terminated)`` and, with
``timeouts="terminal"``, ``("next", truncated)``, and value s' with the value network (a
``TensorDictModule``) under the parameters they are given: the loss passes its target parameters.
They differ from TorchRL's ``TD0Estimator`` / ``TDLambdaEstimator`` where the V-learning labels need it:

* ``stop`` is ``terminated``, or ``terminated | truncated`` with ``timeouts="terminal"`` (see
  ``objectives.v_learning``), and V̂(s') is *selected* away where it stops, not multiplied by 0: V̂ of
  a terminal state may be anything, even non-finite;
* γ̄ stays a Python float, so a label comes in V̂'s dtype (bfloat16 under autocast) instead of being
  promoted by a float32 ``gamma`` buffer. Neither estimator holds a buffer, so the loss's
  ``state_dict`` is the same with either.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives.value import ValueEstimatorBase
from torchrl.objectives.value.functional import vec_td_lambda_return_estimate

TIMEOUT_LABELS = ("terminal", "bootstrap")


@dataclass
class LabelKeys:
    """The TensorDict keys of the labels (``set_keys``; ``VLearningLoss``'s keys extend them).

    Attributes:
        value_target: the label ``[..., 1]``, what ``forward`` writes.
        value: V ``[..., 1]``, what the value network's ``TensorDictModule`` writes.
        reward: per-step reward ``[..., 1]``, read as ``("next", reward)``.
        done: ``[..., 1]`` bool, an episode's last step, read as ``("next", done)`` by the TD(λ) labels.
        terminated: ``[..., 1]`` bool, read as ``("next", terminated)``.
        truncated: ``[..., 1]`` bool (a timeout), read as ``("next", truncated)`` with
            ``timeouts="terminal"``.
    """

    value_target: NestedKey = "value_target"
    value: NestedKey = "state_value"
    reward: NestedKey = "reward"
    done: NestedKey = "done"
    terminated: NestedKey = "terminated"
    truncated: NestedKey = "truncated"


class _BootstrappedLabels(ValueEstimatorBase):
    """What both estimators share: the keys, and ``(reward, stop, V̂(s'))`` of a batch."""

    _AcceptedKeys = LabelKeys
    default_keys = LabelKeys

    def __init__(
        self, *, gamma: float, value_network: TensorDictModule, timeouts: str = "terminal", **kwargs
    ) -> None:
        if timeouts not in TIMEOUT_LABELS:
            raise ValueError(f"timeouts must be one of {TIMEOUT_LABELS}, got {timeouts!r}")
        super().__init__(value_network=value_network, **kwargs)
        self.gamma = float(gamma)
        self.timeouts = timeouts

    @property
    def out_keys(self) -> list[NestedKey]:
        return [self.tensor_keys.value_target]

    def forward(self, tensordict: TensorDictBase, *, params=None, target_params=None) -> TensorDictBase:
        """Write ``value_target`` (``value_estimate``'s labels) into ``tensordict`` and return it."""
        tensordict.set(self.tensor_keys.value_target, self.value_estimate(tensordict, target_params))
        return tensordict

    def _bootstrap(
        self, tensordict: TensorDictBase, target_params: TensorDictBase | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(reward, stop, V̂(s'))`` ``[..., 1]`` each, V̂ without grad under ``target_params`` and 0
        where ``stop``."""
        k = self.tensor_keys
        following = tensordict.get("next")
        reward = following.get(k.reward)
        stop = following.get(k.terminated).bool()
        if self.timeouts == "terminal":
            stop = stop | following.get(k.truncated).bool()
        state = following.select(*self.value_network.in_keys)  # the network writes its value there
        with torch.no_grad():
            if target_params is None:
                next_value = self.value_network(state).get(k.value)
            else:
                with target_params.to_module(self.value_network, preserve_module_state=False):
                    next_value = self.value_network(state).get(k.value)
        if next_value.shape != reward.shape or stop.shape != reward.shape:
            raise ValueError(
                f"V(s') {tuple(next_value.shape)}, reward {tuple(reward.shape)} and terminated "
                f"{tuple(stop.shape)} must have one shape [..., 1]"
            )
        return reward, stop, next_value.masked_fill(stop, 0.0)

    def _one_step(self, tensordict: TensorDictBase, target_params: TensorDictBase | None) -> torch.Tensor:
        reward, _, next_value = self._bootstrap(tensordict, target_params)
        return (reward + self.gamma * next_value).to(next_value.dtype)


class TD0Labels(_BootstrappedLabels):
    """One-step TD labels ``y = r + γ̄·V̂(s')·(1 − stop)`` ``[..., 1]`` of transitions of any batch shape.

    Args:
        gamma: the per-step discount γ̄.
        value_network: ``TensorDictModule`` writing V ``[..., 1]`` under the ``value`` key.
        timeouts: ``"terminal"`` (a timeout stops: its label is its reward) or ``"bootstrap"``.
    """

    def value_estimate(self, tensordict: TensorDictBase, target_params: TensorDictBase | None = None,
                       **kwargs) -> torch.Tensor:
        """The labels ``[..., 1]``, no grad, V̂ under ``target_params`` (the module's own if None)."""
        return self._one_step(tensordict, target_params)


class TDLambdaLabels(_BootstrappedLabels):
    """TD(λ) labels of whole episodes' transitions ``[T]`` in time order:
    ``y_t = r_t + γ̄·[(1 − λ)·V̂(s_{t+1}) + λ·y_{t+1}]`` within an episode and ``y_t = r_t + γ̄·V̂(s_{t+1})·(1 −
    stop)`` at its last step (``("next", done)`` marks it). λ = 0 gives ``TD0Labels``' labels, λ = 1 the
    Monte-Carlo return (bootstrapped at a timeout with ``timeouts="bootstrap"``).

    Args: as ``TD0Labels``, and ``lmbda`` λ in [0, 1].
    """

    def __init__(self, *, lmbda: float, **kwargs) -> None:
        if not 0.0 <= float(lmbda) <= 1.0:
            raise ValueError(f"lmbda must be in [0, 1], got {lmbda}")
        super().__init__(**kwargs)
        self.lmbda = float(lmbda)

    def value_estimate(self, tensordict: TensorDictBase, target_params: TensorDictBase | None = None,
                       **kwargs) -> torch.Tensor:
        """The labels ``[T, 1]``, no grad, V̂ under ``target_params`` (the module's own if None)."""
        if tensordict.batch_dims != 1:
            raise ValueError(f"TD(λ) labels take transitions [T], got {tuple(tensordict.batch_size)}")
        done = tensordict.get(("next", self.tensor_keys.done)).bool()
        if not bool(done[-1]):
            raise ValueError("TD(λ) labels: the last transition must end an episode (('next', 'done'))")
        if self.lmbda == 0.0:  # TorchRL's vectorised estimate fails on λ = 0; it is the one-step label
            return self._one_step(tensordict, target_params)
        reward, stop, next_value = self._bootstrap(tensordict, target_params)
        labels = vec_td_lambda_return_estimate(
            self.gamma, self.lmbda, next_value[None], reward[None], done[None], terminated=stop[None]
        )
        return labels[0].to(next_value.dtype)
