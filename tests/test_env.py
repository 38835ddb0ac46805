"""CrowdNavEnv: specs, resets, the oracle preview, done reasons, crowd safety, bad input."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from ebcadrl.sim.actions import holonomic_actions
from ebcadrl.sim.entities import EntitiesConfig, EntityType, EntityTypeConfig
from ebcadrl.sim.env import CrowdNavEnv, EnvConfig, OrcaConfig
from ebcadrl.sim.reward import Outcome, RewardConfig
from observation_moves import score_observation_moves


def make_env(
    num_envs: int = 4, *, cfg: EnvConfig | None = None, entities: EntitiesConfig | None = None, **kwargs
) -> CrowdNavEnv:
    return CrowdNavEnv(
        cfg or EnvConfig(), entities or EntitiesConfig(), RewardConfig(), num_envs=num_envs, **kwargs
    )


def small_entities(n: int = 3, obstacles: int = 0) -> EntitiesConfig:
    return EntitiesConfig(
        adult=EntityTypeConfig([n, n], [0.2, 0.4], [0.4, 0.8]),
        bicycle=EntityTypeConfig([n, n], [0.3, 0.6], [0.5, 1.5]),
        child=EntityTypeConfig([n, n], [0.1, 0.4], [0.3, 1.0]),
        obstacle=EntityTypeConfig([obstacles, obstacles], [0.3, 0.7], [0.0, 0.0]),
    )


def mixed_random_policy(env: CrowdNavEnv, generator: torch.Generator):
    """Random actions. Even rows pick uniformly among the 81 actions (random walkers: they time out or
    get hit). Odd rows pick uniformly among the actions that do not collide within the step (read off
    the env's oracle preview with the env's own scoring) and make progress towards the goal, else
    among all safe ones: random walkers that can also arrive, which blind random actions never do in
    this crowd."""
    seeker = torch.arange(env.batch_size[0]) % 2 == 1

    def policy(td):
        velocity = env.actions.expand(td.batch_size[0], -1, -1)
        move = score_observation_moves(env.reward_fn, td, velocity, time_step=env.time_step)
        safe = move.outcome.outcome != Outcome.COLLISION  # [B, 81]
        progress = move.goal_distance < td["info", "goal_distance"].unsqueeze(-1) - 0.1
        wanted = torch.where((safe & progress).any(-1, keepdim=True), safe & progress, safe)
        wanted = torch.where(wanted.any(-1, keepdim=True), wanted, torch.ones_like(wanted))
        weights = torch.where(
            seeker.unsqueeze(-1), wanted.float(), torch.ones_like(wanted, dtype=torch.float)
        )
        td["action"] = torch.multinomial(weights, 1, generator=generator).squeeze(-1)
        return td

    return policy


def test_check_env_specs_both_action_modes():
    check_env_specs(make_env(3))
    check_env_specs(make_env(2, action_mode="velocity"))


def test_observation_layout_and_dtypes():
    env = make_env(5)
    td = env.reset()
    N = env.num_entities
    assert N == 8 * 3 + 3
    assert td["entities", "position"].shape == (5, N, 2)
    assert td["entities", "type"].dtype == torch.int64 and td["entities", "present"].dtype == torch.bool
    assert torch.equal(td["robot", "position"], torch.tensor([[0.0, -5.0]]).expand(5, 2))
    assert torch.allclose(td["d_max"], torch.full((5,), 10.0))
    types = td["entities", "type"][0]
    assert (types[:8] == EntityType.ADULT).all() and (types[24:] == EntityType.OBSTACLE).all()


def test_preview_is_the_next_state():
    env = make_env(6)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    policy = mixed_random_policy(env, gen)
    for _ in range(30):
        td = policy(td)
        td, next_root = env.step_and_maybe_reset(td)
        kept = ~td["next", "done"].squeeze(-1)
        assert torch.equal(td["entities", "next_position"][kept], td["next", "entities", "position"][kept])
        assert torch.equal(td["entities", "next_velocity"][kept], td["next", "entities", "velocity"][kept])
        td = next_root


def test_robot_moves_by_the_chosen_action():
    env = make_env(3)
    td = env.reset()
    td["action"] = torch.tensor([0, 1 + 5 * 4 + 4, 1 + 5 * 8 + 2])
    out = env.step(td)["next"]
    velocity = holonomic_actions(0.6)[td["action"]]
    assert torch.allclose(out["robot", "position"], td["robot", "position"] + velocity * 0.25, atol=1e-6)
    assert torch.allclose(out["robot", "velocity"], velocity)


def test_partial_reset_leaves_other_rows_untouched():
    env = make_env(4)
    td = env.reset()
    td["action"] = torch.full((4,), 1 + 5 * 4 + 4)
    td = env.step(td)["next"]
    before = td.clone()
    mask = torch.tensor([True, False, True, False]).unsqueeze(-1)
    td["_reset"] = mask
    after = env.reset(td)
    keep = ~mask.squeeze(-1)
    for key in [
        ("robot", "position"),
        ("entities", "position"),
        ("entities", "velocity"),
        "time",
        ("info", "scene_id"),
        ("entities", "next_position"),
    ]:
        assert torch.equal(after[key][keep], before[key][keep]), key
    assert (after["time"][~keep] == 0).all()
    # The reset rows took the next scene ids of the split (0..3 went to the first reset).
    assert after["info", "scene_id"][~keep].tolist() == [4, 5]


def test_same_scenes_on_any_batch_size():
    a = make_env(3, split="test").reset()
    b = make_env(7, split="test").reset()
    assert torch.equal(a["entities", "position"], b["entities", "position"][:3])
    assert torch.equal(a["info", "scene_id"], b["info", "scene_id"][:3])
    train0 = make_env(3, seed=0).reset()["entities", "position"]
    train1 = make_env(3, seed=1).reset()["entities", "position"]
    assert not torch.equal(train0, train1)
    # val/test scenes do not follow the training seed: every run evaluates on the same scenes
    assert torch.equal(
        make_env(3, split="val", seed=5).reset()["entities", "position"],
        make_env(3, split="val", seed=9).reset()["entities", "position"],
    )


def crowd_rollout(env: CrowdNavEnv, steps: int, seed: int = 1) -> tuple[torch.Tensor, float, float]:
    """Roll ``mixed_random_policy``; return done-reason counts and the worst surface gaps (m) between
    two moving entities and between a moving entity and a static disc, over all steps."""
    gen = torch.Generator().manual_seed(seed)
    policy = mixed_random_policy(env, gen)
    td = env.reset()
    outcomes = torch.zeros(4, dtype=torch.int64)
    worst_moving, worst_static = math.inf, math.inf
    eye = torch.eye(env.num_entities, dtype=torch.bool)
    for _ in range(steps):
        td = policy(td)
        td, next_root = env.step_and_maybe_reset(td)
        nxt = td["next"]
        done = nxt["done"].squeeze(-1)
        outcomes += torch.bincount(nxt["info", "outcome"][done], minlength=4)
        pos, rad, present = nxt["entities", "position"], nxt["entities", "radius"], nxt["entities", "present"]
        static = nxt["entities", "type"] == EntityType.OBSTACLE
        gap = torch.linalg.vector_norm(pos.unsqueeze(-2) - pos.unsqueeze(-3), dim=-1)
        gap = gap - rad.unsqueeze(-1) - rad.unsqueeze(-2)
        valid = present.unsqueeze(-1) & present.unsqueeze(-2) & ~eye
        moving_pair = valid & ~static.unsqueeze(-1) & ~static.unsqueeze(-2)
        static_pair = valid & (static.unsqueeze(-1) ^ static.unsqueeze(-2))
        worst_moving = min(worst_moving, float(gap[moving_pair].min()))
        worst_static = min(worst_static, float(gap[static_pair].min()))
        td = next_root
    return outcomes, worst_moving, worst_static


def test_random_rollout_done_reasons_and_crowd_overlap():
    """B = 64 default scenes, 200 steps: every done reason occurs, and ORCA keeps the crowd apart.

    Bounds. ORCA has no collision resolution: a pair overlaps only after an infeasible step, where
    LP3 minimises the largest violation, and the collision branch then pushes the pair apart. RVO2's
    own densest reference scene (25 agents, LP3 in 37 of 40 steps) overlaps by 0.017 m. Our default
    scene crosses 24 entities of up to 0.6 m radius at up to 1.5 m/s through an 11 m square, so LP3
    is frequent at the centre: we measured worst overlaps of 0.06 m without obstacles and 0.10 m
    with them (the three discs make the central LPs tighter). We assert 0.15 m — well below the
    smallest radius sum (0.2 m, two children), i.e. entities never pass through one another — and,
    on a scene of RVO2's density (4 of each type), the reference's own 0.03 m. Static discs take no
    share of the avoidance (full responsibility), but their lines are as soft as the others in LP3,
    so a moving entity squeezed by the crowd can press into one: measured 0.06 m, asserted 0.1 m."""
    outcomes, worst_moving, worst_static = crowd_rollout(make_env(64), 200)
    assert outcomes[Outcome.SUCCESS] > 0 and outcomes[Outcome.COLLISION] > 0 and outcomes[Outcome.TIMEOUT] > 0
    assert worst_moving >= -0.15, worst_moving
    assert worst_static >= -0.1, worst_static
    _, moderate_moving, _ = crowd_rollout(make_env(64, entities=small_entities(4, obstacles=3)), 200)
    assert moderate_moving >= -0.03, moderate_moving


def test_episode_info_on_collision():
    """A robot parked in front of an obstacle's disc collides with it, and info names the type."""
    ents = replace(small_entities(0, obstacles=1), obstacle=EntityTypeConfig([1, 1], [0.5, 0.5], [0.0, 0.0]))
    env = make_env(2, entities=ents)
    td = env.reset()
    # Move the robot next to the obstacle, then head straight into it.
    obstacle = td["entities", "position"][:, 0]
    env._state["robot_position"] = obstacle - torch.tensor([0.0, 0.85])
    td = env._observation(env._state)
    td["action"] = torch.full((2,), 1 + 5 * 4 + 4)  # heading π/2 at full speed: 0.15 m per step
    nxt = env.step(td)["next"]
    assert nxt["terminated"].all() and not nxt["truncated"].any()
    assert (nxt["info", "outcome"] == Outcome.COLLISION).all()
    assert (nxt["info", "collided_type"] == EntityType.OBSTACLE).all()
    # R_coll(obstacle) + R_prox, with R_prox = 1 − d_g/d_max and d_max = 10 m (start to goal)
    expected = -0.5 + 1 - nxt["info", "goal_distance"] / 10.0
    assert torch.allclose(nxt["reward"].squeeze(-1), expected, atol=1e-6)


def test_timeout_truncates():
    cfg = replace(EnvConfig(), time_limit=11.0)
    env = make_env(3, cfg=cfg, entities=small_entities(0))
    td = env.reset()
    for _ in range(44):
        td["action"] = torch.zeros(3, dtype=torch.int64)
        out = env.step(td)
        td = out["next"]
    assert td["truncated"].all() and not td["terminated"].any()
    assert (td["info", "outcome"] == Outcome.TIMEOUT).all()


def test_visible_robot_is_avoided():
    """With ``robot_visible`` the crowd treats the robot as an ORCA neighbour and gives it room."""

    def min_gap(visible: bool) -> float:
        cfg = replace(EnvConfig(), robot_visible=visible)
        env = make_env(16, cfg=cfg)
        td = env.reset()
        worst = math.inf
        for _ in range(60):
            td["action"] = torch.zeros(16, dtype=torch.int64)  # the robot stands still at its start
            td = env.step(td)["next"]
            surf = (
                torch.linalg.vector_norm(
                    td["entities", "position"] - td["robot", "position"].unsqueeze(1), dim=-1
                )
                - td["entities", "radius"]
                - td["robot", "radius"].unsqueeze(-1)
            )
            surf = torch.where(td["entities", "present"], surf, torch.inf)
            worst = min(worst, float(surf.min()))
        return worst

    assert min_gap(True) > -0.02
    assert min_gap(False) < min_gap(True)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"split": "holdout"}, "split"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"cfg": replace(EnvConfig(), time_step=-0.1)}, "env.time_step"),
        ({"cfg": replace(EnvConfig(), time_limit=0.1)}, "env.time_limit"),
        ({"cfg": replace(EnvConfig(), num_envs=0)}, "env.num_envs"),
        (
            {"cfg": replace(EnvConfig(), orca=OrcaConfig(static_responsibility="most"))},
            "static_responsibility",
        ),
        ({"cfg": replace(EnvConfig(), orca=OrcaConfig(time_horizon=0.0))}, "env.orca.time_horizon"),
    ],
)
def test_bad_settings_name_the_key(kwargs, match):
    cfg = kwargs.pop("cfg", None)
    num_envs = None if cfg is not None and cfg.num_envs == 0 else 2
    with pytest.raises(ValueError, match=match):
        CrowdNavEnv(cfg or EnvConfig(), EntitiesConfig(), RewardConfig(), num_envs=num_envs, **kwargs)


def test_simulator_state_roundtrip_continues_exactly():
    env_a = make_env(4)
    td = env_a.reset()
    td["action"] = torch.full((4,), 7)
    td = env_a.step(td)["next"]
    saved = env_a.simulator_state()
    td["action"] = torch.full((4,), 12)
    expected = env_a.step(td.clone())["next"]

    env_b = make_env(4)
    env_b.restore_simulator_state(saved)
    td_b = env_b.reset()
    assert torch.equal(td_b["entities", "position"], td["entities", "position"])
    td_b["action"] = torch.full((4,), 12)
    got = env_b.step(td_b)["next"]
    assert torch.equal(got["entities", "position"], expected["entities", "position"])
    assert torch.equal(got["reward"], expected["reward"])


@pytest.mark.cuda
def test_env_on_cuda_matches_cpu():
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device on this machine")
    cpu, gpu = make_env(8), make_env(8, device="cuda")
    a, b = cpu.reset(), gpu.reset()
    for _ in range(20):
        a["action"] = torch.full((8,), 1 + 5 * 4 + 4)
        b["action"] = a["action"].cuda()
        a, b = cpu.step(a)["next"], gpu.step(b)["next"]
        assert torch.allclose(a["entities", "position"], b["entities", "position"].cpu(), atol=1e-4)
