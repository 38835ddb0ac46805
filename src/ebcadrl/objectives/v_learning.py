"""Deep V-learning loss (paper section 3.3, Algorithms 1–2) and the Monte-Carlo labels for imitation.

The value network is any ``nn.Module`` ``V(features [..., N, F], present [..., N] bool) → [..., 1]``;
the loss runs it as a ``TensorDictModule``. A stored transition is a TensorDict with the state s_t
(``features``, ``present``), the next state s_{t+1} under ``"next"``, the per-step reward
``("next", "reward") [..., 1]`` and ``("next", "terminated")``, ``("next", "truncated")`` and
``("next", "done")`` ``[..., 1]`` bool; with store-time labels also ``value_target [..., 1]``. Those are
the default names: ``make_transitions`` lays a transition out under the loss's ``tensor_keys``, so
``set_keys`` renames reach whatever builds them.

TD label (one step, target network V̂, per-step discount γ̄ = γ^(Δt·v_pref))::

    y = r + γ̄ · V̂(s') · (1 − stop)

``stop`` is ``terminated`` (a collision or the goal), and also ``truncated`` (a timeout) with
``timeouts="terminal"``, the default: the paper's reward pays R_prox *as the timeout's final payoff*,
so bootstrapping it too counts the goal's proximity twice (the authors' network, Bellman-consistent
elsewhere in our simulator to |δ| < 0.01, gets timeout labels 0.75 above its values that way:
``experiments/recipe/``), and the release and CrowdNav label every episode's last step ``y = r``.
``timeouts="bootstrap"`` is the textbook treatment of a time limit that is not part of the task.
The labels come from the loss's value estimator (``make_value_estimator``: TD(0), or TD(λ) over whole
episodes; ``objectives.td_labels``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives import HardUpdate, LossModule, ValueEstimators
from torchrl.objectives.utils import distance_loss

from ebcadrl.objectives.td_labels import LabelKeys, TD0Labels, TDLambdaLabels

LABEL_MODES = ("store", "sample")
LOSS_FUNCTIONS = ("l2", "smooth_l1")
LABEL_ESTIMATORS = {ValueEstimators.TD0: TD0Labels, ValueEstimators.TDLambda: TDLambdaLabels}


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


def target_updater(loss: LossModule, every: int) -> HardUpdate:
    """A ``HardUpdate`` that copies online → target params on every ``every``-th ``step()`` call.

    TorchRL's ``HardUpdate(loss, value_network_update_interval=K)`` copies on every (K+1)-th call
    (its counter runs 0..K), so this passes ``K = every − 1``.
    """
    if int(every) < 1:
        raise ValueError(f"every must be a positive int, got {every}")
    return HardUpdate(loss, value_network_update_interval=int(every) - 1)


class _ValueModule(TensorDictModule):
    """A ``TensorDictModule`` that sets its outputs into the TensorDict as they are: tensordict 0.14's
    own writer passes each through ``TensorDict.from_any``, which searches the import path for pandas
    on every call, files stat-ed and all."""

    def _write_to_tensordict(self, tensordict, tensors, tensordict_out=None, out_keys=None):
        out = tensordict if tensordict_out is None else tensordict_out
        for key, tensor in zip(self.out_keys_source if out_keys is None else out_keys, tensors, strict=True):
            out.set(key, tensor)
        return out


def next_key(key: NestedKey) -> tuple[str, ...]:
    """``key`` under ``"next"``, flat: ``("a", "b") → ("next", "a", "b")``."""
    return unravel_key(("next", key))


class VLearningLoss(LossModule):
    """Regression of V(s_t) on TD labels, with a target network for the labels.

    Args:
        value_network: ``V(features [..., N, F], present [..., N]) → [..., 1]``. Its parameters are
            the online parameters (shared storage: training the loss trains this module); a detached
            copy is kept as the target network, refreshed by a target updater (``target_updater`` or
            TorchRL's ``HardUpdate`` / ``SoftUpdate``). The loss runs it as a ``TensorDictModule``
            reading ``features``/``present`` and writing ``value``.
        gamma_bar: per-step discount γ̄ = γ^(Δt·v_pref), see ``step_discount``.
        labels: ``"store"``: the batch carries ``value_target``, computed by ``value_targets`` when the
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
    class _AcceptedKeys(LabelKeys):
        """Configurable TensorDict keys (``set_keys``): the labels' (``LabelKeys``: ``value_target``,
        read in "store" mode and written in "sample" mode, ``value``, ``reward``, ``done``,
        ``terminated``, ``truncated``) and these; next-state entries are read under ``"next"``.

        Attributes:
            features: entity rows ``[..., N, F]`` of s_t, and of s_{t+1} under ``"next"``.
            present: ``[..., N]`` bool presence mask of those rows.
            priority: per-sample |V − y| ``[..., 1]``, written to the input.
        """

        features: NestedKey = "features"
        present: NestedKey = "present"
        priority: NestedKey = "td_error"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    default_value_estimator = ValueEstimators.TD0
    out_keys = ["loss_value", "td_error", "value", "target"]

    value_network: TensorDictModule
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
        k = self.tensor_keys
        module = _ValueModule(value_network, in_keys=[k.features, k.present], out_keys=[k.value])
        self.convert_to_functional(module, "value_network", create_target_params=True)
        self.register_load_state_dict_pre_hook(_nest_unwrapped_parameters)
        self.make_value_estimator()

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams) -> VLearningLoss:
        """Choose the labels: ``ValueEstimators.TD0`` (the default, ``TD0Labels``) or
        ``ValueEstimators.TDLambda`` (``lmbda=λ``, ``TDLambdaLabels``: whole episodes, so store-time
        labels only). ``gamma`` defaults to ``gamma_bar``; the loss's ``timeouts`` and keys apply."""
        value_type = self.default_value_estimator if value_type is None else value_type
        if value_type not in LABEL_ESTIMATORS:
            names = sorted(v.name for v in LABEL_ESTIMATORS)
            raise NotImplementedError(f"VLearningLoss labels by {names}, not {value_type}")
        if value_type is not ValueEstimators.TD0 and self.labels == "sample":
            raise ValueError(f"{value_type.name} labels whole episodes: they need labels='store'")
        hyperparams.setdefault("gamma", self.gamma_bar)
        estimator = LABEL_ESTIMATORS[value_type](
            value_network=self.value_network, timeouts=self.timeouts, **hyperparams
        )
        self._value_estimator, self.value_type = estimator, value_type
        self._forward_value_estimator_keys()
        return self

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        """After ``set_keys``: the value network, the estimator and ``in_keys`` read the new names."""
        k = self.tensor_keys
        self.value_network.in_keys = [k.features, k.present]
        self.value_network.out_keys = [k.value]
        if self._value_estimator is not None:
            self._value_estimator.set_keys(**{f.name: getattr(k, f.name) for f in fields(LabelKeys)})
        self._set_in_keys()

    def _set_in_keys(self) -> None:
        k = self.tensor_keys
        keys = [k.features, k.present]
        if self.labels == "store":
            keys.append(k.value_target)
        else:
            keys += [next_key(k.features), next_key(k.present), next_key(k.reward), next_key(k.terminated)]
            if self.timeouts == "terminal":
                keys.append(next_key(k.truncated))
        self._in_keys = keys

    @property
    def in_keys(self) -> list[NestedKey]:
        """Entries ``forward`` reads: the state, plus ``value_target`` ("store") or the next state,
        reward and terminated flag ("sample")."""
        if self._in_keys is None:
            self._set_in_keys()
        return self._in_keys

    def value_targets(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Labels ``[..., 1]`` of ``tensordict``'s transitions by the value estimator, no grad, from the
        TARGET parameters: TD(0) ``y = r + γ̄·V̂(s')·(1 − stop)`` by default (``stop`` is
        ``("next", terminated)``, or ``("next", truncated)`` too with ``timeouts="terminal"``)."""
        return self.value_estimator.value_estimate(tensordict, target_params=self.target_value_network_params)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Loss on a batch of transitions ``[...]``; see the class docstring for the outputs."""
        k = self.tensor_keys
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            # preserve_module_state=False: the default re-wraps the target buffers as trainable
            # Parameters, and writes those back into the target TensorDictParams.
            value = self.value_network(tensordict.select(k.features, k.present)).get(k.value)
        if self.labels == "sample":
            target = self.value_targets(tensordict)
            tensordict.set(k.value_target, target)
        else:
            target = tensordict.get(k.value_target, default=None)
            if target is None:
                raise KeyError(
                    f"labels='store' needs {k.value_target!r} in the batch: label transitions with "
                    "VLearningLoss.value_targets when storing them, or use labels='sample'"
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


def make_transitions(
    keys: VLearningLoss._AcceptedKeys,
    state: tuple[torch.Tensor, torch.Tensor],
    next_state: tuple[torch.Tensor, torch.Tensor],
    *,
    reward: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    done: torch.Tensor,
) -> TensorDict:
    """Transitions ``[...]`` laid out as a ``VLearningLoss`` with ``tensor_keys`` ``keys`` reads them:
    ``state`` = (features ``[..., N, F]``, present ``[..., N]``) of s_t, and under ``"next"``
    ``next_state``'s with ``reward``, ``terminated``, ``truncated`` and ``done`` ``[..., 1]``."""
    out = TensorDict(batch_size=reward.shape[:-1])
    for key, value in (
        (keys.features, state[0]),
        (keys.present, state[1]),
        (next_key(keys.features), next_state[0]),
        (next_key(keys.present), next_state[1]),
        (next_key(keys.reward), reward),
        (next_key(keys.terminated), terminated),
        (next_key(keys.truncated), truncated),
        (next_key(keys.done), done),
    ):
        out.set(key, value)
    return out


def _nest_unwrapped_parameters(loss: VLearningLoss, state_dict: dict, prefix: str, *_) -> None:
    """Load a state dict written before the loss wrapped its network in a ``TensorDictModule``: its
    ``value_network_params.<name>`` are ``value_network_params.module.<name>`` now (likewise the
    target's)."""
    for key in loss.value_network_params.keys(True, True):  # ("module", ...): below the wrapper
        for group in ("value_network_params", "target_value_network_params"):  # the same names
            new, old = (f"{prefix}{group}.{'.'.join(k)}" for k in (key, key[1:]))
            if new not in state_dict and old in state_dict:
                state_dict[new] = state_dict.pop(old)
