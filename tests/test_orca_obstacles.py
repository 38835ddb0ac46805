"""Polygon obstacles in the batched ORCA against RVO2 itself (``pyrvo``, its Python bindings, test-only) and
their own invariants.

Scenes: random axis-aligned walls (3 m x 1 m, some crossing each other's lines, so RVO2's obstacle tree
splits edges), a non-convex L, a U-shaped trap, a two-sided segment, a corridor crowd with agents starting
in contact with the walls, static agents. Stepwise: every step our velocities are computed from RVO2's
state (re-synchronised), compared with RVO2's new velocities; free: both run on their own.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import ebcadrl.sim.orca as orca_mod
import ebcadrl.sim.orca_host_lp as orca_host_lp
from ebcadrl.sim.orca import ObstacleSet, orca_velocities, polygon_obstacles, preferred_velocity

DT = 0.25


@pytest.fixture
def pyrvo():
    return pytest.importorskip("pyrvo")


def _f(x) -> float:
    return float(np.float32(x))


def _rect(cx, cy, hx, hy):
    return [(_f(x), _f(y)) for x, y in ((cx - hx, cy - hy), (cx + hx, cy - hy), (cx + hx, cy + hy),
                                        (cx - hx, cy + hy))]


L_SHAPE = [(0, 0), (2, 0), (2, 0.6), (0.6, 0.6), (0.6, 2), (0, 2)]
U_SHAPE = [(3.5, -3.5), (5.5, -3.5), (5.5, -1.5), (5.0, -1.5), (5.0, -3.0), (4.0, -3.0), (4.0, -1.5),
           (3.5, -1.5)]


def _walls_scene(seed, n=12):
    """Three random 3 m x 1 m walls and a non-convex L near the centre, agents crossing from the sides."""
    g = np.random.default_rng(seed)
    polys = []
    for _ in range(3):
        cx, cy = g.uniform(-3, 3, 2)
        polys.append(_rect(cx, cy, 1.5, 0.5) if g.random() < 0.5 else _rect(cx, cy, 0.5, 1.5))
    ox, oy = g.uniform(-2, 2, 2)
    polys.append([(_f(ox + x), _f(oy + y)) for x, y in L_SHAPE])
    lo = np.array([[min(x for x, _ in p), min(y for _, y in p)] for p in polys])
    hi = np.array([[max(x for x, _ in p), max(y for _, y in p)] for p in polys])
    pos, goal, rad = [], [], []
    for _ in range(n):
        r = g.uniform(0.15, 0.4)
        for _ in range(1000):
            side = 1 if g.random() < 0.5 else -1
            p = np.array([side * g.uniform(3.5, 5), g.uniform(-5, 5)])
            q = np.array([-side * g.uniform(3.5, 5), g.uniform(-5, 5)])
            if g.random() < 0.5:
                p, q = p[::-1].copy(), q[::-1].copy()
            clear = not ((p > lo - r - 0.1) & (p < hi + r + 0.1)).all(1).any()
            if clear and all(np.linalg.norm(p - pp) > r + rr + 0.1 for pp, rr in zip(pos, rad, strict=True)):
                break
        pos.append(p)
        goal.append(q)
        rad.append(r)
    return _scene(polys, pos, goal, rad, g.uniform(0.5, 1.5, n))


def _corridor_scene(seed, n=24, n_static=0):
    """A corridor of two walls, a U-shaped trap, a two-sided segment; agents packed at both ends of the
    corridor, every sixth one starting in contact with a wall, every sixth aiming into the U; the last
    ``n_static`` agents are static (speed 0)."""
    g = np.random.default_rng(seed)
    polys = [_rect(0, 1.6, 3.0, 0.5), _rect(0, -1.6, 3.0, 0.5), [(_f(x), _f(y)) for x, y in U_SHAPE],
             [(_f(-4.0), _f(3.5)), (_f(-2.0), _f(4.5))]]
    pos, goal, rad = [], [], []
    for i in range(n):
        r = float(g.uniform(0.15, 0.35))
        for _ in range(2000):
            side = -1 if i % 2 else 1
            if i % 6 == 0:  # touching a corridor wall
                p = np.array([g.uniform(-2.5, 2.5), side * (1.1 - r * g.uniform(0.5, 1.0))])
                q = np.array([-p[0] * 3, p[1]])
            elif i % 6 == 1:  # aiming into the U
                p = np.array([g.uniform(3.5, 5.5), g.uniform(-0.8, 0.8)])
                q = np.array([4.5, -2.5 - g.uniform(0, 0.3)])
            else:
                p = np.array([side * g.uniform(3.2, 5.0), g.uniform(-1.0, 1.0)])
                q = np.array([-side * g.uniform(3.2, 5.0), g.uniform(-1.0, 1.0)])
            if all(np.linalg.norm(p - pp) > r + rr + 0.02 for pp, rr in zip(pos, rad, strict=True)):
                break
        pos.append(p)
        goal.append(q)
        rad.append(r)
    vmax = g.uniform(0.5, 1.5, n)
    vmax[n - n_static:] = 0.0
    return _scene(polys, pos, goal, rad, vmax)


def _scene(polys, pos, goal, rad, vmax):
    t = lambda a: torch.tensor(np.array(a), dtype=torch.float32)  # noqa: E731
    V = max(len(p) for p in polys)
    verts = torch.zeros(len(polys), V, 2)
    mask = torch.zeros(len(polys), V, dtype=torch.bool)
    for i, poly in enumerate(polys):
        verts[i, : len(poly)] = torch.tensor(poly)
        mask[i, : len(poly)] = True
    return {"polys": polys, "verts": verts, "mask": mask, "position": t(pos), "goal": t(goal),
            "radius": t(rad), "max_speed": t(vmax)}


def _rvo2(pyrvo, sc, k=10, tau=5.0, tau_obst=5.0):
    sim = pyrvo.RVOSimulator(DT, 10.0, k, tau, tau_obst, 0.3, 1.0)
    for p, r, v in zip(sc["position"].tolist(), sc["radius"].tolist(), sc["max_speed"].tolist(), strict=True):
        sim.add_agent(tuple(p), 10.0, k, tau, tau_obst, r, v)
    for poly in sc["polys"]:
        sim.add_obstacle(poly)
    sim.process_obstacles()
    return sim


def _state(sim, n):
    p = torch.tensor([sim.get_agent_position(i).to_tuple() for i in range(n)], dtype=torch.float32)
    v = torch.tensor([sim.get_agent_velocity(i).to_tuple() for i in range(n)], dtype=torch.float32)
    return p, v


def _ours(sc, p, v, pref, obstacles, k=10, tau=5.0, tau_obst=5.0, **kw):
    static = sc["max_speed"] == 0
    return orca_velocities(p, v, pref, sc["radius"], sc["max_speed"], time_step=DT, neighbor_dist=10.0,
                           max_neighbors=k, time_horizon=tau, obstacles=obstacles, time_horizon_obst=tau_obst,
                           static=static if static.any() else None, static_responsibility="half", **kw)


def _compare(pyrvo, sc, steps, **kw):
    """Stepwise errors ``[steps, N]`` (m/s) and the free run's worst position error per step (m)."""
    n = len(sc["position"])
    sim = _rvo2(pyrvo, sc, **{k: kw[k] for k in ("k", "tau", "tau_obst") if k in kw})
    obstacles = polygon_obstacles(sc["verts"], sc["mask"])
    q, w = sc["position"].clone(), torch.zeros_like(sc["position"])
    errs, free = [], []
    for _ in range(steps):
        p, v = _state(sim, n)
        pref = preferred_velocity(p, sc["goal"], sc["max_speed"], DT)
        for i, pv in enumerate(pref.tolist()):
            sim.set_agent_pref_velocity(i, tuple(pv))
        sim.do_step()
        ref_p, ref_v = _state(sim, n)
        errs.append((_ours(sc, p, v, pref, obstacles, **kw) - ref_v).norm(dim=-1))
        w = _ours(sc, q, w, preferred_velocity(q, sc["goal"], sc["max_speed"], DT), obstacles, **kw)
        q = q + w * DT
        free.append((q - ref_p).norm(dim=-1).max().item())
    return torch.stack(errs), free


def _lp3_agent_steps(sc, steps, **kw):
    """How many agent-steps of our own free run (eager on the CPU) need LP3 (RVO2's infeasible case)."""
    obstacles = polygon_obstacles(sc["verts"], sc["mask"])
    seen = []
    real = orca_host_lp.lp3

    def spy(G, valid, res, begin, *args):
        seen.append(len(begin))  # the rows where LP2 failed
        return real(G, valid, res, begin, *args)

    q, w = sc["position"].clone(), torch.zeros_like(sc["position"])
    with pytest.MonkeyPatch.context() as m:
        m.setattr(orca_host_lp, "lp3", spy)
        for _ in range(steps):
            w = _ours(sc, q, w, preferred_velocity(q, sc["goal"], sc["max_speed"], DT), obstacles, **kw)
            q = q + w * DT
    return sum(seen)


# --------------------------------------------------------------------------------------------------------
# parity with RVO2


def test_processed_edges_match_rvo2(pyrvo):
    """Our emulation of addObstacle + processObstacles gives RVO2's edges, split pieces included, in RVO2's
    order (its obstacle ids)."""
    splits = 0
    for seed in range(6):
        sc = _walls_scene(seed)
        sim = _rvo2(pyrvo, sc)
        obs = polygon_obstacles(sc["verts"], sc["mask"])
        n = sim.get_num_obstacle_vertices()
        assert int(obs.present.sum()) == n
        for e in range(n):
            assert tuple(obs.point1[e].tolist()) == sim.get_obstacle_vertex(e).to_tuple()
            nxt = sim.get_next_obstacle_vertex(e)
            assert tuple(obs.point2[e].tolist()) == sim.get_obstacle_vertex(nxt).to_tuple()
        splits += n - sum(len(p) for p in sc["polys"])
    assert splits > 0  # the tree did split edges


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_walls_stepwise_and_free_match_rvo2(pyrvo, seed, mode):
    """Random walls and a non-convex L, 12 agents, 60 steps: stepwise >= 99% of agent-steps within 1e-4 m/s
    (the issue's figure; measured here: all of them, bit for bit), free run within 1e-4 m."""
    sc = _walls_scene(seed)
    errs, free = _compare(pyrvo, sc, 60)
    assert (errs <= 1e-4).float().mean() >= 0.99, f"worst {errs.max():.3g} m/s"
    assert max(free) <= 1e-4


@pytest.mark.parametrize("seed", [0, 1])
def test_corridor_crowd_matches_rvo2(pyrvo, seed, mode):
    """24 agents (3 static) crowding a corridor, sliding along its walls, pressing into a U-shaped trap and a
    corner, some starting in contact with a wall: many agent-steps need LP3 with the obstacle lines hard.
    Stepwise >= 99% within 1e-4 m/s; free within 1e-4 m (bit for bit here, LP3 included)."""
    sc = _corridor_scene(seed, n_static=3)
    errs, free = _compare(pyrvo, sc, 80)
    assert (errs <= 1e-4).float().mean() >= 0.99, f"worst {errs.max():.3g} m/s"
    assert max(free) <= 1e-4
    if mode == "dense":
        assert _lp3_agent_steps(sc, 80) > 50


def test_other_horizons_and_no_agent_neighbours_match_rvo2(pyrvo):
    """timeHorizonObst != timeHorizon, and maxNeighbors = 0 (obstacle lines only: K = 0)."""
    sc = _corridor_scene(3)
    for kw in ({"tau": 3.0, "tau_obst": 1.5}, {"k": 0, "tau_obst": 4.0}):
        errs, free = _compare(pyrvo, sc, 40, **kw)
        assert (errs <= 1e-4).float().mean() >= 0.99, (kw, errs.max())
        assert max(free) <= 1e-4, kw


# --------------------------------------------------------------------------------------------------------
# batching and invariants


def _obstacle_batch(scenes):
    """The scenes' polygons padded to one ``[B, P, V, 2]`` tensor and mask."""
    P = max(len(s["polys"]) for s in scenes)
    V = max(s["verts"].shape[1] for s in scenes)
    verts = torch.full((len(scenes), P, V, 2), float("nan"))  # padding may hold garbage
    mask = torch.zeros(len(scenes), P, V, dtype=torch.bool)
    for b, s in enumerate(scenes):
        p, v = s["verts"].shape[:2]
        verts[b, :p, :v] = s["verts"]
        mask[b, :p, :v] = s["mask"]
    return verts, mask


def test_batched_scenes_with_padded_polygons_equal_each_alone():
    """Scenes with different walls (different numbers of polygons, vertices and split edges), stacked with
    padding, give each scene's bits; a set shared by all scenes equals per-scene copies."""
    scenes = [_walls_scene(0), _corridor_scene(1, n=12), _walls_scene(4)]
    verts, mask = _obstacle_batch(scenes)
    batch = polygon_obstacles(verts, mask)
    p = torch.stack([s["position"] for s in scenes])
    goal = torch.stack([s["goal"] for s in scenes])
    rad = torch.stack([s["radius"] for s in scenes])
    vmax = torch.stack([s["max_speed"] for s in scenes])
    kw = dict(time_step=DT, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, time_horizon_obst=5.0)
    v = torch.zeros_like(p)
    for _ in range(20):
        pref = preferred_velocity(p, goal, vmax, DT)
        out = orca_velocities(p, v, pref, rad, vmax, obstacles=batch, **kw)
        for b, s in enumerate(scenes):
            alone = orca_velocities(p[b], v[b], pref[b], rad[b], vmax[b],
                                    obstacles=polygon_obstacles(s["verts"], s["mask"]), **kw)
            assert torch.equal(out[b], alone), b
        p, v = p + out * DT, out
    shared = polygon_obstacles(scenes[0]["verts"], scenes[0]["mask"])
    copies = polygon_obstacles(scenes[0]["verts"].expand(3, -1, -1, -1), scenes[0]["mask"].expand(3, -1, -1))
    pref = preferred_velocity(p, goal, vmax, DT)
    assert torch.equal(orca_velocities(p, v, pref, rad, vmax, obstacles=shared, **kw),
                       orca_velocities(p, v, pref, rad, vmax, obstacles=copies, **kw))


def test_blocks_and_absent_agents(monkeypatch):
    """Blocks of environments (the CPU's cache-sized split) and absent agents change no bit."""
    scenes = [_walls_scene(s) for s in range(5)]
    verts, mask = _obstacle_batch(scenes)
    obstacles = polygon_obstacles(verts, mask)
    p = torch.stack([s["position"] for s in scenes])
    rad = torch.stack([s["radius"] for s in scenes])
    vmax = torch.stack([s["max_speed"] for s in scenes])
    pref = preferred_velocity(p, torch.stack([s["goal"] for s in scenes]), vmax, DT)
    present = torch.rand(p.shape[:2], generator=torch.Generator().manual_seed(1)) < 0.8
    kw = dict(time_step=DT, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, time_horizon_obst=5.0,
              obstacles=obstacles)
    whole = orca_velocities(p, pref, pref, rad, vmax, present=present, **kw)
    monkeypatch.setattr(orca_mod, "_BLOCK_AGENTS", 2 * 12)
    blocks = orca_velocities(p, pref, pref, rad, vmax, present=present, **kw)
    assert torch.equal(whole, blocks)
    assert torch.equal(whole[~present], torch.zeros(int((~present).sum()), 2))
    # an extra absent agent (garbage state, in the middle of the scene) changes nobody's velocity
    sc = scenes[0]
    alone = orca_velocities(p[0], pref[0], pref[0], rad[0], vmax[0],
                            **{**kw, "obstacles": polygon_obstacles(sc["verts"], sc["mask"])})
    nan = torch.tensor([[float("nan"), float("nan")]])
    extra = orca_velocities(torch.cat([p[0], torch.zeros(1, 2)]), torch.cat([pref[0], nan]),
                            torch.cat([pref[0], nan]), torch.cat([rad[0], torch.tensor([9.0])]),
                            torch.cat([vmax[0], torch.tensor([1.0])]),
                            present=torch.tensor([True] * len(p[0]) + [False]),
                            **{**kw, "obstacles": polygon_obstacles(sc["verts"], sc["mask"])})
    assert torch.equal(extra[:-1], alone)
    assert torch.equal(extra[-1], torch.zeros(2))


def test_empty_obstacle_set_changes_nothing(mode):
    """An obstacle set without any polygon gives the bits of no obstacles at all."""
    sc = _corridor_scene(2)
    p, vmax = sc["position"], sc["max_speed"]
    pref = preferred_velocity(p, sc["goal"], vmax, DT)
    empty = polygon_obstacles(sc["verts"], torch.zeros_like(sc["mask"]))
    kw = dict(time_step=DT, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0)
    v = pref.flip(-1)
    with_empty = orca_velocities(p, v, pref, sc["radius"], vmax, obstacles=empty, time_horizon_obst=5.0, **kw)
    assert torch.equal(with_empty, orca_velocities(p, v, pref, sc["radius"], vmax, **kw))


def test_agents_stay_out_of_walls():
    """An agent driven straight at a wall stops short of it, and one driven along a wall slides past it
    without entering: the obstacle lines are hard."""
    wall = torch.tensor([_rect(0.0, 0.0, 1.5, 0.5)])
    obstacles = polygon_obstacles(wall)
    p = torch.tensor([[0.0, -2.0], [-3.0, -0.75]])
    goal = torch.tensor([[0.0, 2.0], [3.0, -0.55]])  # through the wall; along it, just inside its face
    rad, vmax = torch.tensor([0.3, 0.3]), torch.tensor([1.0, 1.0])
    v = torch.zeros(2, 2)
    gaps = []
    for _ in range(60):
        pref = preferred_velocity(p, goal, vmax, DT)
        v = orca_velocities(p, v, pref, rad, vmax, time_step=DT, neighbor_dist=10.0, max_neighbors=10,
                            time_horizon=5.0, obstacles=obstacles, time_horizon_obst=5.0)
        p = p + v * DT
        gaps.append(_rect_gap(p, 0.0, 0.0, 1.5, 0.5) - rad)
    gaps = torch.stack(gaps)
    assert gaps.min() > -1e-4
    assert p[1, 0] > 1.5  # slid along the wall's face to its end


def _rect_gap(p, cx, cy, hx, hy):
    d = (p - torch.tensor([cx, cy])).abs() - torch.tensor([hx, hy])
    return d.clamp_min(0).norm(dim=-1) + d.max(-1).values.clamp_max(0)


def test_bad_obstacles_raise():
    sq = torch.tensor([_rect(0, 0, 1, 1)])
    with pytest.raises(ValueError, match="at least 2"):
        polygon_obstacles(sq, torch.tensor([[True, False, False, False]]))
    with pytest.raises(ValueError, match="finite"):
        polygon_obstacles(torch.tensor([[[0.0, 0.0], [float("nan"), 1.0], [1.0, 1.0]]]))
    with pytest.raises(ValueError, match="zero-length"):
        polygon_obstacles(torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]))
    with pytest.raises(ValueError, match="vertices"):
        polygon_obstacles(torch.zeros(4, 2))
    with pytest.raises(ValueError, match="mask"):
        polygon_obstacles(sq, torch.ones(1, 3, dtype=torch.bool))
    obstacles = polygon_obstacles(sq)
    p = torch.tensor([[3.0, 0.0]])
    kw = dict(time_step=DT, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0)
    args = (p, torch.zeros(1, 2), torch.zeros(1, 2), torch.ones(1), torch.ones(1))
    with pytest.raises(ValueError, match="time_horizon_obst"):
        orca_velocities(*args, **kw, obstacles=obstacles)
    with pytest.raises(ValueError, match="time_horizon_obst"):
        orca_velocities(*args, **kw, obstacles=obstacles, time_horizon_obst=0.0)
    with pytest.raises(ValueError, match="obstacles"):
        orca_velocities(*args, **kw, obstacles=sq, time_horizon_obst=5.0)
    with pytest.raises(ValueError, match="batch shape"):
        two = polygon_obstacles(sq.expand(2, -1, -1, -1))
        orca_velocities(*(a.expand(3, *a.shape) for a in args), **kw, obstacles=two, time_horizon_obst=5.0)
    assert isinstance(obstacles, ObstacleSet) and obstacles.batch_shape == ()


@pytest.mark.slow  # compiles the step with obstacles (a minute or more on a cold Inductor cache)
def test_compiled_step_with_obstacles_gives_the_same_bits():
    sc = _corridor_scene(0)
    obstacles = polygon_obstacles(sc["verts"], sc["mask"])
    p, v = sc["position"], torch.zeros_like(sc["position"])
    for _ in range(6):
        pref = preferred_velocity(p, sc["goal"], sc["max_speed"], DT)
        eager = _ours(sc, p, v, pref, obstacles)
        assert torch.equal(_ours(sc, p, v, pref, obstacles, compile=True), eager)
        p, v = p + eager * DT, eager


def test_benchmark_with_walls_records():
    from ebcadrl.sim.orca_bench import benchmark_orca, random_walls

    walls = random_walls(3, 2)
    assert walls.shape == (3, 2, 4, 2)
    assert polygon_obstacles(walls).num_edges >= 8  # counter-clockwise rectangles, valid polygons
    recs = benchmark_orca(batch_sizes=(2,), steps=1, warmup=1, repeats=1, walls=2)
    assert recs[0]["walls"] == 2 and recs[0]["value"] > 0
