"""One-step lookahead (docs/design.md §4): parity with the authors' recorded lookahead, batching, crowd
models, terminal bootstrapping, precision and use as a TorchRL policy."""

from __future__ import annotations

import json
import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule

from ebcadrl.models import SARL, load_release_checkpoint, robot_centric_features
from ebcadrl.models.compiled import CompiledValueNetwork, FrozenValueNetwork
from ebcadrl.policy.lookahead import OneStepLookahead
from ebcadrl.sim.actions import holonomic_actions
from ebcadrl.sim.entities import EntitiesConfig, EntityType, EntityTypeConfig
from ebcadrl.sim.reward import Outcome, RewardConfig, RewardFunction
from observation_moves import score_observation_moves

DT = 0.25
T_MAX = 35.0
V_PREF = 0.6
DISCOUNT = 0.9 ** (DT * V_PREF)
NUM_ACTIONS = 81
EB_CADRL_CKPT = "eb-cadrl_rl_model_val_state_dict.pt"

# Network values: data/reference/ebcadrl/README.md, "about 1e-6 relative on float32 CPU", on values
# up to ~1.
VALUE_TOL = 1e-5
# data/reference/ebcadrl/README.md: re-batched forward passes move the last bits, so a different argmax
# is accepted only when the top two values are this close.
TIE_TOL = 1e-6


def make_policy(net, **kwargs) -> OneStepLookahead:
    reward_fn = RewardFunction(RewardConfig(), time_step=DT, time_limit=T_MAX)
    return OneStepLookahead(
        net, reward_fn, holonomic_actions(V_PREF), time_step=DT, discount=DISCOUNT, **kwargs
    )


def random_net(seed: int = 0, **widths) -> SARL:
    torch.manual_seed(seed)
    return SARL(17, **widths).eval()


def top_two_gap(value: torch.Tensor) -> torch.Tensor:
    top = value.topk(2, dim=-1).values
    return top[..., 0] - top[..., 1]


# ------------------------------------------------------------------------------ the authors' rollouts


@pytest.fixture(scope="module")
def recorded(ebcadrl_reference):
    """The 120 recorded decision states as observations, with the recorded lookahead entries."""
    data = json.loads((ebcadrl_reference / "rollouts.json").read_text())
    scenes = {s["seed"]: s for s in json.loads((ebcadrl_reference / "scenes.json").read_text())["scenes"]}
    f64 = torch.float64
    obs, labels = [], []
    reward, v_next, value, action = [], [], [], []
    for rollout in data["rollouts"]:
        scene = scenes[rollout["seed"]]
        robot, humans, walls = scene["robot"], scene["humans"], scene["static_circles"]
        wall_position = torch.tensor([[c["px"], c["py"]] for c in walls], dtype=f64)
        wall_velocity = torch.tensor([[c["vx"], c["vy"]] for c in walls], dtype=f64)
        radius = torch.tensor([h["radius"] for h in humans] + [c["radius"] for c in walls], dtype=f64)
        types = torch.tensor([h["type_id"] for h in humans] + [int(EntityType.OBSTACLE)] * len(walls))
        goal = torch.tensor(robot["goal"], dtype=f64)
        d_max = math.dist(robot["start"], robot["goal"])
        for step in rollout["steps"]:
            before = torch.tensor(step["humans_before"], dtype=f64)
            orca = torch.tensor(step["human_orca_velocity"], dtype=f64)
            robot_before = torch.tensor(step["robot_before"], dtype=f64)
            obs.append(
                {
                    "robot": {
                        "position": robot_before[:2],
                        "velocity": robot_before[2:],
                        "goal": goal,
                        "radius": torch.tensor(robot["radius"], dtype=f64),
                        "v_pref": torch.tensor(robot["v_pref"], dtype=f64),
                    },
                    "entities": {
                        "position": torch.cat([before[:, :2], wall_position]),
                        "velocity": torch.cat([before[:, 2:], wall_velocity]),
                        "radius": radius,
                        "type": types,
                        "present": torch.ones(len(types), dtype=torch.bool),
                        "next_position": torch.cat([before[:, :2] + orca * DT, wall_position]),
                        "next_velocity": torch.cat([orca, wall_velocity]),
                        # The release's sweep: each human along its old velocity (not part of our layout).
                        "release_end": torch.cat([before[:, :2] + before[:, 2:] * DT, wall_position]),
                    },
                    "time": torch.tensor(step["t"] * DT, dtype=f64),
                    "d_max": torch.tensor(d_max, dtype=f64),
                }
            )
            labels.append((rollout["seed"], step["t"]))
            reward.append([e["reward"] for e in step["lookahead"]])
            v_next.append([e["v_next"] for e in step["lookahead"]])
            value.append([e["value"] for e in step["lookahead"]])
            action.append(step["action_index"])
    obs64 = torch.stack([TensorDict(o, batch_size=[]) for o in obs])
    obs32 = obs64.apply(lambda x: x.float() if x.is_floating_point() else x)
    net = load_release_checkpoint(SARL(17), ebcadrl_reference / EB_CADRL_CKPT).eval()
    return {
        "obs64": obs64,
        "obs": obs32,
        "labels": labels,
        "actions": torch.tensor(data["action_space"], dtype=f64),  # [81, 2]
        "gamma_bar": data["gamma_bar"],
        "reward": torch.tensor(reward, dtype=f64),  # [120, 81]
        "v_next": torch.tensor(v_next, dtype=f64),
        "value": torch.tensor(value, dtype=f64),
        "action": torch.tensor(action),  # [120]
        "net": net,
    }


@pytest.fixture(scope="module")
def recorded_lookahead(recorded):
    """Our float32 lookahead on the recorded states: candidate values and the module's output."""
    policy = make_policy(recorded["net"])
    with torch.no_grad():
        reward, next_value, value = policy.candidate_values(recorded["obs"])
    out = policy(recorded["obs"].clone())
    return {"reward": reward, "next_value": next_value, "value": value, "out": out}


def test_recorded_data_matches_our_constants(recorded):
    """Same action table (float32 of the release's doubles) and γ̄ = 0.9^(Δt·v_pref)."""
    assert recorded["gamma_bar"] == pytest.approx(DISCOUNT, rel=1e-15)
    torch.testing.assert_close(holonomic_actions(V_PREF), recorded["actions"].float(), rtol=0, atol=1e-7)
    # value = reward + γ̄·v_next holds in the file itself
    implied = recorded["reward"] + recorded["gamma_bar"] * recorded["v_next"]
    torch.testing.assert_close(implied, recorded["value"], rtol=0, atol=1e-12)


def test_network_values_of_rebuilt_next_states(recorded):
    """Each lookahead input rebuilt as the reference README says → our network → ``v_next`` to 1e-5."""
    obs, actions = recorded["obs64"], recorded["actions"]
    S, A, N = obs.shape[0], actions.shape[0], obs["entities", "position"].shape[-2]
    robot_next = obs["robot", "position"][:, None] + actions * DT  # [S, A, 2]
    features = robot_centric_features(
        robot_next,
        actions.expand(S, A, 2),
        obs["robot", "goal"][:, None].expand(S, A, 2),
        obs["robot", "radius"][:, None].expand(S, A),
        obs["robot", "v_pref"][:, None].expand(S, A),
        obs["entities", "next_position"][:, None].expand(S, A, N, 2),
        obs["entities", "next_velocity"][:, None].expand(S, A, N, 2),
        obs["entities", "radius"][:, None].expand(S, A, N),
        obs["entities", "type"][:, None].expand(S, A, N),
    )
    assert features.shape == (S, A, 30, 17)
    with torch.no_grad():
        v = recorded["net"](features.float(), torch.ones(S, A, N, dtype=torch.bool))[..., 0]
    torch.testing.assert_close(v.double(), recorded["v_next"], rtol=0, atol=VALUE_TOL)


def test_lookahead_next_values_and_values(recorded, recorded_lookahead):
    """The module's own candidates: V(s'_a) to 1e-5; value = reward + γ̄·V(s'_a)."""
    la = recorded_lookahead
    torch.testing.assert_close(la["next_value"].double(), recorded["v_next"], rtol=0, atol=VALUE_TOL)
    torch.testing.assert_close(la["value"], la["reward"] + DISCOUNT * la["next_value"], rtol=0, atol=1e-6)


def test_lookahead_rewards_differ_from_the_release_only_by_its_sweep(recorded, recorded_lookahead):
    """Scored with the release's sweep (each human from ``humans_before`` along its old velocity), our
    reward reproduces all 9,720 recorded lookahead rewards; ours (the ORCA step, docs/design.md §3.5) differs
    only on candidates whose swept distance differs.

    No recorded candidate collides, succeeds or times out, so the time convention (start vs. end of
    the step) and the wall representation (grid vs. discs) do not enter these rewards.
    """
    obs = recorded["obs"]
    policy = make_policy(recorded["net"])
    S = obs.shape[0]

    def score(entity_end):
        return score_observation_moves(
            policy.reward_fn,
            obs,
            policy.actions.expand(S, -1, -1),
            time_step=DT,
            entity_next_position=entity_end,
        )

    theirs = score(obs["entities", "release_end"])
    ours = score(obs["entities", "next_position"])
    # float32 distances of ~1e-6 m; rewards are (d − d_disc)·p_disc·Δt
    torch.testing.assert_close(theirs.outcome.reward.double(), recorded["reward"], rtol=0, atol=1e-6)
    torch.testing.assert_close(recorded_lookahead["reward"], ours.outcome.reward, rtol=0, atol=0)
    same_sweep = (ours.d_by_type - theirs.d_by_type).abs().amax(-1) < 1e-6
    differs = (ours.outcome.reward.double() - recorded["reward"]).abs() > 1e-6
    assert not (differs & same_sweep).any()
    assert differs.sum() <= 0.01 * differs.numel()  # 20 of 9,720 in this data


def test_lookahead_picks_the_recorded_actions(recorded, recorded_lookahead):
    """The first argmax matches the release's choice on ≥ 95% of the 120 states; a differing choice
    counts as agreeing when the recorded top two are within ``TIE_TOL``."""
    out, la = recorded_lookahead["out"], recorded_lookahead
    assert out["action"].dtype == torch.int64 and out["action"].shape == (120,)
    assert not out["action"].is_inference()
    torch.testing.assert_close(out["action"], la["value"].argmax(-1))
    torch.testing.assert_close(out["lookahead_value"], la["value"].amax(-1))

    same = out["action"] == recorded["action"]
    gap = top_two_gap(recorded["value"])
    tie = gap <= TIE_TOL
    differing = [
        f"seed {recorded['labels'][i][0]} t {recorded['labels'][i][1]}: ours {out['action'][i].item()}, "
        f"recorded {recorded['action'][i].item()}, recorded top-two gap {gap[i]:.2e}"
        for i in (~same).nonzero().flatten().tolist()
    ]
    assert (same | tie).float().mean() >= 0.95, differing


def test_bfloat16_close_to_float32(recorded, recorded_lookahead):
    """bfloat16 autocast of the value network on the recorded states.

    bfloat16 keeps 8 significant bits (relative step 2^-8 ≈ 0.4%), rounded again after each of the 9
    layers: on values of magnitude ≤ 1 the mean error is ~2e-3 and the worst, in near-collision states
    with steep values, ~0.06. The recorded top-two gaps are smaller (median 5e-4), so bfloat16 often
    picks a neighbouring action (38% identical here, chance is 1/81); what it picks is still nearly as
    good in float32 terms (regret ≤ 0.006 here).
    """
    policy = make_policy(recorded["net"], precision="bfloat16")
    with torch.no_grad():
        reward, next_value, value = policy.candidate_values(recorded["obs"])
    assert next_value.dtype == torch.float32
    torch.testing.assert_close(reward, recorded_lookahead["reward"], rtol=0, atol=0)  # reward stays float32
    error = (next_value - recorded_lookahead["next_value"]).abs()
    assert error.mean() <= 5e-3 and error.max() <= 0.1, (error.mean(), error.max())

    f32 = recorded_lookahead["value"]
    choice = value.argmax(-1)
    regret = f32.amax(-1) - f32.gather(-1, choice[:, None])[:, 0]
    assert regret.max() <= 0.01
    assert (choice == f32.argmax(-1)).float().mean() >= 0.25


# bfloat16 through Inductor compiles a frozen graph, never cached on disk (~30 s cold on CI): opt-in,
# to keep the suite short. The AMX kernel compiles nothing per shape.
@pytest.mark.parametrize("precision, kernel", [
    ("float32", "inductor"),
    pytest.param("bfloat16", "inductor", marks=pytest.mark.slow),
    ("bfloat16", "amx"),
])
def test_frozen_compiled_network_on_the_recorded_states(recorded, recorded_lookahead, precision, kernel,
                                                        request):
    """``policy.compile`` (``FrozenValueNetwork``: torch.compile in chunks of joint states, bfloat16
    with frozen weights, or bfloat16 through the fused AMX kernel; compiled features) on the recorded
    states: float32 keeps the eager tolerances (values to VALUE_TOL, the recorded actions), bfloat16 the
    bounds of ``test_bfloat16_close_to_float32`` (weights cast once instead of per call)."""
    if kernel == "amx":
        request.getfixturevalue("amx_kernel")  # skips where the kernel cannot run
    frozen = FrozenValueNetwork(recorded["net"], precision, kernel=kernel)
    assert frozen.kernel == kernel
    policy = make_policy(frozen, compile_candidates=True)
    with torch.no_grad():
        _, next_value, value = policy.candidate_values(recorded["obs"])
    assert next_value.dtype == torch.float32
    error = (next_value - recorded_lookahead["next_value"]).abs()
    f32 = recorded_lookahead["value"]
    choice = value.argmax(-1)
    if precision == "float32":
        assert error.max() <= VALUE_TOL
        assert (choice == f32.argmax(-1)).float().mean() >= 0.95
    else:
        assert error.mean() <= 5e-3 and error.max() <= 0.1, (error.mean(), error.max())
        regret = f32.amax(-1) - f32.gather(-1, choice[:, None])[:, 0]
        assert regret.max() <= 0.01
    with pytest.raises(RuntimeError, match="inference"):
        frozen(torch.zeros(1, 1, 17), torch.ones(1, 1, dtype=torch.bool))


def test_compiled_live_network_follows_weight_updates(recorded, recorded_lookahead):
    """``policy.compile`` in training (``CompiledValueNetwork``: the live network compiled in chunks,
    float32) values the recorded states like eager (VALUE_TOL, the recorded actions), and after an
    in-place change of the weights (what an SGD step or ``load_state_dict`` does) it gives the eager
    values of the new weights without being rebuilt."""
    import copy

    net = copy.deepcopy(recorded["net"])
    live = CompiledValueNetwork(net, "float32")
    assert live.network is net and live.entity_type == net.entity_type
    policy, eager = make_policy(live, compile_candidates=True), make_policy(net)
    with torch.no_grad():
        _, before, value = policy.candidate_values(recorded["obs"])
        assert (before - recorded_lookahead["next_value"]).abs().max() <= VALUE_TOL
        assert (value.argmax(-1) == recorded_lookahead["value"].argmax(-1)).float().mean() >= 0.95
        for p in net.mlp3.parameters():
            p.mul_(0.5)
        _, after, _ = policy.candidate_values(recorded["obs"])
        _, expected, _ = eager.candidate_values(recorded["obs"])
    assert (after - before).abs().max() > 0.1  # the halved head moved the values ...
    assert (after - expected).abs().max() <= VALUE_TOL  # ... exactly as eager with the new weights
    with pytest.raises(RuntimeError, match="inference"):
        live(torch.zeros(1, 1, 17), torch.ones(1, 1, dtype=torch.bool))


# ------------------------------------------------------------------------------ random states


def random_observation(num_envs: int = 5, seed: int = 0) -> TensorDict:
    """States of a default-sized scene (8 A, 8 B, 8 C, 3 O slots) with ~20% absent slots. Env 0 sits
    next to its goal (success candidates), env 1 ends at t_max (timeouts), env 2 has an adult just
    ahead of the robot (collisions), env 3 has nobody present."""
    g = torch.Generator().manual_seed(seed)
    B, N = num_envs, 27
    types = torch.tensor([0] * 8 + [1] * 8 + [2] * 8 + [3] * 3).expand(B, N)
    static = types == int(EntityType.OBSTACLE)
    low = torch.tensor([0.2, 0.3, 0.1, 0.3])[types]
    high = torch.tensor([0.4, 0.6, 0.4, 0.7])[types]
    radius = low + (high - low) * torch.rand(B, N, generator=g)
    position = (torch.rand(B, N, 2, generator=g) - 0.5) * 11.0
    velocity = torch.where(static[..., None], 0.0, torch.randn(B, N, 2, generator=g) * 0.5)
    # The preview turns the entities a little, as ORCA would, so it differs from constant velocity.
    next_velocity = torch.where(static[..., None], 0.0, velocity + torch.randn(B, N, 2, generator=g) * 0.3)
    present = torch.rand(B, N, generator=g) > 0.2
    robot = (torch.rand(B, 2, generator=g) - 0.5) * 8.0
    goal = (torch.rand(B, 2, generator=g) - 0.5) * 8.0
    time = torch.rand(B, generator=g) * 30.0
    goal[0] = robot[0] + torch.tensor([0.1, 0.05])
    time[1] = T_MAX - 0.1
    position[2, 0] = robot[2] + torch.tensor([0.7, 0.0])
    present[2, 0] = True
    present[3] = False
    return TensorDict(
        {
            "robot": {
                "position": robot,
                "velocity": torch.randn(B, 2, generator=g) * 0.3,
                "goal": goal,
                "radius": torch.full((B,), 0.3),
                "v_pref": torch.full((B,), V_PREF),
            },
            "entities": {
                "position": position,
                "velocity": velocity,
                "radius": radius,
                "type": types.clone(),
                "present": present,
                "next_position": position + next_velocity * DT,
                "next_velocity": next_velocity,
            },
            "time": time,
            "d_max": torch.linalg.vector_norm(goal - robot, dim=-1).clamp_min(1.0),
        },
        batch_size=[B],
    )


def per_action_loop(policy: OneStepLookahead, td: TensorDict):
    """Reward, V(s'_a), value and outcome ``[B, A]``, one action at a time."""
    B = td.shape[0]
    rewards, values, outcomes = [], [], []
    for velocity in policy.actions:
        velocity = velocity.expand(B, 1, 2)
        move = score_observation_moves(policy.reward_fn, td, velocity, time_step=DT)
        features = robot_centric_features(
            move.robot_position[:, 0],
            velocity[:, 0],
            td["robot", "goal"],
            td["robot", "radius"],
            td["robot", "v_pref"],
            td["entities", "next_position"],
            td["entities", "next_velocity"],
            td["entities", "radius"],
            td["entities", "type"],
        )
        with torch.no_grad():
            values.append(policy.value_network(features, td["entities", "present"])[:, 0])
        rewards.append(move.outcome.reward[:, 0])
        outcomes.append(move.outcome.outcome[:, 0])
    reward, next_value = torch.stack(rewards, -1), torch.stack(values, -1)
    return reward, next_value, reward + DISCOUNT * next_value, torch.stack(outcomes, -1)


def test_batched_equals_per_action_loop():
    td = random_observation(num_envs=5)
    policy = make_policy(random_net())
    with torch.no_grad():
        reward, next_value, value = policy.candidate_values(td)
    loop_reward, loop_next, loop_value, outcome = per_action_loop(policy, td)
    assert reward.shape == next_value.shape == value.shape == (5, NUM_ACTIONS)
    # every reward branch occurs among the candidates
    assert {int(o) for o in Outcome} <= set(outcome.unique().tolist())
    torch.testing.assert_close(reward, loop_reward, rtol=0, atol=1e-6)
    torch.testing.assert_close(next_value, loop_next, rtol=0, atol=VALUE_TOL)
    torch.testing.assert_close(value, loop_value, rtol=0, atol=VALUE_TOL)

    action = policy(td.clone())["action"]
    tie = top_two_gap(loop_value) <= TIE_TOL
    assert ((action == loop_value.argmax(-1)) | tie).all()


@pytest.mark.parametrize("human_model, typed", [("oracle", True), ("constant_velocity", False)])
def test_compiled_candidates_equal_eager(human_model, typed):
    """``compile_candidates`` (``policy.compile``): the compiled moves, rewards and features of every
    candidate equal eager's on states where every reward branch occurs, for both crowd models and
    both feature sets. Tolerance: a few float32 ulps of values up to ~10 (the compiled kernels may
    fuse or reorder the arithmetic), and the same outcome except within that of a threshold."""
    td = random_observation(num_envs=5)
    net = random_net() if typed else SARL(13).eval()
    kwargs = dict(human_model=human_model)
    eager, compiled = make_policy(net, **kwargs), make_policy(net, compile_candidates=True, **kwargs)
    with torch.no_grad():
        got, want = compiled.candidate_values(td), eager.candidate_values(td)
        reward, outcome, features, present = compiled.candidates(td)
        eager_reward, eager_outcome, eager_features, eager_present = eager.candidates(td)
    assert features.shape == (5, NUM_ACTIONS, 27, 17 if typed else 13)
    assert {int(o) for o in Outcome} <= set(eager_outcome.unique().tolist())
    torch.testing.assert_close(features, eager_features, rtol=0, atol=1e-5)
    torch.testing.assert_close(reward, eager_reward, rtol=0, atol=1e-5)
    assert (outcome == eager_outcome).float().mean() >= 0.999
    assert torch.equal(present, eager_present)
    for g, w in zip(got, want, strict=True):
        torch.testing.assert_close(g, w, rtol=0, atol=VALUE_TOL)


def test_ties_go_to_the_lowest_index():
    """A constant value network in an empty scene: all values equal, so action 0 (stop)."""

    class Constant(torch.nn.Module):
        entity_type = True

        def forward(self, features, present):
            return torch.zeros(*features.shape[:-2], 1)

    td = random_observation(num_envs=5)
    td["entities", "present"] = torch.zeros_like(td["entities", "present"])
    td["time"] = torch.zeros(5)
    td["robot", "goal"] = td["robot", "position"] + 3.0  # no candidate reaches it
    out = make_policy(Constant())(td)
    assert (out["action"] == 0).all()
    torch.testing.assert_close(out["lookahead_value"], torch.zeros(5))


# ------------------------------------------------------------------------------ crowd model, terminals


def head_on_observation() -> TensorDict:
    """Robot at the origin heading for (0, 5); an adult at rest 0.8 m ahead whose preview (ORCA)
    walks it to 0.5 m ahead. Env 1: the same robot 0.4 m from its goal, nobody around."""
    td = TensorDict(
        {
            "robot": {
                "position": torch.zeros(2, 2),
                "velocity": torch.zeros(2, 2),
                "goal": torch.tensor([[0.0, 5.0], [0.0, 0.4]]),
                "radius": torch.full((2,), 0.3),
                "v_pref": torch.full((2,), V_PREF),
            },
            "entities": {
                "position": torch.tensor([[[0.0, 0.8]], [[4.0, 4.0]]]),
                "velocity": torch.zeros(2, 1, 2),
                "radius": torch.full((2, 1), 0.3),
                "type": torch.full((2, 1), int(EntityType.ADULT)),
                "present": torch.tensor([[True], [False]]),
                "next_position": torch.tensor([[[0.0, 0.5]], [[4.0, 4.0]]]),
                "next_velocity": torch.tensor([[[0.0, -1.2]], [[0.0, 0.0]]]),
            },
            "time": torch.zeros(2),
            "d_max": torch.full((2,), 5.0),
        },
        batch_size=[2],
    )
    return td


FULL_SPEED_NORTH = 1 + 5 * 4 + 4  # heading 2π·4/16 = π/2, speed v_pref


def test_constant_velocity_extrapolates_instead_of_the_preview():
    net = random_net()
    oracle, constant = make_policy(net), make_policy(net, human_model="constant_velocity")
    td = head_on_observation()
    with torch.no_grad():
        r_oracle, v_oracle, _ = oracle.candidate_values(td)
        r_const, v_const, _ = constant.candidate_values(td)
    a = FULL_SPEED_NORTH
    # oracle: the adult ends 0.35 m from the robot (at (0, 0.15)): collision, R_coll + R_prox
    assert r_oracle[0, a].item() == pytest.approx(-1.0 + (1.0 - 4.85 / 5.0), abs=1e-6)
    # constant velocity: the adult stays put, 0.05 m surface distance: discomfort (0.05 − 0.1)·0.5·Δt
    assert r_const[0, a].item() == pytest.approx((0.05 - 0.1) * 0.5 * DT, abs=1e-6)
    assert not torch.allclose(v_oracle[0], v_const[0])

    # in general: constant velocity is the oracle fed position + velocity·Δt as its preview
    td = random_observation(num_envs=5)
    extrapolated = td.clone()
    extrapolated["entities", "next_velocity"] = td["entities", "velocity"]
    extrapolated["entities", "next_position"] = td["entities", "position"] + td["entities", "velocity"] * DT
    with torch.no_grad():
        expected = oracle.candidate_values(extrapolated)
        got = constant.candidate_values(td)
        preview = oracle.candidate_values(td)
    for e, g in zip(expected, got, strict=True):
        torch.testing.assert_close(g, e, rtol=0, atol=0)
    assert not torch.allclose(got[2], preview[2])


def test_bootstrap_terminal_false_scores_ending_candidates_by_reward_alone():
    net = random_net()
    td = head_on_observation()
    with torch.no_grad():
        reward, next_value, value = make_policy(net).candidate_values(td)
        r2, v2, value_no_bootstrap = make_policy(net, bootstrap_terminal=False).candidate_values(td)
    torch.testing.assert_close(r2, reward, rtol=0, atol=0)
    torch.testing.assert_close(v2, next_value, rtol=0, atol=0)
    torch.testing.assert_close(value, reward + DISCOUNT * next_value, rtol=0, atol=1e-6)

    _, _, _, outcome = per_action_loop(make_policy(net), td)
    collision, success = outcome[0] == Outcome.COLLISION, outcome[1] == Outcome.SUCCESS
    assert collision.any() and (~collision).any() and success.any() and (~success).any()
    ended = outcome != Outcome.RUNNING
    torch.testing.assert_close(value_no_bootstrap[ended], reward[ended], rtol=0, atol=0)
    torch.testing.assert_close(value_no_bootstrap[~ended], value[~ended], rtol=0, atol=0)


def test_rejects_unknown_settings():
    with pytest.raises(ValueError, match="human_model"):
        make_policy(random_net(), human_model="social_force")
    with pytest.raises(ValueError, match="precision"):
        make_policy(random_net(), precision="float16")


# ------------------------------------------------------------------------------ TorchRL policy

# chi-square with 80 degrees of freedom: 0.999 quantile
CHI2_80_999 = 124.84


def test_drives_crowdnav_env_with_egreedy():
    from ebcadrl.sim.env import CrowdNavEnv, EnvConfig

    def two(low, high, v_low, v_high):
        return EntityTypeConfig([2, 2], [low, high], [v_low, v_high])

    entities = EntitiesConfig(
        adult=two(0.2, 0.4, 0.4, 0.8),
        bicycle=two(0.3, 0.6, 0.5, 1.5),
        child=two(0.1, 0.4, 0.3, 1.0),
        obstacle=EntityTypeConfig([1, 1], [0.3, 0.7], [0.0, 0.0]),
    )
    env = CrowdNavEnv(EnvConfig(), entities, RewardConfig(), num_envs=4, seed=0)
    small = random_net(mlp1=(32, 16), mlp2=(16, 8), attention=(16,), mlp3=(32, 16))
    lookahead = OneStepLookahead(
        small, env.reward_fn, env.actions, time_step=env.time_step, discount=DISCOUNT
    )
    explore = EGreedyModule(spec=env.action_spec_unbatched, eps_init=1.0, eps_end=1.0)
    policy = TensorDictSequential(lookahead, explore)

    torch.manual_seed(0)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        greedy = env.rollout(6, policy, break_when_any_done=False)
    assert greedy.shape == (4, 6)
    for t in range(6):
        step = greedy[:, t]
        with torch.no_grad():
            reward, _, value = lookahead.candidate_values(step)
        torch.testing.assert_close(step["action"], value.argmax(-1))
        torch.testing.assert_close(step["lookahead_value"], value.amax(-1))
        # the env scores the chosen move with the same code path as the lookahead did
        chosen = reward.gather(-1, step["action"][:, None])
        torch.testing.assert_close(step["next", "reward"], chosen, rtol=0, atol=1e-6)

    with set_exploration_type(ExplorationType.RANDOM):
        explored = env.rollout(6, policy, break_when_any_done=False)
        assert explored.shape == (4, 6)
        assert explored["action"].min() >= 0 and explored["action"].max() < NUM_ACTIONS
        greedy_choice = torch.stack(
            [lookahead.candidate_values(explored[:, t])[2].argmax(-1) for t in range(6)], dim=1
        )
        assert (explored["action"] != greedy_choice).float().mean() > 0.5

        # ε = 1: uniform over the 81 actions, on one observation repeated 81·20 times
        obs = env.reset()[:1].expand(NUM_ACTIONS * 20).clone()
        counts = torch.bincount(policy(obs)["action"], minlength=NUM_ACTIONS).double()
    expected = obs.shape[0] / NUM_ACTIONS
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < CHI2_80_999, chi2
