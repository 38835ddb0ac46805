"""Walls in the scene (issue 25 item 2): placement and its errors, the crowd's RVO2 obstacles, the robot's
swept collision, the policy's view discs, reward and CR(O), rendering, partial resets."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from ebcadrl.metrics import EpisodeTracker, summarize
from ebcadrl.policy.lookahead import candidate_inputs
from ebcadrl.sim.entities import EntitiesConfig, EntityType, RobotConfig
from ebcadrl.sim.env import CrowdNavEnv, EnvConfig
from ebcadrl.sim.geometry import swept_rectangle_distance
from ebcadrl.sim.orca import orca_velocities
from ebcadrl.sim.reward import Outcome, RewardConfig
from ebcadrl.sim.scenarios import ScenarioConfig, WallConfig, sample_scenes, wall_view_slots
from ebcadrl.sim.transition import observation_walls
from ebcadrl.sim.walls import max_wall_edges, wall_obstacles
from ebcadrl.viz.drawing import save_snapshot
from ebcadrl.viz.episode import episode_from_steps

RELEASE_VIEW = {"view_radius": 0.7071, "view_offsets": [-0.7929, 0.6213]}


def _env(walls: WallConfig, *, num_envs: int = 4, action_mode: str = "discrete") -> CrowdNavEnv:
    cfg = EnvConfig()
    cfg.scenario = ScenarioConfig(walls=walls)
    return CrowdNavEnv(cfg, EntitiesConfig(), RewardConfig(), num_envs=num_envs, action_mode=action_mode)


def _box_distance(p: torch.Tensor, center: torch.Tensor, half: torch.Tensor) -> torch.Tensor:
    """Point [..., 2] to rectangles [..., W, 2]: [..., W] (m)."""
    return torch.linalg.vector_norm(((p.unsqueeze(-2) - center).abs() - half).clamp_min(0), dim=-1)


# ------------------------------------------------------------------------------------------- placement


@pytest.mark.parametrize("orientation", ["horizontal", "vertical", "random"])
def test_walls_are_placed_as_configured(orientation):
    walls = WallConfig(count=3, length=3.0, width=1.0, orientation=orientation)
    scenario, robot = ScenarioConfig(walls=walls), RobotConfig()
    td = sample_scenes(torch.arange(64), seed=3, entities=EntitiesConfig(), robot=robot, scenario=scenario)
    center, half = td["wall_center"], td["wall_half_size"]
    assert center.shape == half.shape == (64, 3, 2)
    long_x = half[..., 0] == 1.5
    assert bool((long_x | (half[..., 1] == 1.5)).all()) and bool((half.amin(-1) == 0.5).all())
    if orientation != "random":
        assert bool(long_x.all()) == (orientation == "horizontal") and bool((~long_x).all()) == (
            orientation == "vertical")
    else:
        assert 0.3 < float(long_x.double().mean()) < 0.7
    h = scenario.square_width / 2
    assert bool(((center.abs() + half) <= h + 1e-6).all())  # inside the square
    reach = robot.radius + scenario.spawn_margin
    for key in ("robot_position", "robot_goal"):
        assert bool((_box_distance(td[key], center, half) >= reach - 1e-6).all())
    moving = td["present"] & ~td["static"]
    for key in ("position", "goal"):
        d = _box_distance(td[key], center.unsqueeze(1), half.unsqueeze(1)).amin(-1) - td["radius"]
        assert bool((d[moving] >= scenario.spawn_margin - 1e-5).all())
    # The view discs: 5 per wall along the long axis, radius width / 2, inside their wall.
    view = wall_view_slots(EntitiesConfig(), scenario)
    assert int(view.sum()) == 15 and bool(view[-15:].all())
    discs = td["position"][:, view].reshape(64, 3, 5, 2)
    offsets = torch.tensor([-1.0, -0.5, 0.0, 0.5, 1.0])
    rel = discs - center[:, :, None]
    along = torch.where(long_x[..., None], rel[..., 0], rel[..., 1])
    across = torch.where(long_x[..., None], rel[..., 1], rel[..., 0])
    assert torch.allclose(along, offsets.expand_as(along), atol=1e-5) and bool((across == 0).all())
    assert bool((td["radius"][:, view] == 0.5).all())
    assert bool((td["type"][:, view] == EntityType.OBSTACLE).all())


def test_release_view_discs_are_configurable():
    walls = WallConfig(count=2, orientation="horizontal", **RELEASE_VIEW)
    scenario = ScenarioConfig(walls=walls)
    td = sample_scenes(torch.arange(8), seed=0, entities=EntitiesConfig(), robot=RobotConfig(),
                       scenario=scenario)
    view = wall_view_slots(EntitiesConfig(), scenario)
    assert int(view.sum()) == 4
    discs = td["position"][:, view].reshape(8, 2, 2, 2)
    dx = discs[..., 0] - td["wall_center"][:, :, None, 0]
    assert torch.allclose(dx, torch.tensor([-0.7929, 0.6213]).expand_as(dx), atol=1e-5)
    assert torch.allclose(td["radius"][:, view], torch.tensor(0.7071))


def _no_entities() -> EntitiesConfig:
    ent = EntitiesConfig()
    for tc in (ent.adult, ent.bicycle, ent.child, ent.obstacle):
        tc.count = [0, 0]
    return ent


BAD_WALLS = {
    "zero length": (WallConfig(count=1, length=0.0), {}, "scenario.walls.length"),
    "zero width": (WallConfig(count=1, width=0.0), {}, "scenario.walls.width"),
    "orientation": (WallConfig(count=1, orientation="diagonal"), {}, "scenario.walls.orientation"),
    "view radius": (WallConfig(count=1, view_radius=0.0), {}, "scenario.walls.view_radius"),
    # A 3.8 m x 3.8 m wall in a 4 m square covers the robot's start (0, -1.8) wherever it goes.
    "covers the start": (
        WallConfig(count=1, length=3.8, width=3.8),
        {"square_width": 4.0, "max_attempts": 5, "robot": RobotConfig(start=[0.0, -1.8], goal=[0.0, 1.8]),
         "entities": _no_entities()},
        r"could not place wall 0 .*scenario\.walls \(count=1, length=3\.8, width=3\.8\) clear of the robot",
    ),
    # Walls along every side leave no start on the perimeter.
    "no room for the crowd": (
        WallConfig(count=6, length=10.0, width=0.6),
        {"max_attempts": 5, "robot": RobotConfig(start=[0.0, 0.0], goal=[1.0, 0.0])},
        r"could not place the start and goal of .*scenario\.walls \(count=6",
    ),
}


@pytest.mark.parametrize("name", list(BAD_WALLS))
def test_bad_walls_are_refused_naming_the_key(name):
    walls, extra, match = BAD_WALLS[name]
    extra = dict(extra)
    robot, entities = extra.pop("robot", RobotConfig()), extra.pop("entities", EntitiesConfig())
    scenario = replace(ScenarioConfig(walls=walls), **extra)
    with pytest.raises(ValueError, match=match):
        sample_scenes(torch.arange(4), seed=0, entities=entities, robot=robot, scenario=scenario)


# ------------------------------------------------------------------------------------------- the crowd


@pytest.mark.parametrize("seen", [True, False])
def test_the_crowd_never_enters_a_wall_it_sees(seen):
    env = _env(WallConfig(count=3, seen_by_crowd=seen), num_envs=16, action_mode="velocity")
    td = env.reset()
    worst = math.inf
    for _ in range(300):  # two episodes and more per row (autoreset)
        td["action"] = torch.zeros(16, 2)
        _, td = env.step_and_maybe_reset(td)
        s = env._state
        moving = s["ent_present"] & ~s["ent_static"]
        d = _box_distance(s["ent_position"], s["wall_center"].unsqueeze(1), s["wall_half_size"].unsqueeze(1))
        worst = min(worst, float((d.amin(-1) - s["ent_radius"])[moving].min()))
    if seen:
        assert worst >= 0.0  # ORCA keeps its 1 cm pad: the discs stay outside
    else:
        assert worst < -0.1  # the release's crowd: it walks through


def test_padding_the_obstacle_set_keeps_the_bits():
    env = _env(WallConfig(count=3), num_envs=4)
    env.reset()
    s = env._state
    tight = wall_obstacles(s["wall_center"], s["wall_half_size"])
    from ebcadrl.sim.orca_obstacles import polygon_obstacles
    from ebcadrl.sim.walls import wall_polygons

    raw = polygon_obstacles(wall_polygons(s["wall_center"], s["wall_half_size"]))
    assert raw.num_edges < tight.num_edges == max_wall_edges(3) == 60
    n = s["ent_position"].shape[1]
    args = (s["ent_position"], torch.randn(4, n, 2) * 0.3, torch.randn(4, n, 2), s["ent_radius"] + 0.01,
            torch.full((4, n), 1.0))
    kw = {"time_step": 0.25, "neighbor_dist": 10.0, "max_neighbors": 10, "time_horizon": 5.0,
          "present": s["ent_present"] & ~env._wall_view, "time_horizon_obst": 5.0}
    assert torch.equal(orca_velocities(*args, obstacles=raw, **kw),
                       orca_velocities(*args, obstacles=tight, **kw))


def test_edge_bound_holds_for_crowded_overlapping_walls():
    scenario = ScenarioConfig(square_width=6.0, walls=WallConfig(count=4, length=3.0, width=1.0))
    ent = _no_entities()
    robot = RobotConfig(start=[0.0, -2.9], goal=[0.0, 2.9])
    td = sample_scenes(torch.arange(200), seed=0, entities=ent, robot=robot, scenario=scenario)
    from ebcadrl.sim.orca_obstacles import polygon_obstacles
    from ebcadrl.sim.walls import wall_polygons

    raw = polygon_obstacles(wall_polygons(td["wall_center"], td["wall_half_size"]))
    assert int(raw.present.sum(-1).max()) > 16  # the tree cut some edges
    assert raw.num_edges <= max_wall_edges(4)


# ------------------------------------------------------------------------------------------- the robot


def test_swept_rectangle_distance():
    center, half = torch.tensor([0.0, 0.0]), torch.tensor([1.0, 0.5])
    # Through the corner (1, 0.5) between two positions 0.35 m outside the wall: a collision.
    a0, a1 = torch.tensor([0.6, 0.85]), torch.tensor([1.35, 0.1])
    assert float(swept_rectangle_distance(a0, a0, center, half, 0.3)) == pytest.approx(0.05, abs=1e-6)
    assert float(swept_rectangle_distance(a1, a1, center, half, 0.3)) == pytest.approx(0.05, abs=1e-6)
    assert float(swept_rectangle_distance(a0, a1, center, half, 0.3)) == pytest.approx(-0.3)
    # Past the corner: the least distance is the corner's to the segment.
    b0, b1 = torch.tensor([0.8, 1.0]), torch.tensor([1.5, 0.3])
    past = float(swept_rectangle_distance(b0, b1, center, half, 0.0))
    assert past == pytest.approx(0.3 / math.sqrt(2), abs=1e-6)
    # Against dense sampling of random steps (inside, crossing, passing by, standing still).
    g = torch.Generator().manual_seed(0)
    p0 = (torch.rand(2000, 2, generator=g) * 2 - 1) * 2.5
    p1 = p0 + (torch.rand(2000, 2, generator=g) * 2 - 1) * torch.rand(2000, 1, generator=g) * 2
    p1[:100] = p0[:100]
    exact = swept_rectangle_distance(p0, p1, center, half, 0.0)
    s = torch.linspace(0, 1, 4001)[:, None, None]
    sampled = _box_distance(p0 + s * (p1 - p0), center[None], half[None]).squeeze(-1).amin(0)
    assert float((exact - sampled).abs().max()) < 2e-3 and bool((exact <= sampled + 1e-6).all())


def _corner_env() -> tuple[CrowdNavEnv, torch.Tensor]:
    """One row, every entity absent, one 2 m x 1 m wall at the origin, the robot 0.35 m off its corner."""
    env = _env(WallConfig(count=1, length=2.0, width=1.0, **RELEASE_VIEW), num_envs=1, action_mode="velocity")
    td = env.reset()
    s = env._state
    s["ent_present"] = env._wall_view.expand(1, -1).clone()  # only the view discs
    s["wall_center"] = torch.zeros(1, 1, 2)
    s["wall_half_size"] = torch.tensor([[[1.0, 0.5]]])
    view = env._wall_view
    s["ent_position"][:, view] = torch.tensor([[-0.7929, 0.0], [0.6213, 0.0]])
    s["ent_next_position"] = s["ent_position"].clone()
    s["robot_position"] = torch.tensor([[0.6, 0.85]])
    td = env._observation(s)
    return env, td


def test_a_step_through_a_wall_corner_is_an_obstacle_collision():
    env, td = _corner_env()
    # The release's view disc (radius 0.7071 at x = 0.6213) overlaps the robot: the view does not collide.
    gap = td["robot", "position"][0] - td["entities", "position"][0, -1]
    assert float(torch.linalg.vector_norm(gap)) < 0.7071 + float(td["robot", "radius"][0])
    td["action"] = torch.tensor([[3.0, -3.0]])  # to (1.35, 0.1): both ends 0.05 m clear of the wall
    start = td["robot", "position"].clone()
    out = env.step(td)["next"]
    tracker = EpisodeTracker(1, time_step=0.25, discount=0.9)
    summary = summarize(tracker.update(out, start), n_boot=0)
    assert summary["CR_obstacle"] == 1.0 and summary["CR"] == 1.0
    assert int(out["info", "outcome"]) == Outcome.COLLISION
    assert int(out["info", "collided_type"]) == EntityType.OBSTACLE
    assert float(out["info", "d_by_type"][0, EntityType.OBSTACLE]) == pytest.approx(-0.3)
    d_g = float(torch.linalg.vector_norm(out["robot", "position"][0] - out["robot", "goal"][0]))
    r_prox = 1 - d_g / float(out["d_max"])
    assert float(out["reward"]) == pytest.approx(RewardConfig().collision.obstacle + r_prox, abs=1e-6)
    # The lookahead scores the same move the same way.
    reward, outcome, _, _ = candidate_inputs(
        env.reward_fn, torch.tensor([[3.0, -3.0], [0.0, 0.6]]), td["robot", "position"], td["robot", "goal"],
        td["robot", "radius"], td["robot", "v_pref"], td["entities", "position"], td["entities", "velocity"],
        td["entities", "next_position"], td["entities", "next_velocity"], td["entities", "radius"],
        td["entities", "type"], td["entities", "present"], td["time"], td["d_max"], time_step=0.25,
        oracle=True, typed_features=True, **observation_walls(td))
    assert outcome[0].tolist() == [Outcome.COLLISION, Outcome.RUNNING]
    assert float(reward[0, 0]) == pytest.approx(float(out["reward"]), abs=1e-6)


def test_a_step_past_the_corner_is_not_a_collision():
    env, td = _corner_env()
    td["action"] = torch.tensor([[3.0, 0.0]])  # along y = 0.85: 0.05 m above the wall's top
    out = env.step(td)["next"]
    assert int(out["info", "outcome"]) == Outcome.RUNNING
    assert float(out["info", "d_by_type"][0, EntityType.OBSTACLE]) == pytest.approx(0.05, abs=1e-5)


# ------------------------------------------------------------------------------------- observation, resets


def test_observation_carries_the_walls_and_their_view_discs():
    env = _env(WallConfig(count=3), num_envs=2)
    td = env.reset()
    assert td["walls", "center"].shape == (2, 3, 2) and td["walls", "half_size"].shape == (2, 3, 2)
    view = td["entities", "wall_view"]
    assert int(view[0].sum()) == 15 and bool(td["entities", "present"][view].all())
    assert bool((td["entities", "type"][view] == EntityType.OBSTACLE).all())
    # Without walls the observation is as it was.
    plain = _env(WallConfig(count=0), num_envs=2)
    assert "walls" not in plain.observation_spec.keys()
    assert "wall_view" not in plain.observation_spec["entities"].keys()


def test_partial_reset_replaces_one_rows_walls():
    env = _env(WallConfig(count=3), num_envs=3)
    td = env.reset()
    before, obst = td["walls", "center"].clone(), env._obstacles
    td = env.reset(td.set("_reset", torch.tensor([[False], [True], [False]])))
    after, new = td["walls", "center"], env._obstacles
    assert torch.equal(after[[0, 2]], before[[0, 2]]) and not torch.equal(after[1], before[1])
    assert new.num_edges == obst.num_edges == max_wall_edges(3)
    fresh = wall_obstacles(env._state["wall_center"][1:2], env._state["wall_half_size"][1:2])
    for name in ("point1", "point2", "present", "left", "convex1"):
        assert torch.equal(getattr(new, name)[1], getattr(fresh, name)[0]), name
        assert torch.equal(getattr(new, name)[[0, 2]], getattr(obst, name)[[0, 2]]), name
    # And a restored simulator state rebuilds the same obstacles.
    saved = env.simulator_state()
    other = _env(WallConfig(count=3), num_envs=3)
    other.restore_simulator_state(saved)
    assert torch.equal(other._obstacles.point1, new.point1)


def test_render_a_scene_with_walls(tmp_path):
    env = _env(WallConfig(count=3), num_envs=1)
    rollout = env.rollout(4, break_when_any_done=False)
    episode = episode_from_steps([rollout[:, t] for t in range(rollout.shape[1])])
    assert episode.wall_center.shape == (3, 2)
    path = save_snapshot(episode, 0.5, tmp_path / "walls.png", dpi=50)
    assert path.exists() and path.stat().st_size > 1000
