"""The reward functions (docs/design.md §3.5, paper eq. reward_function) with hand-computed numbers.

Defaults in these tests: Δt = 0.25 s, t_max = 35 s, d_max = 10 m, robot radius 0.3 m. Rewards are
float32, so O(1) values are compared to 1e-6.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from ebcadrl.config import CONF_DIR
from ebcadrl.sim.entities import NUM_ENTITY_TYPES, TYPE_NAMES, EntityType
from ebcadrl.sim.reward import (
    CollisionPenalty,
    Discomfort,
    DiscomfortByType,
    Outcome,
    RewardConfig,
    RewardFunction,
    validate_reward,
)

INF = math.inf
DT, T_MAX, D_MAX, R = 0.25, 35.0, 10.0, 0.3
TOL = 1e-6


def reward_option(name: str) -> RewardConfig:
    """The ``reward`` option ``name`` of ``conf/`` (where the SARL and SARL-GP weights are written) on
    ``RewardConfig``'s defaults (EB-CADRL's)."""
    stated = OmegaConf.load(Path(CONF_DIR) / "reward" / f"{name}.yaml")
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(RewardConfig), stated))


def dists(adult=INF, bicycle=INF, child=INF, obstacle=INF) -> torch.Tensor:
    return torch.tensor([adult, bicycle, child, obstacle])


def step(rf: RewardFunction, d: torch.Tensor, *, goal=5.0, t=5.0, d_max=D_MAX, radius=R):
    out = rf(d, torch.tensor(goal), torch.tensor(t), torch.tensor(d_max), torch.tensor(radius))
    return out.reward.item(), Outcome(out.outcome.item()), out.collided_type.item(), out.discomfort.item()


@pytest.fixture
def eb() -> RewardFunction:
    return RewardFunction(RewardConfig(), time_step=DT, time_limit=T_MAX)


# --- branch 1: timeout -------------------------------------------------------------------------------


def test_timeout_gives_proximity_reward(eb):
    # R_prox = 1 − 4/10
    assert step(eb, dists(adult=1.0), goal=4.0, t=35.0) == (
        pytest.approx(0.6, abs=TOL),
        Outcome.TIMEOUT,
        -1,
        False,
    )
    # past t_max as well
    assert step(eb, dists(), goal=7.5, t=40.0)[:2] == (pytest.approx(0.25, abs=TOL), Outcome.TIMEOUT)
    # just before t_max it is still running
    assert step(eb, dists(), goal=4.0, t=34.75)[:2] == (0.0, Outcome.RUNNING)


def test_timeout_beats_collision_and_discomfort(eb):
    assert step(eb, dists(child=-0.2), goal=4.0, t=35.0) == (
        pytest.approx(0.6, abs=TOL),
        Outcome.TIMEOUT,
        -1,
        False,
    )
    assert step(eb, dists(child=0.1), goal=4.0, t=35.0) == (
        pytest.approx(0.6, abs=TOL),
        Outcome.TIMEOUT,
        -1,
        False,
    )


def test_goal_at_t_max_is_success_without_time_bonus(eb):
    # "t ≥ t_max and not at goal": at the goal the success branch applies, with R_time(35) = 0.
    assert step(eb, dists(), goal=0.1, t=35.0)[:2] == (pytest.approx(1.0, abs=TOL), Outcome.SUCCESS)


def test_timeout_without_proximity_uses_timeout_value():
    rf = RewardFunction(RewardConfig(proximity=False, timeout=-0.3), time_step=DT, time_limit=T_MAX)
    assert step(rf, dists(), goal=4.0, t=35.0)[:2] == (pytest.approx(-0.3, abs=TOL), Outcome.TIMEOUT)
    # and collisions then get R_coll alone
    assert step(rf, dists(bicycle=-0.1), goal=4.0)[:3] == (pytest.approx(-1.5, abs=TOL), Outcome.COLLISION, 1)


# --- branch 2: collision -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("etype", "penalty"),
    [
        (EntityType.ADULT, -1.0),
        (EntityType.BICYCLE, -1.5),
        (EntityType.CHILD, -2.0),
        (EntityType.OBSTACLE, -0.5),
    ],
)
def test_collision_per_type(eb, etype, penalty):
    d = dists(**{TYPE_NAMES[etype]: -0.05})
    # R_coll(e) + R_prox with R_prox = 1 − 5/10 = 0.5
    assert step(eb, d, goal=5.0) == (
        pytest.approx(penalty + 0.5, abs=TOL),
        Outcome.COLLISION,
        int(etype),
        False,
    )


def test_touching_counts_as_collision(eb):
    assert step(eb, dists(adult=0.0, child=3.0), goal=2.0)[:3] == (
        pytest.approx(-1.0 + 0.8, abs=TOL),
        Outcome.COLLISION,
        0,
    )


def test_collision_type_is_the_argmin_with_ties_to_lowest_id(eb):
    # The deepest overlap decides (the release would pick the child by priority; we follow the paper).
    assert step(eb, dists(adult=-0.2, child=-0.05), goal=5.0)[:3] == (
        pytest.approx(-0.5, abs=TOL),
        Outcome.COLLISION,
        0,
    )
    assert step(eb, dists(bicycle=-0.1, child=-0.1, obstacle=-0.1), goal=5.0)[2] == EntityType.BICYCLE


def test_collision_beats_goal(eb):
    assert step(eb, dists(obstacle=-0.01), goal=0.1, t=5.0)[:3] == (
        pytest.approx(-0.5 + 0.99, abs=TOL),
        Outcome.COLLISION,
        3,
    )


# --- branch 3: success and R_time --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("t", "expected"),
    [(5.0, 2.0), (9.75, 2.0), (10.0, 2.0), (22.5, 1.5), (34.0, 1.0 + 1.0 / 25.0), (34.75, 1.01)],
)
def test_success_with_time_bonus(eb, t, expected):
    assert step(eb, dists(adult=0.05), goal=0.29, t=t) == (
        pytest.approx(expected, abs=TOL),
        Outcome.SUCCESS,
        -1,
        False,
    )


def test_goal_is_strictly_inside_the_radius(eb):
    assert step(eb, dists(), goal=0.3)[:2] == (0.0, Outcome.RUNNING)
    assert step(eb, dists(), goal=0.5, radius=0.6)[1] == Outcome.SUCCESS


def test_time_reward_three_regions(eb):
    t = torch.tensor([0.0, 9.99, 10.0, 15.0, 30.0, 35.0, 50.0])
    want = torch.tensor([1.0, 1.0, 1.0, 20 / 25, 5 / 25, 0.0, 0.0])
    torch.testing.assert_close(eb.time_reward(t), want, rtol=0, atol=TOL)


# --- branch 4: discomfort ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("etype", "d", "expected"),
    [
        (EntityType.ADULT, 0.06, (0.06 - 0.1) * 0.5 * DT),
        (EntityType.BICYCLE, 0.1, (0.1 - 0.2) * 1.0 * DT),
        (EntityType.CHILD, 0.15, (0.15 - 0.2) * 1.0 * DT),
    ],
)
def test_discomfort_per_type(eb, etype, d, expected):
    assert step(eb, dists(**{TYPE_NAMES[etype]: d})) == (
        pytest.approx(expected, abs=1e-8),
        Outcome.RUNNING,
        -1,
        True,
    )


def test_no_discomfort_for_obstacles_or_outside_the_distance(eb):
    assert step(eb, dists(obstacle=0.01)) == (0.0, Outcome.RUNNING, -1, False)
    assert step(eb, dists(adult=0.1)) == (0.0, Outcome.RUNNING, -1, False)  # strict <
    assert step(eb, dists(adult=0.12)) == (0.0, Outcome.RUNNING, -1, False)


def test_discomfort_looks_only_at_the_closest_type(eb):
    # The closest is an adult at 0.15 m (outside its 0.1 m); the child at 0.18 m (inside its 0.2 m) is
    # not the argmin, so no discomfort.
    assert step(eb, dists(adult=0.15, child=0.18)) == (0.0, Outcome.RUNNING, -1, False)
    # An adult at 0.05 m with a bicycle at 0.19 m: the adult's terms apply.
    assert step(eb, dists(adult=0.05, bicycle=0.19))[0] == pytest.approx((0.05 - 0.1) * 0.5 * DT, abs=1e-8)


def test_goal_beats_discomfort(eb):
    assert step(eb, dists(child=0.01), goal=0.2, t=5.0)[:2] == (pytest.approx(2.0, abs=TOL), Outcome.SUCCESS)


# --- branch 5 and outputs ----------------------------------------------------------------------------


def test_nothing_happens(eb):
    d = dists(adult=1.0, bicycle=0.5, child=0.9, obstacle=2.0)
    out = eb(d, torch.tensor(3.0), torch.tensor(5.0), torch.tensor(D_MAX), torch.tensor(R))
    assert out.reward.item() == 0.0 and out.outcome.item() == Outcome.RUNNING
    assert out.collided_type.item() == -1 and out.closest_type.item() == EntityType.BICYCLE
    assert out.reward.dtype == torch.float32 and out.outcome.dtype == torch.int64
    assert out.collided_type.dtype == torch.int64 and out.closest_type.dtype == torch.int64
    assert out.discomfort.dtype == torch.bool
    # no entity at all: closest_type −1
    assert eb(dists(), 3.0, 5.0, D_MAX, R).closest_type.item() == -1


# --- other reward functions --------------------------------------------------------------------------


def test_sarl_reward():
    # t_pref is unused without the time bonus
    rf = RewardFunction(reward_option("sarl"), time_step=DT, time_limit=5.0)
    for etype in EntityType:
        name = TYPE_NAMES[etype]
        assert step(rf, dists(**{name: -0.1}), goal=5.0, t=1.0)[:3] == (
            pytest.approx(-0.25, abs=TOL),
            Outcome.COLLISION,
            int(etype),
        )
        assert step(rf, dists(**{name: 0.15}), t=1.0) == (
            pytest.approx((0.15 - 0.2) * 0.5 * DT, abs=1e-8),
            Outcome.RUNNING,
            -1,
            True,
        )
    assert step(rf, dists(), goal=0.1, t=4.5)[:2] == (pytest.approx(1.0, abs=TOL), Outcome.SUCCESS)
    assert step(rf, dists(), goal=4.0, t=5.0)[:2] == (0.0, Outcome.TIMEOUT)


def test_sarl_gp_reward():
    rf = RewardFunction(reward_option("sarl_gp"), time_step=DT, time_limit=T_MAX)
    for etype in EntityType:
        name = TYPE_NAMES[etype]
        assert step(rf, dists(**{name: -0.1}), goal=5.0)[:3] == (
            pytest.approx(-0.25 + 0.5, abs=TOL),
            Outcome.COLLISION,
            int(etype),
        )
        assert step(rf, dists(**{name: 0.05})) == (
            pytest.approx((0.05 - 0.1) * 0.5 * DT, abs=1e-8),
            Outcome.RUNNING,
            -1,
            True,
        )
        assert step(rf, dists(**{name: 0.15})) == (0.0, Outcome.RUNNING, -1, False)
    assert step(rf, dists(), goal=0.1, t=22.5)[:2] == (pytest.approx(1.5, abs=TOL), Outcome.SUCCESS)
    assert step(rf, dists(), goal=2.0, t=35.0)[:2] == (pytest.approx(0.8, abs=TOL), Outcome.TIMEOUT)


# --- batching ----------------------------------------------------------------------------------------


def test_broadcasts_over_lookahead_batch(eb):
    g = torch.Generator().manual_seed(0)
    b, a = 3, 81
    # Distances spread over collision, discomfort and free space; goals around the radius; times around
    # t_pref and t_max, so every branch occurs.
    d = torch.rand(b, a, NUM_ENTITY_TYPES, generator=g) * 0.6 - 0.1
    d[torch.rand(b, a, NUM_ENTITY_TYPES, generator=g) < 0.3] = INF
    goal = torch.rand(b, a, generator=g) * 0.6
    time = torch.tensor([[5.0], [20.0], [35.0]])  # [B, 1]
    d_max = torch.tensor([[10.0], [8.0], [12.0]])
    radius = torch.tensor([[0.3], [0.25], [0.3]])
    out = eb(d, goal, time, d_max, radius)
    for field in out:
        assert field.shape == (b, a)
    seen = set()
    for i in range(b):
        for k in range(a):
            single = eb(d[i, k], goal[i, k], time[i, 0], d_max[i, 0], radius[i, 0])
            for name, x, y in zip(out._fields, out, single, strict=True):
                assert x[i, k] == y, (name, i, k)
            seen.add((single.outcome.item(), single.discomfort.item()))
    assert seen == {(0, False), (0, True), (1, False), (2, False), (3, False)}


@pytest.mark.cuda
def test_runs_on_cuda():
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    rf = RewardFunction(RewardConfig(), time_step=DT, time_limit=T_MAX, device="cuda")
    d = dists(child=-0.1).cuda().expand(2, 81, 4)
    out = rf(d, torch.full((2, 81), 5.0, device="cuda"), 5.0, D_MAX, R)
    assert out.reward.is_cuda
    torch.testing.assert_close(out.reward.cpu(), torch.full((2, 81), -1.5))


# --- configuration -----------------------------------------------------------------------------------


def test_hydra_dotted_overrides():
    base = OmegaConf.create({"reward": OmegaConf.structured(RewardConfig)})
    cfg = OmegaConf.merge(
        base, OmegaConf.from_dotlist(["reward.collision.child=-4", "reward.discomfort.bicycle.distance=0.3"])
    )
    reward = OmegaConf.to_object(cfg.reward)
    assert isinstance(reward, RewardConfig) and isinstance(reward.discomfort.bicycle, Discomfort)
    assert reward.collision.child == -4.0 and reward.discomfort.bicycle.distance == 0.3
    assert reward.discomfort.bicycle.penalty == 1.0 and reward.collision.adult == -1.0
    with pytest.raises(Exception, match="collison"):  # typo in a key is an error at merge time
        OmegaConf.merge(base, OmegaConf.from_dotlist(["reward.collison.child=-4"]))
    # A DictConfig works as well as the dataclass.
    rf = RewardFunction(cfg.reward, time_step=DT, time_limit=T_MAX)
    assert step(rf, dists(child=-0.1), goal=5.0)[0] == pytest.approx(-4.0 + 0.5, abs=TOL)


def test_presets_differ_where_the_paper_says():
    eb, sarl, gp = reward_option("eb_cadrl"), reward_option("sarl"), reward_option("sarl_gp")
    assert eb == RewardConfig()
    assert eb.collision == CollisionPenalty(-1.0, -1.5, -2.0, -0.5)
    assert eb.discomfort == DiscomfortByType(
        Discomfort(0.1, 0.5), Discomfort(0.2, 1.0), Discomfort(0.2, 1.0), Discomfort(0.0, 0.0)
    )
    assert (eb.time_bonus, eb.proximity, eb.t_pref, eb.success) == (True, True, 10.0, 1.0)
    assert (sarl.time_bonus, sarl.proximity, sarl.timeout) == (False, False, 0.0)
    assert (gp.time_bonus, gp.proximity) == (True, True)
    for cfg in (eb, sarl, gp):
        validate_reward(cfg)


@pytest.mark.parametrize(
    ("override", "key"),
    [
        (
            {"discomfort": DiscomfortByType(bicycle=Discomfort(-0.1, 1.0))},
            "reward.discomfort.bicycle.distance",
        ),
        ({"discomfort": DiscomfortByType(child=Discomfort(0.2, -1.0))}, "reward.discomfort.child.penalty"),
        ({"collision": CollisionPenalty(adult=0.5)}, "reward.collision.adult"),
        ({"collision": CollisionPenalty(obstacle=math.nan)}, "reward.collision.obstacle"),
        ({"t_pref": 0.0}, "reward.t_pref"),
        ({"t_pref": -3.0}, "reward.t_pref"),
        ({"success": math.inf}, "reward.success"),
        ({"timeout": "zero"}, "reward.timeout"),
    ],
)
def test_validation_names_the_key(override, key):
    cfg = RewardConfig(**override)
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        validate_reward(cfg)
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        RewardFunction(cfg, time_step=DT, time_limit=T_MAX)


def test_validation_prefix_and_time_limits():
    with pytest.raises(ValueError, match=r"env\.reward\.t_pref"):
        validate_reward(RewardConfig(t_pref=0.0), prefix="env.reward")
    with pytest.raises(ValueError, match=r"reward\.t_pref"):
        RewardFunction(RewardConfig(t_pref=35.0), time_step=DT, time_limit=35.0)
    with pytest.raises(ValueError, match="time_step"):
        RewardFunction(RewardConfig(), time_step=0.0, time_limit=T_MAX)
    RewardFunction(RewardConfig(t_pref=35.0, time_bonus=False), time_step=DT, time_limit=35.0)


# --- the authors' release ----------------------------------------------------------------------------


def test_recorded_step_rewards_from_their_dmin(ebcadrl_reference):
    """The release's recorded rewards recomputed from its recorded per-type ``dmin``.

    None of the recorded steps is a collision, success or timeout, so d_max (10 m there, start-to-goal
    here) and the collision scan order do not enter; the release has no obstacle distance in ``dmin``.
    """
    data = json.loads((ebcadrl_reference / "rollouts.json").read_text())
    rf = RewardFunction(RewardConfig(), time_step=DT, time_limit=T_MAX)
    d, goal, time, want, too_close = [], [], [], [], []
    for rollout in data["rollouts"]:
        for s in rollout["steps"]:
            d.append([s["dmin"]["adult"], s["dmin"]["bicycle"], s["dmin"]["child"], INF])
            goal.append(math.dist(s["robot_after"][:2], (0.0, 5.0)))
            time.append((s["t"] + 1) * DT)
            want.append(s["reward"])
            too_close.append(s["info"] == "Too close")
    out = rf(torch.tensor(d), torch.tensor(goal), torch.tensor(time), 10.0, R)
    assert sum(too_close) == 2  # the file has two discomfort steps
    assert out.discomfort.tolist() == too_close
    assert (out.outcome == Outcome.RUNNING).all()
    # float32 rewards of magnitude < 0.05
    torch.testing.assert_close(
        out.reward.double(), torch.tensor(want, dtype=torch.float64), rtol=0, atol=1e-8
    )
