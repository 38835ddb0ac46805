"""VLearningLoss: TD labels (its value estimators, bit for bit against the labels computed before them),
target network, key remapping, old state dicts, Monte-Carlo returns, and convergence to the
closed-form values of a chain MDP in both label modes."""

from __future__ import annotations

import math
import time

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.objectives import HardUpdate, ValueEstimators
from torchrl.objectives.value.functional import vec_td_lambda_return_estimate

from ebcadrl.models.sarl import SARL
from ebcadrl.objectives.td_labels import TD0Labels, TDLambdaLabels
from ebcadrl.objectives.v_learning import (
    VLearningLoss,
    discounted_returns,
    make_transitions,
    step_discount,
    target_updater,
)


class PooledMLP(nn.Module):
    """Stand-in value network in the project's format: per-entity MLP, masked mean, linear head.
    ``(features [..., N, F], present [..., N]) → [..., 1]``; absent rows are ignored, even non-finite."""

    def __init__(self, in_dim: int, hidden: int | None = 32) -> None:
        super().__init__()
        self.phi = nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU()) if hidden else nn.Identity()
        self.head = nn.Linear(hidden or in_dim, 1)

    def forward(self, features: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        mask = present.unsqueeze(-1)
        rows = self.phi(torch.where(mask, features, 0.0))
        rows = torch.where(mask, rows, 0.0)
        pooled = rows.sum(-2) / mask.sum(-2).clamp_min(1).to(rows.dtype)
        return self.head(pooled)


def linear_net(weight: float, bias: float) -> PooledMLP:
    """V = weight · (mean of present scalar features) + bias."""
    net = PooledMLP(1, hidden=None)
    with torch.no_grad():
        net.head.weight.fill_(weight)
        net.head.bias.fill_(bias)
    return net


def scalar_state(x: list[float], present: list[bool]) -> tuple[torch.Tensor, torch.Tensor]:
    """States with one scalar entity row each, plus an absent junk row: ``[B, 2, 1]``, ``[B, 2]``."""
    b = len(x)
    features = torch.stack([torch.tensor(x), torch.full((b,), 123.0)], dim=-1).unsqueeze(-1)
    mask = torch.stack([torch.tensor(present), torch.zeros(b, dtype=torch.bool)], dim=-1)
    return features, mask


DEFAULT_KEYS = VLearningLoss.default_keys()


def transitions(x, x_next, reward, terminated, truncated=None, present_next=None, keys=DEFAULT_KEYS):
    b = len(x)
    terminated = torch.tensor(terminated).unsqueeze(-1)
    truncated = torch.tensor(truncated or [False] * b).unsqueeze(-1)
    return make_transitions(
        keys,
        scalar_state(x, [True] * b),
        scalar_state(x_next, present_next or [True] * b),
        reward=torch.tensor(reward).unsqueeze(-1),
        terminated=terminated,
        truncated=truncated,
        done=terminated | truncated,
    )


def test_step_discount():
    assert step_discount(0.9, 0.25, 1.0) == pytest.approx(0.9**0.25)
    assert step_discount(0.9, 0.25, 2.0) == pytest.approx(0.9**0.5)


@pytest.mark.parametrize("timeouts", ["terminal", "bootstrap"])
def test_td0_labels_terminated_vs_truncated_exact(timeouts):
    gamma_bar = step_discount(0.9, 0.25, 1.0)
    net = linear_net(1.0, 0.0)  # the target network is a copy of this: V̂(s') = x'
    loss = VLearningLoss(net, gamma_bar=gamma_bar, timeouts=timeouts)
    target_updater(loss, every=1000)
    with torch.no_grad():  # move the online network away: the labels must not see it
        net.head.weight.fill_(2.0)
        net.head.bias.fill_(5.0)
    td = transitions(
        x=[0.0, 0.0, 0.0, 0.0],
        x_next=[3.0, 2.0, math.inf, 7.0],
        reward=[0.5, -0.25, 1.0, -1.0],
        terminated=[False, False, True, True],
        truncated=[False, True, False, True],  # the last one: terminated on the time limit's step
    )
    y = loss.value_targets(td)
    assert y.shape == (4, 1)
    # a timeout (row 1) is labelled by its reward alone unless timeouts bootstrap
    timeout_label = -0.25 + gamma_bar * 2.0 if timeouts == "bootstrap" else -0.25
    expected = torch.tensor([[0.5 + gamma_bar * 3.0], [timeout_label], [1.0], [-1.0]])
    torch.testing.assert_close(y, expected, rtol=0, atol=1e-6)
    assert not y.requires_grad
    # any leading batch shape: [2, 2] transitions → [2, 2, 1] labels
    y2 = loss.value_targets(td.reshape(2, 2))
    torch.testing.assert_close(y2, expected.reshape(2, 2, 1), rtol=0, atol=1e-6)


def test_timeout_labels_read_truncated_only_when_terminal():
    net = linear_net(1.0, 0.0)
    assert ("next", "truncated") in VLearningLoss(net, 0.9, labels="sample").in_keys
    assert ("next", "truncated") not in VLearningLoss(net, 0.9, labels="sample", timeouts="bootstrap").in_keys
    with pytest.raises(ValueError, match="timeouts"):
        VLearningLoss(net, 0.9, timeouts="never")


def test_terminal_next_state_with_no_entities():
    loss = VLearningLoss(linear_net(1.0, 4.0), gamma_bar=0.5)
    target_updater(loss, every=10)
    td = transitions([0.0, 0.0], [1.0, 1.0], [0.0, 2.0], [False, True], present_next=[False, False])
    # nothing present: V̂(s') = bias = 4; bootstraps unless terminated
    torch.testing.assert_close(loss.value_targets(td), torch.tensor([[2.0], [2.0]]))


def test_loss_values_store_mode_exact():
    net = linear_net(1.0, 0.0)
    td = transitions([1.0, -2.0, 0.5], [0.0] * 3, [0.0] * 3, [False] * 3)
    td["value_target"] = torch.tensor([[0.0], [1.0], [0.25]])  # V(s) = x, errors 1, -3, 0.25
    for loss_function, expected in (
        ("l2", (1.0 + 9.0 + 0.0625) / 3),
        ("smooth_l1", (0.5 + 2.5 + 0.5 * 0.0625) / 3),
    ):
        loss = VLearningLoss(net, gamma_bar=0.9, labels="store", loss_function=loss_function)
        target_updater(loss, every=10)
        out = loss(td.clone())
        assert out["loss_value"].shape == ()
        assert out["loss_value"].item() == pytest.approx(expected)
        assert out["td_error"].item() == pytest.approx((1.0 + 3.0 + 0.25) / 3)
        assert out["value"].item() == pytest.approx(-0.5 / 3)
        assert out["target"].item() == pytest.approx(1.25 / 3)
        for key in ("td_error", "value", "target"):
            assert not out[key].requires_grad


def test_loss_gradients_reach_only_the_online_network():
    net = linear_net(1.0, 0.0)
    weight = net.head.weight
    loss = VLearningLoss(net, gamma_bar=0.9, labels="sample")
    target_updater(loss, every=10)
    td = transitions([1.0, 2.0], [2.0, 3.0], [0.0, 1.0], [False, True])
    out = loss(td)
    out["loss_value"].backward()
    # the caller's module keeps its own Parameter objects after the functional calls
    assert net.head.weight is weight and isinstance(weight, nn.Parameter)
    assert net.head.weight.grad is not None and net.head.weight.grad.abs().item() > 0
    for p in loss.target_value_network_params.values(True, True):
        assert p.grad is None and not p.requires_grad
    # "sample" mode writes the labels it used, and the per-sample priority
    torch.testing.assert_close(td["value_target"], torch.tensor([[0.9 * 2.0], [1.0]]))
    torch.testing.assert_close(td["td_error"], torch.tensor([[0.8], [1.0]]))
    assert set(loss.in_keys) >= {("next", "features"), ("next", "reward"), ("next", "terminated")}


def test_store_mode_requires_labels():
    loss = VLearningLoss(linear_net(1.0, 0.0), gamma_bar=0.9, labels="store")
    target_updater(loss, every=10)
    with pytest.raises(KeyError, match="value_target"):
        loss(transitions([1.0], [2.0], [0.0], [False]))


def test_bad_arguments():
    with pytest.raises(ValueError, match="labels"):
        VLearningLoss(linear_net(1.0, 0.0), gamma_bar=0.9, labels="online")
    with pytest.raises(ValueError, match="loss_function"):
        VLearningLoss(linear_net(1.0, 0.0), gamma_bar=0.9, loss_function="l3")
    with pytest.raises(ValueError, match="gamma_bar"):
        VLearningLoss(linear_net(1.0, 0.0), gamma_bar=1.5)


def test_set_keys_remapping():
    loss = VLearningLoss(linear_net(1.0, 0.0), gamma_bar=0.5, labels="sample")
    target_updater(loss, every=10)
    loss.set_keys(
        features=("obs", "rows"),
        present=("obs", "mask"),
        reward="rew",
        terminated="term",
        truncated="trunc",
        value="v",
        value_target="y",
        priority="prio",
    )
    assert ("next", "obs", "rows") in loss.in_keys and ("next", "rew") in loss.in_keys
    assert ("next", "trunc") in loss.in_keys
    assert ("next", "features") not in loss.in_keys
    td = transitions([1.0, 1.0], [2.0, 4.0], [1.0, 3.0], [False, True], keys=loss.tensor_keys)
    assert {("obs", "rows"), ("obs", "mask"), ("next", "obs", "rows"), ("next", "rew"), ("next", "term"),
            ("next", "trunc")} <= set(td.keys(include_nested=True, leaves_only=True))
    out = loss(td)
    torch.testing.assert_close(td["y"], torch.tensor([[2.0], [3.0]]))
    assert "value_target" not in td.keys() and "td_error" not in td.keys()
    torch.testing.assert_close(td["prio"], torch.tensor([[1.0], [2.0]]))
    assert out["loss_value"].item() == pytest.approx(2.5)
    with pytest.raises(ValueError):
        loss.set_keys(observation="obs")
    loss.set_keys(reward=None)  # None restores the default name
    assert loss.tensor_keys.reward == "reward"


def test_discounted_returns_two_episodes_in_a_row():
    g = 0.5
    reward = torch.tensor([[1.0, 0.0, 2.0, 3.0, 1.0], [0.0, 0.0, 0.0, 0.0, 4.0]])
    done = torch.tensor([[False, False, True, False, True], [False] * 5])
    # row 0: episode [1, 0, 2] → [1 + .5·1, 0 + .5·2, 2] = [1.5, 1, 2]; episode [3, 1] → [3.5, 1]
    # row 1: one unfinished episode: 4·.5^(4−i)
    expected = torch.tensor([[1.5, 1.0, 2.0, 3.5, 1.0], [0.25, 0.5, 1.0, 2.0, 4.0]])
    torch.testing.assert_close(discounted_returns(reward, done, g), expected)
    torch.testing.assert_close(discounted_returns(reward[0], done[0], g), expected[0])
    one_episode = discounted_returns(torch.ones(3), torch.zeros(3, dtype=torch.bool), 0.9)
    torch.testing.assert_close(one_episode, torch.tensor([2.71, 1.9, 1.0]))
    with pytest.raises(ValueError):
        discounted_returns(reward, done[:, :3], g)


def _copy_of(params) -> dict:
    return {k: v.detach().clone() for k, v in params.items(True, True)}


def _equal(a, b) -> bool:
    return all(torch.equal(a[k], b[k]) for k in a.keys())


def test_target_updater_copies_after_exactly_k_steps():
    k = 3
    net = PooledMLP(2, hidden=4)
    loss = VLearningLoss(net, gamma_bar=0.9)
    updater = target_updater(loss, every=k)
    online, target = loss.value_network_params, loss.target_value_network_params
    assert _equal(_copy_of(online), _copy_of(target))
    synced = _copy_of(target)
    for step in range(1, 3 * k + 1):
        with torch.no_grad():
            for p in net.parameters():
                p.add_(0.1)  # what an optimizer step does to the online network
        updater.step()
        if step % k == 0:
            assert _equal(_copy_of(target), _copy_of(online)), step
            synced = _copy_of(target)
        else:
            assert not _equal(_copy_of(target), _copy_of(online)), step
            assert _equal(_copy_of(target), synced), step


def test_torchrl_hard_update_interval_is_k_plus_one_calls():
    # Why target_updater subtracts one: HardUpdate(K) copies on the (K+1)-th step() call.
    net = PooledMLP(2, hidden=4)
    loss = VLearningLoss(net, gamma_bar=0.9)
    updater = HardUpdate(loss, value_network_update_interval=3)
    copied = []
    for _ in range(8):
        with torch.no_grad():
            net.head.bias.add_(1.0)
        updater.step()
        copied.append(torch.equal(loss.target_value_network_params["module", "head", "bias"], net.head.bias))
    assert copied == [False, False, False, True, False, False, False, True]


# --- chain MDP -------------------------------------------------------------------------------------
# States 0..M−1, deterministic moves to the right, reward R on leaving M−1, which terminates.
# V*(s) = γ̄^(M−1−s)·R. Episodes start anywhere and may time out first: a time limit that is not part
# of the task (no payoff, state without time), so timeouts bootstrap (``timeouts="bootstrap"``).
M, R, GAMMA_BAR, N_ROWS = 6, 1.0, 0.8, 3


def chain_states(s: torch.Tensor, terminal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """States ``s [B]`` as entity rows ``[B, N_ROWS, M]``: row 0 is one-hot(s), present unless terminal;
    the other rows are absent noise (a network that reads them cannot learn V*)."""
    b = s.shape[0]
    features = torch.randn(b, N_ROWS, M) * 10.0
    features[:, 0] = nn.functional.one_hot(s.clamp_max(M - 1), M).float()
    present = torch.zeros(b, N_ROWS, dtype=torch.bool)
    present[:, 0] = ~terminal
    return features, present


def chain_episodes(n: int, gen: torch.Generator) -> TensorDict:
    starts = torch.randint(0, M, (n,), generator=gen).tolist()
    limits = torch.randint(1, M + 1, (n,), generator=gen).tolist()
    s, term, trunc = [], [], []
    for start, limit in zip(starts, limits, strict=True):
        for t, state in enumerate(range(start, M)):
            s.append(state)
            term.append(state == M - 1)
            trunc.append(t + 1 == limit and state < M - 1)
            if t + 1 == limit:
                break
    s = torch.tensor(s)
    terminated, truncated = torch.tensor(term), torch.tensor(trunc)
    return make_transitions(
        DEFAULT_KEYS,
        chain_states(s, torch.zeros_like(terminated)),
        chain_states(s + 1, terminated),
        reward=(terminated.float() * R).unsqueeze(-1),
        terminated=terminated.unsqueeze(-1),
        truncated=truncated.unsqueeze(-1),
        done=(terminated | truncated).unsqueeze(-1),
    )


def train_chain(labels: str, device: torch.device, iterations: int = 150) -> torch.Tensor:
    """A miniature of the RL loop: per iteration collect 4 episodes (labelled on arrival in "store"
    mode, with the target network of that moment), 8 SGD minibatches of 32 from a 64-transition
    FIFO replay, one target-updater step (copy every 5 iterations). Returns max |V − V*|."""
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    net = PooledMLP(M, hidden=32).to(device)
    loss = VLearningLoss(net, gamma_bar=GAMMA_BAR, labels=labels, timeouts="bootstrap")
    updater = target_updater(loss, every=5)
    optim = torch.optim.SGD(loss.parameters(), lr=0.05, momentum=0.9)
    replay = ReplayBuffer(storage=LazyTensorStorage(64, device=device), batch_size=32)
    for _ in range(iterations):
        fresh = chain_episodes(4, gen).to(device)
        if labels == "store":
            fresh["value_target"] = loss.value_targets(fresh)
        replay.extend(fresh)
        for _ in range(8):
            out = loss(replay.sample())
            optim.zero_grad()
            out["loss_value"].backward()
            optim.step()
        updater.step()
    s = torch.arange(M)
    features, present = chain_states(s, torch.zeros(M, dtype=torch.bool))
    with torch.no_grad():  # the caller's module itself carries the trained weights
        v = net(features.to(device), present.to(device)).squeeze(-1).cpu()
    v_star = R * GAMMA_BAR ** (M - 1 - s).float()
    return (v - v_star).abs().max()


@pytest.mark.parametrize("labels", ["store", "sample"])
def test_chain_mdp_converges_to_closed_form(labels):
    # Tolerance 0.02: adjacent states' values differ by ≥ (1−γ̄)·γ̄^(M−1)·R ≈ 0.066, so a discount off
    # by one step, no discount, or a bootstrap cut on timeouts all miss by more than 3× the tolerance.
    # The fixed point of target-network value iteration on this deterministic chain is V* exactly
    # (after M copies; 30 copies here); what is left is the last fit's SGD error: < 1e-4 observed over
    # 4 data seeds in both modes (≈ 0.003 after 60 iterations), while cutting the bootstrap on `done`
    # misses by 0.3–0.5.
    start = time.perf_counter()
    error = train_chain(labels, torch.device("cpu"))
    assert error < 0.02, f"max |V − V*| = {error:.4f}"
    assert time.perf_counter() - start < 30


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("labels", ["store", "sample"])
def test_chain_mdp_on_cuda(labels):
    assert train_chain(labels, torch.device("cuda")) < 0.02


# --- TD(λ) labels ----------------------------------------------------------------------------------
def lambda_recursion(reward, next_value, done, stop, gamma_bar, lmbda):
    """The λ-return by its definition, one step at a time from each episode's end."""
    y, out = 0.0, [0.0] * len(reward)
    for t in reversed(range(len(reward))):
        v = 0.0 if stop[t] else next_value[t]
        y = reward[t] + gamma_bar * (v if done[t] else (1 - lmbda) * v + lmbda * y)
        out[t] = y
    return torch.tensor(out).unsqueeze(-1)


@pytest.mark.parametrize("timeouts", ["terminal", "bootstrap"])
@pytest.mark.parametrize("lmbda", [0.0, 0.7, 1.0])
def test_td_lambda_labels_match_the_recursion(timeouts, lmbda):
    gamma_bar = 0.9
    loss = VLearningLoss(linear_net(1.0, 0.0), gamma_bar=gamma_bar, timeouts=timeouts)  # V̂(s') = x'
    # two episodes: a timeout after 3 steps, then a collision after 2
    x_next = [1.0, 2.0, 3.0, 4.0, 5.0]
    reward = [0.0, -0.1, 0.6, 0.0, -1.5]
    terminated, truncated = [False, False, False, False, True], [False, False, True, False, False]
    td = transitions([0.0] * 5, x_next, reward, terminated, truncated)
    done = [a or b for a, b in zip(terminated, truncated, strict=True)]
    stop = terminated if timeouts == "bootstrap" else done
    expected = lambda_recursion(reward, x_next, done, stop, gamma_bar, lmbda)
    one_step = loss.value_targets(td)
    loss.make_value_estimator(ValueEstimators.TDLambda, lmbda=lmbda)
    torch.testing.assert_close(loss.value_targets(td), expected, rtol=0, atol=1e-6)
    if lmbda == 0.0:  # one-step TD
        torch.testing.assert_close(loss.value_targets(td), one_step, rtol=0, atol=1e-6)
    if lmbda == 1.0 and timeouts == "terminal":  # the Monte-Carlo return of each episode
        g = [reward[0] + 0.9 * reward[1] + 0.81 * reward[2], reward[1] + 0.9 * reward[2], reward[2],
             reward[3] + 0.9 * reward[4], reward[4]]
        torch.testing.assert_close(loss.value_targets(td), torch.tensor(g).unsqueeze(-1))
    with pytest.raises(ValueError, match="last transition"):
        loss.value_targets(td[:4])


# --- the value estimators against the labels as the loss computed them before ----------------------
def sarl_batch(b: int, *, seed: int, episode_ends: dict[int, str] | None = None) -> TensorDict:
    """``b`` transitions of random joint states of 5 entities (13 features, some absent); with
    ``episode_ends`` ``{t: "terminated" | "truncated"}`` they are episodes in time order ending there."""
    gen = torch.Generator().manual_seed(seed)
    features, next_features = torch.randn(2, b, 5, 13, generator=gen)
    present, next_present = torch.rand(2, b, 5, generator=gen) > 0.3
    reward = torch.randn(b, 1, generator=gen)
    if episode_ends is None:
        terminated, truncated = (torch.rand(2, b, 1, generator=gen) > 0.7)
    else:
        terminated, truncated = torch.zeros(2, b, 1, dtype=torch.bool)
        for t, how in episode_ends.items():
            (terminated if how == "terminated" else truncated)[t] = True
    return make_transitions(DEFAULT_KEYS, (features, present), (next_features, next_present), reward=reward,
                            terminated=terminated, truncated=truncated, done=terminated | truncated)


def labels_as_before(loss: VLearningLoss, net: nn.Module, td: TensorDict, lmbda: float | None = None):
    """``td_targets`` (``lmbda=None``) and ``td_lambda_targets`` as ``VLearningLoss`` computed them before
    its value estimators (commit 2de0b86): the bare network under the target parameters, V̂(s')
    selected away where it stops, γ̄ a Python float."""
    nxt = td["next"]
    stop = nxt["terminated"] | nxt["truncated"] if loss.timeouts == "terminal" else nxt["terminated"]
    target = loss.target_value_network_params["module"]  # the bare network's parameters
    with torch.no_grad(), target.to_module(net, preserve_module_state=False):
        next_value = net(nxt["features"], nxt["present"])
    next_value = next_value.masked_fill(stop, 0.0)
    if lmbda is None:
        return (nxt["reward"] + loss.gamma_bar * next_value).to(next_value.dtype)
    labels = vec_td_lambda_return_estimate(loss.gamma_bar, lmbda, next_value[None], nxt["reward"][None],
                                           nxt["done"][None], terminated=stop[None])
    return labels[0].to(next_value.dtype)


def small_sarl() -> nn.Module:
    torch.manual_seed(0)
    return SARL(13, mlp1=[32, 32], mlp2=[32, 16], attention=[32, 32], mlp3=[32, 32])


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
@pytest.mark.parametrize("timeouts", ["terminal", "bootstrap"])
def test_value_estimators_give_the_labels_bit_for_bit_as_before(precision, timeouts):
    net = small_sarl()
    loss = VLearningLoss(net, gamma_bar=step_discount(0.9, 0.25, 0.6), timeouts=timeouts)
    target_updater(loss, every=10)
    with torch.no_grad():  # online ≠ target: the labels read the target
        for p in net.parameters():
            p.mul_(1.5)
    assert loss.value_type is ValueEstimators.TD0 and isinstance(loss.value_estimator, TD0Labels)
    batch = sarl_batch(256, seed=1)
    episodes = sarl_batch(40, seed=2, episode_ends={6: "terminated", 25: "truncated", 39: "terminated"})
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bfloat16"):
        before = labels_as_before(loss, net, batch)
        now = loss.value_targets(batch)
        assert now.dtype == before.dtype and torch.equal(now, before)
        for lmbda in (0.0, 0.8, 1.0):
            loss.make_value_estimator(ValueEstimators.TDLambda, lmbda=lmbda)
            assert torch.equal(loss.value_targets(episodes),
                               labels_as_before(loss, net, episodes, None if lmbda == 0 else lmbda))


def test_make_value_estimator_choices():
    loss = VLearningLoss(linear_net(1.0, 0.0), gamma_bar=0.9)
    assert loss.make_value_estimator(ValueEstimators.TDLambda, lmbda=0.5) is loss
    assert isinstance(loss.value_estimator, TDLambdaLabels) and loss.value_estimator.gamma == 0.9
    loss.make_value_estimator(gamma=0.5)  # TD(0) again, another discount
    assert isinstance(loss.value_estimator, TD0Labels) and loss.value_estimator.gamma == 0.5
    with pytest.raises(NotImplementedError, match="TD0"):
        loss.make_value_estimator(ValueEstimators.GAE)
    with pytest.raises(ValueError, match="labels='store'"):
        VLearningLoss(linear_net(1.0, 0.0), gamma_bar=0.9, labels="sample").make_value_estimator(
            ValueEstimators.TDLambda, lmbda=0.5)
    with pytest.raises(ValueError, match="lmbda"):
        loss.make_value_estimator(ValueEstimators.TDLambda, lmbda=1.5)


def test_a_loss_state_dict_from_before_the_tensordict_module_loads():
    # Checkpoints written before the loss wrapped its network name the parameters without "module.".
    net = small_sarl()
    loss = VLearningLoss(net, gamma_bar=0.9)
    target_updater(loss, every=10)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.25)  # online ≠ target
    saved = loss.state_dict()
    assert all(".module." in key for key in saved)
    unwrapped = {key.replace(".module.", ".", 1): value for key, value in saved.items()}
    fresh = SARL(13, mlp1=[32, 32], mlp2=[32, 16], attention=[32, 32], mlp3=[32, 32])
    loaded = VLearningLoss(fresh, gamma_bar=0.9)
    target_updater(loaded, every=10)
    loaded.load_state_dict(unwrapped)
    for key, value in saved.items():
        assert torch.equal(loaded.state_dict()[key], value), key
    for a, b in zip(fresh.parameters(), net.parameters(), strict=True):  # the network itself trained
        assert torch.equal(a, b)
