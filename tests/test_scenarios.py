"""The counter RNG (``ebcadrl.sim.rng``) and batched scene sampling (``ebcadrl.sim.scenarios``)."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from ebcadrl.sim import rng
from ebcadrl.sim.entities import EntitiesConfig, EntityType, EntityTypeConfig, RobotConfig
from ebcadrl.sim.scenarios import (
    ScenarioConfig,
    WallConfig,
    sample_scenes,
    slot_layout,
    split_seed,
    wall_disc_count,
    wall_disc_offsets,
)

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
KEYS = {
    "robot_position": ((2,), torch.float32),
    "robot_goal": ((2,), torch.float32),
    "robot_radius": ((), torch.float32),
    "robot_v_pref": ((), torch.float32),
    "position": (("N", 2), torch.float32),
    "goal": (("N", 2), torch.float32),
    "radius": (("N",), torch.float32),
    "v_pref": (("N",), torch.float32),
    "type": (("N",), torch.int64),
    "present": (("N",), torch.bool),
    "static": (("N",), torch.bool),
    "scene_id": ((), torch.int64),
}

# ------------------------------------------------------------------------------------------------ rng


def test_mix32_tensor_matches_python_reference():
    values = [0, 1, 2, 0xFFFF, 0x10000, 2**31 - 1, 2**31, 2**32 - 1] + list(range(3, 2**32, 2**32 // 997))
    x = torch.tensor(values, dtype=torch.int64)
    assert rng.mix32(x).tolist() == [rng.mix32_int(v) for v in values]
    assert int(rng.mix32(x).min()) >= 0 and int(rng.mix32(x).max()) < 2**32


def test_random_bits_is_a_pure_function_of_the_counters():
    a, b = torch.arange(40), torch.arange(7)
    grid = rng.random_bits(3, a[:, None, None], 5, b[None, None, :])  # [40, 1, 7]
    assert grid.shape == (40, 1, 7)
    # Element by element with Python ints, as full tensors, and in another arrangement: all equal.
    for i, j in [(0, 0), (13, 6), (39, 3)]:
        assert int(grid[i, 0, j]) == int(rng.random_bits(3, i, 5, j))
    full = rng.random_bits(3, a[:, None].expand(40, 7).clone(), torch.tensor(5), b.expand(40, 7).clone())
    assert torch.equal(full, grid[:, 0])
    subset = rng.random_bits(3, torch.tensor([39, 2]), 5, torch.tensor([[6], [0]]))
    assert subset.tolist() == [
        [int(grid[39, 0, 6]), int(grid[2, 0, 6])],
        [int(grid[39, 0, 0]), int(grid[2, 0, 0])],
    ]
    # Other dtypes of the same values give the same numbers.
    assert torch.equal(rng.random_bits(3, a.to(torch.int32), 5, 0), rng.random_bits(3, a, 5, 0))


def test_different_seeds_and_counters_give_different_streams():
    k = torch.arange(4096)
    base = rng.uniform(0, k, 1, 2)
    others = [
        rng.uniform(1, k, 1, 2),  # seed
        rng.uniform(2**40, k, 1, 2),  # high half of the seed
        rng.uniform(0, k, 2, 1),  # counter order
        rng.uniform(0, k, 1, 3),  # last counter
        rng.uniform(0, k + 1, 1, 2)[:-1],  # shifted stream vs itself, below
        rng.uniform(0, k, 1),  # arity
    ]
    for other in others:
        n = other.numel()
        assert (other == base[:n]).float().mean() < 0.01
        corr = torch.corrcoef(torch.stack((other, base[:n])))[0, 1]
        assert abs(float(corr)) < 5 / math.sqrt(n)  # 5 standard errors of a zero correlation
    # The shifted stream is the same numbers one position on.
    assert torch.equal(rng.uniform(0, k + 1, 1, 2)[:-1], base[1:])


def test_uniform_statistics():
    # The generator is deterministic, so these checks either always pass or always fail; tolerances are
    # 5 standard errors (or the KS critical value at p = 0.001) of a true U[0, 1) sample of size n, so a
    # correct generator passes them with near certainty for any fixed keying.
    n = 2**17
    u = rng.uniform(12345, torch.arange(n), 7).double()
    assert u.dtype == torch.float64 and float(u.min()) >= 0 and float(u.max()) < 1
    assert torch.equal(u * 2**24, (u * 2**24).floor())  # multiples of 2**-24
    assert abs(float(u.mean()) - 0.5) < 5 * math.sqrt(1 / 12 / n)
    # Var of the sample variance of U(0,1): (mu4 - sigma^4) / n with mu4 = 1/80, sigma^4 = 1/144.
    assert abs(float(u.var()) - 1 / 12) < 5 * math.sqrt((1 / 80 - 1 / 144) / n)
    ks = float((torch.arange(1, n + 1, dtype=torch.float64) / n - u.sort().values).abs().max())
    assert ks < 1.95 / math.sqrt(n)
    lag1 = float(torch.corrcoef(torch.stack((u[:-1], u[1:])))[0, 1])
    assert abs(lag1) < 5 / math.sqrt(n)
    bits = rng.random_bits(12345, torch.arange(n), 7)
    bit_means = torch.stack([((bits >> i) & 1).double().mean() for i in range(32)])
    assert float((bit_means - 0.5).abs().max()) < 5 * 0.5 / math.sqrt(n)


def test_randint_covers_its_inclusive_range_uniformly():
    n = 70_000
    x = rng.randint(9, torch.arange(n), low=3, high=9)
    assert x.dtype == torch.int64 and int(x.min()) == 3 and int(x.max()) == 9
    freq = torch.bincount(x - 3, minlength=7).double() / n
    assert float((freq - 1 / 7).abs().max()) < 5 * math.sqrt(1 / 7 * 6 / 7 / n)
    assert torch.equal(rng.randint(9, torch.arange(5), low=4, high=4), torch.full((5,), 4))
    with pytest.raises(ValueError, match="randint"):
        rng.randint(9, 0, low=3, high=2)
    with pytest.raises(TypeError, match="integer"):
        rng.random_bits(0, torch.zeros(3))


@CUDA
@pytest.mark.cuda
def test_random_bits_identical_on_cuda():
    a, b = torch.arange(1000), torch.arange(17)
    cpu = rng.random_bits(5, a[:, None], 3, b)
    gpu = rng.random_bits(5, a[:, None].cuda(), 3, b.cuda())
    assert torch.equal(cpu, gpu.cpu())
    assert torch.equal(rng.bits_to_uniform(cpu), rng.bits_to_uniform(gpu).cpu())


# ------------------------------------------------------------------------------------------ scenarios


def _ranged_entities() -> EntitiesConfig:
    ent = EntitiesConfig()
    for tc in (ent.adult, ent.bicycle, ent.child):
        tc.count = [3, 9]
    ent.obstacle.count = [0, 3]
    return ent


CONFIGS = {
    "default": (EntitiesConfig(), RobotConfig(), ScenarioConfig()),
    # Ranged counts, walls, a random robot and a larger margin.
    "ranged": (
        _ranged_entities(),
        RobotConfig(random_start_goal=True),
        ScenarioConfig(spawn_margin=0.3, walls=WallConfig(count=2)),
    ),
    "circle": (
        EntitiesConfig(
            adult=EntityTypeConfig([6, 6], [0.2, 0.4], [0.4, 0.8]),
            bicycle=EntityTypeConfig([0, 2], [0.3, 0.6], [0.5, 1.5]),
            child=EntityTypeConfig([0, 0], [0.1, 0.4], [0.3, 1.0]),
            obstacle=EntityTypeConfig([2, 2], [0.3, 0.7], [0.0, 0.0]),
        ),
        RobotConfig(start=[0.0, -4.0], goal=[0.0, 4.0]),
        ScenarioConfig(kind="circle_crossing"),
    ),
}
B = 128


@pytest.fixture(scope="module", params=list(CONFIGS))
def sampled(request):
    entities, robot, scenario = CONFIGS[request.param]
    scenes = sample_scenes(
        torch.arange(B), seed=split_seed(7, "train"), entities=entities, robot=robot, scenario=scenario
    )
    return request.param, scenes, entities, robot, scenario


def _slices(entities: EntitiesConfig) -> dict[EntityType, slice]:
    out, first = {}, 0
    for t, tc in entities.by_type().items():
        out[t] = slice(first, first + tc.count[1])
        first += tc.count[1]
    return out


def _violations(centre, radius, present, static, robot_point, robot_radius, margin):
    """Pairs (robot included) closer than r_i + r_j + margin, except static-static pairs; float64."""
    pos = torch.cat((robot_point[:, None], centre), 1).double()
    r = torch.cat((robot_radius[:, None], radius), 1).double()
    on = torch.cat((torch.ones_like(present[:, :1]), present), 1)
    stat = torch.cat((torch.zeros_like(static[:, :1]), static), 1)
    d = (pos[:, :, None] - pos[:, None, :]).norm(dim=-1)
    need = r[:, :, None] + r[:, None, :] + margin
    pair = on[:, :, None] & on[:, None, :] & ~(stat[:, :, None] & stat[:, None, :])
    pair &= ~torch.eye(pos.shape[1], dtype=torch.bool)
    return pair & (d < need - 1e-5)


def test_output_keys_shapes_and_dtypes(sampled):
    _, td, entities, _, scenario = sampled
    types, static = slot_layout(entities, scenario)
    N = types.numel()
    # Walls add their rectangles (centre and half sizes, [B, W, 2]).
    W = scenario.walls.count
    walls = {"wall_center": ((W, 2), torch.float32), "wall_half_size": ((W, 2), torch.float32)} if W else {}
    assert td.batch_size == torch.Size([B]) and set(td.keys()) == set(KEYS) | set(walls)
    for key, (shape, dtype) in {**KEYS, **walls}.items():
        assert td[key].dtype == dtype, key
        assert td[key].shape == (B, *(N if s == "N" else s for s in shape)), key
    assert torch.equal(td["type"], types.expand(B, N)) and torch.equal(td["static"], static.expand(B, N))
    assert torch.equal(td["scene_id"], torch.arange(B))
    assert all(torch.isfinite(td[k]).all() for k in KEYS if td[k].dtype == torch.float32)


def test_starts_and_goals_do_not_overlap(sampled):
    _, td, _, _, scenario = sampled
    margin = scenario.spawn_margin
    for point, robot_point in (("position", "robot_position"), ("goal", "robot_goal")):
        bad = _violations(
            td[point], td["radius"], td["present"], td["static"], td[robot_point], td["robot_radius"], margin
        )
        assert not bad.any(), f"{point}: {int(bad.sum())} overlapping pairs"
    # The check is not vacuous: some pairs come close to the margin.
    d = (td["position"][:, :, None] - td["position"][:, None, :]).norm(dim=-1)
    gap = d - td["radius"][:, :, None] - td["radius"][:, None, :]
    moving = td["present"] & ~td["static"]
    gap = gap[moving[:, :, None] & moving[:, None, :] & ~torch.eye(d.shape[1], dtype=torch.bool)]
    assert float(gap.min()) < margin + 0.05


def test_counts_presence_and_attribute_ranges(sampled):
    _, td, entities, _, scenario = sampled
    present, radius, v_pref = td["present"], td["radius"], td["v_pref"]
    for t, sl in _slices(entities).items():
        tc = entities.by_type()[t]
        p = present[:, sl]
        n = p.sum(1)
        assert int(n.min()) >= tc.count[0] and int(n.max()) <= tc.count[1], t
        if tc.count[1] - tc.count[0] >= 2:  # B = 128 draws see both ends of a range
            assert int(n.min()) == tc.count[0] and int(n.max()) == tc.count[1], t
        # Present slots are the first n of the type.
        assert torch.equal(p, torch.arange(tc.count[1])[None, :] < n[:, None]), t
        r, v = radius[:, sl], v_pref[:, sl]
        assert bool(((r >= tc.radius[0]) & (r <= tc.radius[1]))[p].all()), t
        assert bool(((v >= tc.v_pref[0]) & (v <= tc.v_pref[1]))[p].all()), t
        if p.any() and tc.radius[1] > tc.radius[0]:
            assert float(r[p].std()) > 0.2 * (tc.radius[1] - tc.radius[0]) / math.sqrt(12)
        # Absent slots: origin, minimum radius, zero speed.
        assert bool((r[~p] == tc.radius[0]).all()) and bool((v[~p] == 0).all()), t
        assert bool((td["position"][:, sl][~p] == 0).all()) and bool((td["goal"][:, sl][~p] == 0).all()), t
    walls = slice(sum(tc.count[1] for tc in entities.by_type().values()), None)
    assert bool(present[:, walls].all())
    assert bool((radius[:, walls] == scenario.walls.width / 2).all()) and bool((v_pref[:, walls] == 0).all())


def test_static_discs_inside_the_square_and_still(sampled):
    _, td, _, _, scenario = sampled
    h = scenario.square_width / 2
    static = td["static"] & td["present"]
    assert static.any()
    edge = td["position"].abs().amax(-1) + td["radius"]
    assert bool((edge[static] <= h + 1e-5).all())
    assert torch.equal(td["goal"][static], td["position"][static])
    assert bool((td["v_pref"][td["static"]] == 0).all())


def test_moving_goals_opposite_the_starts(sampled):
    name, td, _, _, scenario = sampled
    moving = td["present"] & ~td["static"]
    start, goal = td["position"][moving], td["goal"][moving]
    assert start.shape[0] > 100
    if scenario.kind == "circle_crossing":
        assert torch.equal(goal, -start)
        v = td["v_pref"][moving]
        off = start.norm(dim=-1) - scenario.circle_radius
        assert bool((off.abs() <= 0.5 * v * math.sqrt(2) + 1e-5).all())
        assert float(off.abs().max()) > 0.05  # the noise is there
        return
    h = scenario.square_width / 2
    x, y, gx, gy = start[:, 0], start[:, 1], goal[:, 0], goal[:, 1]
    opposite = (
        ((y == -h) & (gy == h)) | ((y == h) & (gy == -h)) | ((x == -h) & (gx == h)) | ((x == h) & (gx == -h))
    )
    assert bool(opposite.all())
    assert bool((start.abs() <= h).all()) and bool((goal.abs() <= h).all())
    # Sides are chosen uniformly: each gets a quarter of the starts within 5 standard deviations.
    sides = torch.stack((y == -h, x == h, y == h, x == -h), 1).double().sum(0)
    n = start.shape[0]
    assert float((sides - n / 4).abs().max()) < 5 * math.sqrt(n * 3 / 16)


def test_robot_start_and_goal(sampled):
    name, td, _, robot, scenario = sampled
    assert bool((td["robot_radius"] == robot.radius).all()) and bool(
        (td["robot_v_pref"] == robot.v_pref).all()
    )
    if not robot.random_start_goal:
        assert bool((td["robot_position"] == torch.tensor(robot.start)).all())
        assert bool((td["robot_goal"] == torch.tensor(robot.goal)).all())
        return
    h = scenario.square_width / 2
    s, g = td["robot_position"], td["robot_goal"]
    assert bool(
        (
            ((s[:, 1] == -h) & (g[:, 1] == h))
            | ((s[:, 1] == h) & (g[:, 1] == -h))
            | ((s[:, 0] == -h) & (g[:, 0] == h))
            | ((s[:, 0] == h) & (g[:, 0] == -h))
        ).all()
    )
    assert s.unique(dim=0).shape[0] == B


def test_walls_are_evenly_spaced_colinear_disc_chains():
    assert wall_disc_count(WallConfig(length=3.0, width=1.0)) == 5
    assert wall_disc_count(WallConfig(length=1.0, width=1.0)) == 1
    assert wall_disc_count(WallConfig(length=2.2, width=0.2)) == 21  # float ratio 20.000000000000004
    assert wall_disc_count(WallConfig(length=3.0, width=0.8)) == 7
    assert wall_disc_offsets(WallConfig()) == [-1.0, -0.5, 0.0, 0.5, 1.0]
    entities, robot, scenario = CONFIGS["ranged"]
    td = sample_scenes(torch.arange(32), seed=1, entities=entities, robot=robot, scenario=scenario)
    n = wall_disc_count(scenario.walls)
    discs = td["position"][:, -scenario.walls.count * n :].reshape(32, scenario.walls.count, n, 2).double()
    step = discs[:, :, 1:] - discs[:, :, :-1]
    spacing = (scenario.walls.length - scenario.walls.width) / (n - 1)
    assert torch.allclose(step.norm(dim=-1), torch.full_like(step[..., 0], spacing), atol=1e-5)
    assert torch.allclose(step, step[:, :, :1].expand_as(step), atol=1e-5)  # one direction: colinear
    angle = torch.atan2(step[:, :, 0, 1], step[:, :, 0, 0])
    assert float(angle.std()) > 0.5  # orientations vary
    centre = discs.mean(2)
    assert float(centre.std()) > 1.0  # and so do the centres


@pytest.mark.parametrize("name", list(CONFIGS))
def test_scene_is_independent_of_batch_size_and_position(name):
    entities, robot, scenario = CONFIGS[name]

    def sample(ids):
        return sample_scenes(torch.tensor(ids), seed=42, entities=entities, robot=robot, scenario=scenario)

    full, alone, pair = sample(list(range(64))), sample([5]), sample([63, 5])
    for key in KEYS:
        assert torch.equal(alone[key][0], full[key][5]), key
        assert torch.equal(pair[key][1], full[key][5]) and torch.equal(pair[key][0], full[key][63]), key
    assert not torch.equal(full["position"][5], full["position"][6])


def test_splits_and_seeds_give_fixed_distinct_scenes():
    seeds = {split: split_seed(3, split) for split in ("train", "val", "test")}
    assert len(set(seeds.values())) == 3 and seeds["train"] == split_seed(3, "train")
    entities, robot, scenario = CONFIGS["default"]
    ids = torch.arange(8)
    scenes = {
        s: sample_scenes(ids, seed=v, entities=entities, robot=robot, scenario=scenario)
        for s, v in seeds.items()
    }
    again = sample_scenes(ids, seed=seeds["val"], entities=entities, robot=robot, scenario=scenario)
    assert torch.equal(again["position"], scenes["val"]["position"])
    for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
        assert not (scenes[a]["position"] == scenes[b]["position"]).all(-1).any(), (a, b)
    with pytest.raises(ValueError, match="bogus"):
        split_seed(3, "bogus")


@CUDA
@pytest.mark.cuda
def test_scenes_identical_on_cuda():
    entities, robot, scenario = CONFIGS["ranged"]
    cpu = sample_scenes(torch.arange(16), seed=0, entities=entities, robot=robot, scenario=scenario)
    gpu = sample_scenes(torch.arange(16).cuda(), seed=0, entities=entities, robot=robot, scenario=scenario)
    assert gpu.device.type == "cuda"
    for key in KEYS:
        assert torch.equal(cpu[key], gpu[key].cpu()), key


def _replace(cfg, **changes):
    return dataclasses.replace(cfg, **changes)


def _small_square(**entity_counts) -> EntitiesConfig:
    ent = EntitiesConfig()
    for name in ("adult", "bicycle", "child", "obstacle"):
        getattr(ent, name).count = [0, 0]
    for name, (count, radius) in entity_counts.items():
        getattr(ent, name).count, getattr(ent, name).radius = count, radius
    return ent


SQUARE6 = ScenarioConfig(square_width=6.0, max_attempts=3)
ROBOT6 = RobotConfig(start=[0.0, -2.5], goal=[0.0, 2.5])
BAD = {
    "unknown kind": ({"scenario": _replace(ScenarioConfig(), kind="bogus")}, "scenario.kind"),
    "zero width": ({"scenario": _replace(ScenarioConfig(), square_width=0.0)}, "scenario.square_width"),
    "nan width": (
        {"scenario": _replace(ScenarioConfig(), square_width=float("nan"))},
        "scenario.square_width",
    ),
    "negative circle": (
        {"scenario": _replace(ScenarioConfig(), circle_radius=-1.0)},
        "scenario.circle_radius",
    ),
    "negative margin": ({"scenario": _replace(ScenarioConfig(), spawn_margin=-0.1)}, "scenario.spawn_margin"),
    "no attempts": ({"scenario": _replace(ScenarioConfig(), max_attempts=0)}, "scenario.max_attempts"),
    "negative walls": ({"scenario": ScenarioConfig(walls=WallConfig(count=-1))}, "scenario.walls.count"),
    "wide wall": (
        {"scenario": ScenarioConfig(walls=WallConfig(count=1, length=1.0, width=2.0))},
        "scenario.walls.width",
    ),
    "zero wall": (
        {"scenario": ScenarioConfig(walls=WallConfig(count=1, length=0.0))},
        "scenario.walls.length",
    ),
    "long wall": (
        {"scenario": ScenarioConfig(walls=WallConfig(count=1, length=12.0))},
        "scenario.walls.length",
    ),
    "robot radius": ({"robot": RobotConfig(radius=0.0)}, "robot.radius"),
    "robot speed": ({"robot": RobotConfig(v_pref=-1.0)}, "robot.v_pref"),
    "robot start outside": ({"robot": RobotConfig(start=[0.0, -6.0])}, "robot.start"),
    "robot goal outside": ({"robot": RobotConfig(goal=[7.0, 0.0])}, "robot.goal"),
    "robot goal malformed": ({"robot": RobotConfig(goal=[1.0])}, "robot.goal"),
    "robot goal = start": ({"robot": RobotConfig(start=[1.0, 1.0], goal=[1.0, 1.0])}, "robot.goal"),
    "entity radius": ({"entities": _small_square(child=([2, 2], [-0.1, 0.2]))}, "entities.child.radius"),
    "entity count order": ({"entities": _small_square(adult=([5, 2], [0.2, 0.3]))}, "entities.adult.count"),
    "huge obstacle": ({"entities": _small_square(obstacle=([1, 1], [6.0, 6.0]))}, "entities.obstacle.radius"),
    "perimeter": ({"entities": _small_square(adult=([70, 70], [0.3, 0.4]))}, "perimeter"),
    "area": (
        {
            "entities": _small_square(obstacle=([200, 200], [0.5, 0.5])),
            "scenario": ScenarioConfig(kind="circle_crossing"),
        },
        "entities",
    ),
    # These pass validation but cannot be placed: the error names the setting.
    "crowded children": (
        {"entities": _small_square(child=([24, 24], [0.4, 0.4])), "robot": ROBOT6, "scenario": SQUARE6},
        "entities.child.count=[24, 24]",
    ),
    "obstacle on the robot": (
        {"entities": _small_square(obstacle=([1, 1], [2.9, 2.9])), "robot": ROBOT6, "scenario": SQUARE6},
        "entities.obstacle.radius",
    ),
    # A 3 m wall kept 3.1 m from the centre of a 6 m square has only the corners, which are too short.
    "wall around a big robot": (
        {
            "entities": _small_square(),
            "robot": RobotConfig(radius=2.5, start=[0.0, 0.0], goal=[0.0, 0.5]),
            "scenario": _replace(SQUARE6, walls=WallConfig(count=1)),
        },
        "scenario.walls",
    ),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_settings_fail_with_the_key(case):
    overrides, key = BAD[case]
    kwargs = {"entities": EntitiesConfig(), "robot": RobotConfig(), "scenario": ScenarioConfig(), **overrides}
    with pytest.raises(ValueError) as err:
        sample_scenes(torch.arange(4), seed=0, **kwargs)
    assert key in str(err.value)
    if case in ("crowded children", "obstacle on the robot", "wall around a big robot"):
        assert "could not place" in str(err.value) and "too crowded" in str(err.value)
        assert "scenario.max_attempts=3" in str(err.value)


def test_scene_ids_must_be_a_1d_integer_tensor():
    entities, robot, scenario = CONFIGS["default"]
    for bad in (torch.zeros(3), torch.zeros(2, 2, dtype=torch.int64)):
        with pytest.raises(ValueError, match="scene_ids"):
            sample_scenes(bad, seed=0, entities=entities, robot=robot, scenario=scenario)
