"""env=release: each release behaviour is one key whose default is the paper's (docs/design.md §11).

Default scenes and rollouts are compared with digests taken from the code before these keys existed
(main at fb845b9), so that a change to the default world fails here.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from ebcadrl.compose import compose_config
from ebcadrl.sim.entities import EntitiesConfig, RobotConfig
from ebcadrl.sim.env import CrowdNavEnv, EnvConfig
from ebcadrl.sim.orca import unit_preferred_velocity
from ebcadrl.sim.reward import Outcome, RewardConfig, RewardFunction
from ebcadrl.sim.scenarios import ScenarioConfig, WallConfig, sample_scenes
from ebcadrl.sim.scene_file import load_scene_file
from ebcadrl.sim.wall_grid import wall_grid_hit

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "reference" / "ebcadrl"
SCENES = REFERENCE / "scenes.json"


def _digest(td) -> str:
    h = hashlib.sha256()
    for k in sorted(td.keys()):
        h.update(k.encode())
        h.update(td[k].contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _release(*extra: str):
    return OmegaConf.to_object(compose_config(["env=release", "entities=release", *extra]))


@pytest.mark.parametrize("walls, scene_digest, env_digest", [
    (0, "a961dfed74a6ea41", "81f7e27ebd9f43bd"),
    (3, "c6f4001972dd0b4f", "2cd89de9e3cba785"),
])
def test_default_world_is_unchanged(walls, scene_digest, env_digest):
    sc = ScenarioConfig(walls=WallConfig(count=walls))
    scenes = sample_scenes(torch.arange(6), seed=7, entities=EntitiesConfig(), robot=RobotConfig(),
                           scenario=sc)
    assert _digest(scenes) == scene_digest
    env = CrowdNavEnv(EnvConfig(num_envs=4, scenario=sc), EntitiesConfig(), RewardConfig(), split="test")
    td, g, rewards = env.reset(), torch.Generator().manual_seed(0), []
    for _ in range(6):
        td["action"] = torch.randint(0, 81, (4,), generator=g)
        td = env.step(td)["next"]
        rewards.append(td["reward"].flatten())
    blob = torch.stack(rewards).numpy().tobytes() + td["entities", "position"].numpy().tobytes()
    assert hashlib.sha256(blob).hexdigest()[:16] == env_digest


def _scenes(**walls_and_scenario):
    walls = {k: v for k, v in walls_and_scenario.items() if k != "spawn_apart"}
    sc = ScenarioConfig(walls=WallConfig(count=3, **walls),
                        spawn_apart=walls_and_scenario.get("spawn_apart", "all"))
    return sample_scenes(torch.arange(64), seed=3, entities=EntitiesConfig(), robot=RobotConfig(),
                         scenario=sc)


def test_lattice_walls_sit_on_the_grid_clear_of_the_robot_by_a_box():
    base, lattice = _scenes(), _scenes(placement="lattice")
    c = lattice["wall_center"].double()
    index = c / 0.1
    assert torch.allclose(index, index.round(), atol=1e-4)
    assert index.round().min() >= -45 and index.round().max() <= 44
    for name in ("robot_position", "robot_goal"):
        p = lattice[name].double()[:, None, :]
        reach = lattice["wall_half_size"].double() + 0.3 + 0.1
        assert ((p - c).abs() >= reach - 1e-6).any(-1).all()
    # attributes and sizes are drawn as before; only where the walls (and hence the crowd) go changes
    for key in ("radius", "v_pref", "present"):
        assert torch.equal(base[key], lattice[key])
    assert not torch.equal(base["wall_center"], lattice["wall_center"])


def test_same_type_spawning_checks_only_the_robot_and_its_own_type():
    base, mine = _scenes(), _scenes(spawn_apart="same_type")
    assert torch.equal(base["wall_center"], mine["wall_center"])  # walls are placed first, as before
    assert torch.equal(base["radius"], mine["radius"])
    types, p, r = mine["type"][0], mine["position"], mine["radius"]
    moving = types < 3
    d = torch.linalg.vector_norm(p[:, :, None] - p[:, None, :], dim=-1)
    reach = r[:, :, None] + r[:, None, :] + 0.1
    same = ((types[:, None] == types[None, :]) & moving[:, None] & moving[None, :]
            & ~torch.eye(len(types), dtype=bool))
    assert (d[:, same] >= reach[:, same] - 1e-6).all()
    to_robot = torch.linalg.vector_norm(p - mine["robot_position"][:, None], dim=-1)
    assert (to_robot[:, moving] >= (r + 0.4)[:, moving] - 1e-6).all()
    other = (types[:, None] != types[None, :]) & moving[:, None] & moving[None, :]
    assert (d[:, other] < reach[:, other]).any()  # other types may start closer: nothing keeps them apart


def test_grid_test_hand_cases():
    """A 3 m × 1 m wall centred at 0 fills cells 30..59 × 40..49 of the 9 m, 0.1 m grid; the robot
    (radius 0.3) sees cells k − 3 .. k + 2 around its cell k: a hit within 1.5 + 0.25 m along x and
    0.5 + 0.25 m along y."""
    center, half = torch.tensor([[[0.0, 0.0]]]), torch.tensor([[[1.5, 0.5]]])
    cases = {  # post-step position → hit
        (0.0, 0.0): True,
        (1.74, 0.0): True, (1.76, 0.0): False,
        (-1.74, 0.0): True, (-1.76, 0.0): False,
        (0.0, 0.74): True, (0.0, -0.76): False,
        (1.74, 0.74): True,  # a box: the corner counts (0.35 m from the rectangle's corner)
        (1.0, 0.8): False,
    }
    p = torch.tensor(list(cases.keys()))
    hit = wall_grid_hit(p, torch.full((len(cases),), 0.3), center.expand(len(cases), 1, 2),
                        half.expand(len(cases), 1, 2), size_m=9.0, resolution=0.1)
    assert hit.tolist() == list(cases.values())


def test_grid_test_matches_the_recorded_grids():
    scenes = json.loads(SCENES.read_text())["scenes"][:4]
    xs = torch.arange(-4.9, 4.9, 0.0731)
    p = torch.stack(torch.meshgrid(xs, xs, indexing="ij"), -1).reshape(-1, 2)
    for s in scenes:
        occ = torch.ones(90, 90, dtype=torch.bool)
        for ix, iy in s["grid"]["occupied_cells"]:
            occ[ix, iy] = False
        k = torch.round((p.double() + 4.5) / 0.1).long()
        expect = []
        for kx, ky in k.tolist():
            x0, x1, y0, y1 = max(kx - 3, 0), min(kx + 3, 90), max(ky - 3, 0), min(ky + 3, 90)
            expect.append(x1 > x0 and y1 > y0 and not bool(occ[x0:x1, y0:y1].all()))
        c = torch.tensor([w["center_m"] for w in s["walls"]])[None]
        h = torch.tensor([w["size_m"] for w in s["walls"]])[None] / 2
        hit = wall_grid_hit(p, torch.full((len(p),), 0.3), c, h, size_m=9.0, resolution=0.1)
        assert hit.tolist() == expect


def test_release_success_reward_and_clock():
    kw = dict(time_step=0.25, time_limit=35.0)
    paper, release = RewardFunction(RewardConfig(), **kw), RewardFunction(RewardConfig(), **kw, clock="start",
                                                                           success_proximity=True)
    far = torch.full((1, 4), math.inf)

    def reward(fn, goal_distance, end_time):
        out = fn(far, torch.tensor([goal_distance]), torch.tensor([end_time]), torch.tensor([10.0]), 0.3)
        return round(float(out.reward), 6), Outcome(int(out.outcome))

    # success, step 20 s → 20.25 s, d_g 0.2 m: 1 − 0.2/10 + (35 − 20)/25 against 1 + (35 − 20.25)/25
    assert reward(release, 0.2, 20.25) == (round(0.98 + 0.6, 6), Outcome.SUCCESS)
    assert reward(paper, 0.2, 20.25) == (round(1 + 0.59, 6), Outcome.SUCCESS)
    # the release's timeout is the step that starts at 35 s, and comes before the goal
    assert reward(release, 5.0, 35.0)[1] == Outcome.RUNNING
    assert reward(release, 5.0, 35.25) == (0.5, Outcome.TIMEOUT)
    assert reward(release, 0.1, 35.25) == (0.99, Outcome.TIMEOUT)
    assert reward(paper, 0.1, 35.25)[1] == Outcome.SUCCESS
    assert reward(paper, 5.0, 35.0) == (round(1 - 5.0 / 10, 6), Outcome.TIMEOUT)


def test_unit_preferred_velocity():
    p, g = torch.zeros(1, 3, 2), torch.tensor([[[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]]])
    assert torch.allclose(unit_preferred_velocity(p, g), torch.tensor([[[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]]]))


def test_scene_file_loads_the_reference_scenes_exactly():
    cfg = _release(f"env.scenes={SCENES}", "env.num_envs=20")
    env = CrowdNavEnv(cfg.env, cfg.entities, cfg.reward, split="test")
    td = env.reset()
    ref = json.loads(SCENES.read_text())["scenes"]
    f32 = lambda x: torch.tensor(x, dtype=torch.float64).float()  # noqa: E731
    for b, s in enumerate(ref):
        ent = td["entities"]
        assert torch.equal(td["robot", "position"][b], f32(s["robot"]["start"]))
        assert torch.equal(td["robot", "goal"][b], f32(s["robot"]["goal"]))
        assert torch.equal(ent["position"][b, :24], f32([h["start"] for h in s["humans"]]))
        assert torch.equal(ent["radius"][b, :24], f32([h["radius"] for h in s["humans"]]))
        assert torch.equal(ent["type"][b, :24], torch.tensor([h["type_id"] for h in s["humans"]]))
        assert torch.equal(td["walls", "center"][b], f32([w["center_m"] for w in s["walls"]]))
        assert torch.equal(td["walls", "half_size"][b], f32([w["size_m"] for w in s["walls"]]) / 2)
        circles = [[c["px"], c["py"]] for c in s["static_circles"]]
        view = ent["wall_view"][b]
        assert torch.allclose(ent["position"][b, view], f32(circles), atol=1e-6)
        assert torch.allclose(ent["radius"][b, view], f32([c["radius"] for c in s["static_circles"]]))
    assert torch.equal(td["d_max"], torch.full((20,), 10.0))


def test_release_crowd_step_matches_the_recorded_orca():
    """The first step's ORCA velocities of the three recorded rollouts (unit preferred velocity,
    walls unseen by the crowd)."""
    cfg = _release(f"env.scenes={SCENES}", "env.num_envs=3")
    env = CrowdNavEnv(cfg.env, cfg.entities, cfg.reward, split="test")
    td = env.reset()
    rollouts = json.loads((REFERENCE / "rollouts.json").read_text())["rollouts"]
    for b, ro in enumerate(rollouts):
        recorded = torch.tensor(ro["steps"][0]["human_orca_velocity"], dtype=torch.float32)
        assert torch.allclose(td["entities", "next_velocity"][b, :24], recorded, atol=1e-5)


@pytest.mark.parametrize("edit, message", [
    (lambda s: s.update(scenes="nope"), "'scenes' list"),
    (lambda s: s["scenes"][0]["walls"][0].update(size_m=[0.0, 3.0]), "positive width and height"),
    (lambda s: s["scenes"][0]["walls"][0].update(center_m=[0.0, -5.0]), "covers the robot's start"),
    (lambda s: s["scenes"][0]["walls"][0].update(center_m=[0.2, 5.3]), "covers the robot's goal"),
    (lambda s: s["scenes"][0]["humans"][0].pop("goal"), "malformed"),
])
def test_bad_scene_files_name_the_key(tmp_path, edit, message):
    raw = json.loads(SCENES.read_text())
    edit(raw)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match=message) as err:
        load_scene_file(str(path))
    assert str(err.value).startswith(f"env.scenes={path}")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="env.scenes=.*not valid JSON"):
        load_scene_file(str(tmp_path / "broken.json"))


def test_scene_file_must_fit_the_layout():
    cfg = _release(f"env.scenes={SCENES}", "env.num_envs=1", "env.scenario.walls.count=2")
    with pytest.raises(ValueError, match=r"env.scenes=.*3 walls but scenario.walls.count=2"):
        CrowdNavEnv(cfg.env, cfg.entities, cfg.reward, split="test").reset()


def test_bad_release_keys_name_the_key():
    for override, key in (("env.scenario.walls.placement=grid", "scenario.walls.placement"),
                          ("env.scenario.walls.robot_collision=box", "scenario.walls.robot_collision"),
                          ("env.scenario.spawn_apart=none", "scenario.spawn_apart"),
                          ("env.orca.preferred_velocity=fast", "env.orca.preferred_velocity"),
                          ("env.reward_clock=middle", "env.reward_clock"),
                          ("env.proximity_scale=0", "env.proximity_scale")):
        cfg = _release(override, "env.num_envs=1")
        with pytest.raises(ValueError, match=key):
            CrowdNavEnv(cfg.env, cfg.entities, cfg.reward, split="test")
