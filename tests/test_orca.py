"""Batched ORCA against RVO2's trajectories (``data/reference/orca``) and its own invariants."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st

import ebcadrl.sim.orca as orca_mod
from ebcadrl.sim.orca import orca_velocities, preferred_velocity
from ebcadrl.sim.orca_bench import benchmark_orca, default_scene

FREE_SCENARIOS = ["head_on_2", "crossing_4", "circle_12", "square_crossing_24", "square_crossing_24_static_3",
                  "overlap_4"]



def _load(folder, name):
    path = folder / f"{name}.json"  # data/reference/orca is in the repo: a missing file is a failure
    data = json.loads(path.read_text())
    agents = data["agents"]

    def col(key):
        return torch.tensor([a[key] for a in agents], dtype=torch.float32)

    max_neighbors = {a["maxNeighbors"] for a in agents}
    assert len(max_neighbors) == 1, "the batched solver takes one max_neighbors per call"
    return data, {
        "position": torch.tensor([a["position"] for a in agents], dtype=torch.float32),
        "velocity": torch.tensor([a["velocity"] for a in agents], dtype=torch.float32),
        "radius": col("radius"),
        "max_speed": col("maxSpeed"),
        "neighbor_dist": col("neighborDist"),
        "time_horizon": col("timeHorizon"),
        "max_neighbors": max_neighbors.pop(),
        "static": torch.tensor([a["static"] for a in agents]),
    }


def _step(s, p, v, pref, time_step, **kw):
    return orca_velocities(p, v, pref, s["radius"], s["max_speed"], time_step=time_step,
                           neighbor_dist=s["neighbor_dist"], max_neighbors=s["max_neighbors"],
                           time_horizon=s["time_horizon"], static=s["static"],
                           static_responsibility="half", **kw)


def _steps(data):
    for st_ in data["steps"]:
        yield (torch.tensor(st_["pref_velocity"], dtype=torch.float32),
               torch.tensor(st_["position"], dtype=torch.float32),
               torch.tensor(st_["velocity"], dtype=torch.float32))


@pytest.mark.parametrize("name", FREE_SCENARIOS)
def test_free_replay_matches_rvo2(orca_reference, name, mode):
    """40 free steps from the initial state with RVO2's preferred velocities: within 1e-4 m of RVO2.

    The tolerance is the issue's; in fact every scenario is bit-exact except circle_12, whose float32 distance
    ties RVO2 breaks in kd-tree order (orca.md §10: about 1e-8 m from that alone).
    """
    data, s = _load(orca_reference, name)
    dt = data["timeStep"]
    p, v = s["position"].clone(), s["velocity"].clone()
    worst = 0.0
    for pref, ref_p, _ in _steps(data):
        v = _step(s, p, v, pref, dt)
        p = p + v * dt
        worst = max(worst, (p - ref_p).norm(dim=-1).max().item())
    assert worst <= 1e-4, f"{name}: position error {worst:.3g} m after free steps"
    if name != "circle_12":
        assert worst == 0.0


def data_final_position(data):
    return torch.tensor(data["steps"][-1]["position"], dtype=torch.float32)


@pytest.mark.slow  # ~2 min of compiling on a cold Inductor cache; the crowd test covers the env's path
def test_compiled_step_gives_the_same_bits(orca_reference):
    """``compile=True`` (the torch step through torch.compile) changes no bit: RVO2's 27-entity scene for
    40 free steps (per-agent parameters, static discs with half responsibility), a graph variant of its
    own (the env passes scalar parameters), against the default step and RVO2's trajectory."""
    data, s = _load(orca_reference, "square_crossing_24_static_3")
    dt = data["timeStep"]
    p, v = s["position"].clone(), s["velocity"].clone()
    q, w = p.clone(), v.clone()
    for pref, _, _ in _steps(data):
        v = _step(s, p, v, pref, dt)
        w = _step(s, q, w, pref, dt, compile=True, kernel="torch")
        assert torch.equal(w, v)
        p, q = p + v * dt, q + w * dt
    assert torch.equal(q, data_final_position(data))  # and both are RVO2's trajectory


def test_compiled_step_gives_the_same_bits_on_a_crowd(monkeypatch):
    """The compiled step on 40 crowded 27-entity scenes with ~10% absent entities, 16 steps, equals the
    eager one bit for bit, through every path the compiled code adds: blocks of 16 environments (the last
    one padded with copies), LP3 on the gathered rows, its later lines solved masked for all lines (8 steps)
    and on the gathered (line, row) pairs (8 steps, ``_PAIRS_MIN`` lowered so that every block takes that
    path)."""
    monkeypatch.setattr(orca_mod, "_BLOCK_AGENTS", 16 * 27)
    scene = default_scene(40, seed=3)
    p = scene["position"]
    v = torch.zeros_like(p)
    present = torch.rand(p.shape[:2], generator=torch.Generator().manual_seed(6)) < 0.9
    kw = dict(time_step=0.25, neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, static=scene["static"],
              present=present)
    lp3_rows = 0
    for step in range(16):
        if step == 8:
            monkeypatch.setattr(orca_mod, "_PAIRS_MIN", 1)
        pref = preferred_velocity(p, scene["goal"], scene["v_pref"], 0.25)
        eager = orca_velocities(p, v, pref, scene["radius"], scene["v_pref"], **kw, kernel="torch")
        compiled = orca_velocities(p, v, pref, scene["radius"], scene["v_pref"], **kw, kernel="torch",
                                   compile=True)
        assert torch.equal(compiled, eager), f"step {step}"
        lp3_rows += int((eager.norm(dim=-1) < pref.norm(dim=-1) - 1e-3).sum())
        p, v = p + eager * 0.25, eager
    assert lp3_rows > 1000  # the crowd constrains many agents (a real test of the linear programs)


def test_dense_grid_stepwise(orca_reference, mode):
    """dense_grid_25 resynchronised every step: >= 99% of agent-steps within 1e-4 m/s of RVO2.

    Exact distance ties are common on the grid; RVO2 orders them by kd-tree visit order and we by index,
    which changes LP3's answer on a few agent-steps (orca.md §10.3), so this scenario is not replayed free.
    """
    data, s = _load(orca_reference, "dense_grid_25")
    dt = data["timeStep"]
    p, v = s["position"], s["velocity"]
    close = exact = total = 0
    for pref, ref_p, ref_v in _steps(data):
        new_v = _step(s, p, v, pref, dt)
        err = (new_v - ref_v).norm(dim=-1)
        close += int((err <= 1e-4).sum())
        exact += int((new_v == ref_v).all(-1).sum())
        total += err.numel()
        p, v = ref_p, ref_v
    assert close / total >= 0.99, f"only {close}/{total} agent-steps within 1e-4 m/s"
    # orca.md §10: a float32 restatement with ties by index differs from RVO2 on exactly 8 agent-steps here
    assert exact >= total - 8


def _random_state(batch, n, seed, static_frac=0.2):
    g = torch.Generator().manual_seed(seed)
    p = (torch.rand(batch, n, 2, generator=g) - 0.5) * 6
    v = (torch.rand(batch, n, 2, generator=g) - 0.5) * 2
    pref = (torch.rand(batch, n, 2, generator=g) - 0.5) * 3
    radius = 0.1 + 0.4 * torch.rand(batch, n, generator=g)
    vmax = 0.5 + torch.rand(batch, n, generator=g)
    static = torch.rand(batch, n, generator=g) < static_frac
    return p, v, pref, radius, vmax, static


def _orca(p, v, pref, radius, vmax, static=None, present=None, **kw):
    kw.setdefault("max_neighbors", 10)
    kw.setdefault("neighbor_dist", 10.0)
    return orca_velocities(p, v, pref, radius, vmax, time_step=0.25, time_horizon=5.0, static=static,
                           present=present, **kw)


def test_paths_agree_on_crowded_scene(monkeypatch):
    """The benchmark scene (LP3 on many rows) gives identical bits on all code paths and block sizes, the C
    step's among them."""
    sc = default_scene(6, seed=3)
    p, v = sc["position"], torch.zeros_like(sc["position"])
    args = (sc["radius"], sc["v_pref"])
    outs = {}
    torch_paths = {"dense": {"_LAZY_MIN": 1 << 60}, "lazy": {"_LAZY_MIN": 0}, "device": {"_HOST_DEVICES": ()},
                   "blocks": {"_BLOCK_AGENTS": 40, "_LAZY_MIN": 0}}
    paths = {"c": {}, **{name: {**attrs, "_AUTO_C": False} for name, attrs in torch_paths.items()}}
    for name, attrs in paths.items():
        with monkeypatch.context() as m:
            for k, val in attrs.items():
                m.setattr(orca_mod, k, val)
            q, w, traj = p, v, []
            for _ in range(12):
                pref = preferred_velocity(q, sc["goal"], sc["v_pref"], 0.25)
                w = _orca(q, w, pref, *args, static=sc["static"])
                q = q + w * 0.25
                traj.append(w)
            outs[name] = torch.stack(traj)
    for name, out in outs.items():
        assert torch.equal(out, outs["dense"]), name


def test_batching_invariance():
    """A scene gives the same bits alone and stacked in a batch, whatever the padding with absent agents."""
    torch.manual_seed(0)
    p, v, pref, radius, vmax, static = (t[0] for t in _random_state(1, 9, seed=1))
    alone = _orca(p, v, pref, radius, vmax, static=static)
    n_pad = 12
    layouts = [torch.arange(9), torch.arange(9) + 3, torch.tensor([0, 2, 3, 5, 6, 7, 9, 10, 11])]
    P = torch.full((3, n_pad, 2), float("nan"))  # absent agents may hold garbage
    V, O = torch.full_like(P, float("nan")), torch.full_like(P, float("nan"))
    Rad, Vmax = torch.full((3, n_pad), float("nan")), torch.full((3, n_pad), float("nan"))
    Stat = torch.zeros(3, n_pad, dtype=torch.bool)
    Pres = torch.zeros(3, n_pad, dtype=torch.bool)
    for b, slots in enumerate(layouts):
        P[b, slots], V[b, slots], O[b, slots] = p, v, pref
        Rad[b, slots], Vmax[b, slots], Stat[b, slots], Pres[b, slots] = radius, vmax, static, True
    out = _orca(P, V, O, Rad, Vmax, static=Stat, present=Pres)
    for b, slots in enumerate(layouts):
        assert torch.equal(out[b, slots], alone), b
        absent = torch.ones(n_pad, dtype=torch.bool)
        absent[slots] = False
        assert torch.equal(out[b, absent], torch.zeros(int(absent.sum()), 2))
    # and with two leading batch dims
    two = [t.expand(2, *t.shape) for t in (P, V, O, Rad, Vmax, Stat, Pres)]
    out2 = _orca(*two[:5], static=two[5], present=two[6])
    assert torch.equal(out2[0], out) and torch.equal(out2[1], out)


def test_absent_agents_have_no_effect():
    p, v, pref, radius, vmax, _ = (t[0] for t in _random_state(1, 6, seed=2))
    base = _orca(p, v, pref, radius, vmax)
    # an absent agent right in the middle of the crowd, on a collision course with everybody
    p2 = torch.cat([p, p.mean(0, keepdim=True)])
    v2 = torch.cat([v, torch.tensor([[1.0, -1.0]])])
    pref2 = torch.cat([pref, torch.tensor([[1.0, 0.0]])])
    present = torch.tensor([True] * 6 + [False])
    radius2, vmax2 = torch.cat([radius, torch.tensor([2.0])]), torch.cat([vmax, torch.tensor([1.0])])
    out = _orca(p2, v2, pref2, radius2, vmax2, present=present)
    assert torch.equal(out[:6], base)
    assert torch.equal(out[6], torch.zeros(2))
    # all absent
    none = _orca(p2, v2, pref2, radius2, vmax2, present=torch.zeros(7, dtype=torch.bool))
    assert torch.equal(none, torch.zeros(7, 2))


def test_static_agents_never_move():
    p, v, pref, radius, vmax, static = _random_state(4, 10, seed=3, static_frac=0.4)
    for _ in range(10):
        new_v = _orca(p, v, pref, radius, vmax, static=static)  # static discs even get a velocity and a goal
        assert torch.equal(new_v[static], torch.zeros(int(static.sum()), 2))
        p_new = p + new_v * 0.25
        assert torch.equal(p_new[static], p[static])
        p, v = p_new, new_v


def _disc_run(responsibility, start, goal, steps):
    """One agent (radius 0.3) walking towards a static disc (radius 0.5) at the origin; gaps per step."""
    p = torch.tensor([start, [0.0, 0.0]])
    g = torch.tensor([goal, [0.0, 0.0]])
    radius, v_pref = torch.tensor([0.3, 0.5]), torch.tensor([1.0, 0.0])
    static = torch.tensor([False, True])
    v = torch.zeros(2, 2)
    gaps = []
    for _ in range(steps):
        pref = preferred_velocity(p, g, v_pref, 0.25)
        v = _orca(p, v, pref, radius, v_pref, static=static, static_responsibility=responsibility)
        p = p + v * 0.25
        gaps.append(((p[0] - p[1]).norm() - 0.8).item())
    return gaps


def test_full_responsibility_keeps_further_from_static_discs():
    # overlapping by 0.1 m and pushing in: "full" is out after one step, "half" only half way (RVO2's
    # zero-speed agents expect the disc to take the other half)
    full = _disc_run("full", [-0.7, 0.0], [0.0, 0.0], 1)
    half = _disc_run("half", [-0.7, 0.0], [0.0, 0.0], 1)
    assert full[0] == pytest.approx(0.0, abs=1e-5)
    assert half[0] == pytest.approx(-0.05, abs=1e-5)
    # walking straight at the disc: the agent stops further away with "full"
    full = _disc_run("full", [-3.0, 0.0], [0.0, 0.0], 40)
    half = _disc_run("half", [-3.0, 0.0], [0.0, 0.0], 40)
    assert min(full) > min(half) > 0


def test_coincident_agents_are_finite_and_pushed_apart():
    """RVO2 divides by |w| = 0 here (NaN); we push the pair apart along x, reciprocally."""
    p = torch.tensor([[1.0, 1.0], [1.0, 1.0], [4.0, 4.0]])
    v = torch.tensor([[0.2, 0.1], [0.2, 0.1], [0.0, 0.0]])
    out = _orca(p, v, torch.zeros(3, 2), torch.full((3,), 0.3), torch.ones(3))
    assert torch.isfinite(out).all()
    assert out[0, 0] > v[0, 0] and out[1, 0] < v[1, 0]


def test_no_neighbours_gives_clipped_preferred_velocity():
    p, v, pref, radius, vmax, _ = (t[0] for t in _random_state(1, 5, seed=4))
    out = _orca(p, v, pref, radius, vmax, max_neighbors=0)
    speed = pref.norm(dim=-1, keepdim=True)
    expected = torch.where(speed > vmax.unsqueeze(-1), pref / speed * vmax.unsqueeze(-1), pref)
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=0)
    far = _orca(p, v, pref, radius, vmax, neighbor_dist=1e-3)  # nobody in range
    assert torch.equal(far, out)


def test_preferred_velocity_does_not_overshoot():
    g = torch.Generator().manual_seed(5)
    p = (torch.rand(64, 2, generator=g) - 0.5) * 10
    goal = p + (torch.rand(64, 2, generator=g) - 0.5) * torch.logspace(-4, 1, 64).unsqueeze(-1)
    goal[0] = p[0]
    v_pref = 0.3 + torch.rand(64, generator=g)
    pv = preferred_velocity(p, goal, v_pref, 0.25)
    dist = (goal - p).norm(dim=-1)
    speed = pv.norm(dim=-1)
    assert torch.equal(pv[0], torch.zeros(2))
    assert (speed <= v_pref * (1 + 1e-6)).all()
    assert (speed * 0.25 <= dist * (1 + 1e-5)).all()  # never past the goal (float32 rounding aside)
    cos = (pv * (goal - p)).sum(-1)[1:] / (speed * dist)[1:]
    assert (cos > 1 - 1e-5).all()
    near = dist < v_pref * 0.25  # lands on the goal in one step
    assert ((p + pv * 0.25 - goal)[near].norm(dim=-1) <= 1e-5).all()


def test_bad_arguments_raise():
    p, v, pref, radius, vmax, static = (t[0] for t in _random_state(1, 4, seed=6))
    ok = {"time_step": 0.25, "neighbor_dist": 10.0, "max_neighbors": 10, "time_horizon": 5.0}
    with pytest.raises(ValueError, match="static_responsibility"):
        orca_velocities(p, v, pref, radius, vmax, **ok, static_responsibility="quarter")
    with pytest.raises(ValueError, match="velocity"):
        orca_velocities(p, v[:3], pref, radius, vmax, **ok)
    with pytest.raises(ValueError, match="radius"):
        orca_velocities(p, v, pref, radius[:, None], vmax, **ok)
    with pytest.raises(ValueError, match="float32"):
        orca_velocities(p.double(), v, pref, radius, vmax, **ok)
    with pytest.raises(ValueError, match="position"):
        orca_velocities(p[:, 0], v, pref, radius, vmax, **ok)
    with pytest.raises(ValueError, match="static"):
        orca_velocities(p, v, pref, radius, vmax, **ok, static=static.float())
    with pytest.raises(ValueError, match="present"):
        orca_velocities(p, v, pref, radius, vmax, **ok, present=static[:2])
    with pytest.raises(ValueError, match="max_neighbors"):
        orca_velocities(p, v, pref, radius, vmax, **{**ok, "max_neighbors": -1})
    with pytest.raises(ValueError, match="max_neighbors"):
        orca_velocities(p, v, pref, radius, vmax, **{**ok, "max_neighbors": 2.0})
    with pytest.raises(ValueError, match="time_step"):
        orca_velocities(p, v, pref, radius, vmax, **{**ok, "time_step": 0.0})
    with pytest.raises(ValueError, match="time_horizon"):
        orca_velocities(p, v, pref, radius, vmax, **{**ok, "time_horizon": torch.ones(3)})
    with pytest.raises(ValueError, match="neighbor_dist"):
        orca_velocities(p, v, pref, radius, vmax, **{**ok, "neighbor_dist": "far"})


def test_per_agent_parameters_broadcast():
    p, v, pref, radius, vmax, _ = _random_state(2, 5, seed=7)
    a = _orca(p, v, pref, radius, vmax)
    b = orca_velocities(p, v, pref, radius, vmax, time_step=torch.full((2, 5), 0.25), max_neighbors=10,
                        neighbor_dist=torch.full((5,), 10.0), time_horizon=torch.tensor(5.0))
    assert torch.equal(a, b)


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 7), batch=st.integers(1, 3), k=st.integers(0, 8), seed=st.integers(0, 10_000))
@example(n=7, batch=3, k=3, seed=134)
def test_property_finite_rvo2_arithmetic_and_row_independent(n, batch, k, seed):
    p, v, pref, radius, vmax, static = _random_state(batch, n, seed)
    present = torch.rand(batch, n, generator=torch.Generator().manual_seed(seed + 1)) < 0.85
    out = _orca(p, v, pref, radius, vmax, static=static, present=present, max_neighbors=k, kernel="torch")
    assert torch.equal(_orca(p, v, pref, radius, vmax, static=static, present=present, max_neighbors=k,
                             kernel="c"), out)
    assert torch.isfinite(out).all()
    assert torch.equal(out[~present | static], torch.zeros(int((~present | static).sum()), 2))
    for b in range(batch):
        row = _orca(p[b], v[b], pref[b], radius[b], vmax[b], static=static[b], present=present[b],
                    max_neighbors=k, kernel="torch")
        assert torch.equal(row, out[b])
        # RVO2's float32 arithmetic (the scalar restatement below; absent agents are nobody's neighbour,
        # so they are left out of it): the same bits
        m = present[b]
        ref, in_lp3 = _scalar_orca(*(t[b][m].numpy() for t in (p, v, pref, radius, vmax, static)),
                                   0.25, 10.0, k, 5.0)
        assert np.array_equal(ref, out[b][m].numpy()), (b, np.abs(ref - out[b][m].numpy()).max())
        # LP2 keeps inside the speed disc up to float32 rounding of a line/disc intersection: where a line
        # grazes the disc RVO2 itself overshoots by up to ~6e-5 relative (hypothesis found n=5, batch=3,
        # k=4, seed=328: 0.57867289 vs 0.57865214), hence 1e-4. LP3 has no such bound: two nearly parallel
        # lines meet far away, and LP1's discriminant on a projected line through a point |q| from the
        # origin loses ~eps·|q|² to cancellation. The example above (row 2, agent 6: a projected line
        # 236 m out) ends at 1.0023 × max speed, as RVO2 itself does (pyrvo, the same inputs with
        # static_responsibility="half", gives the same bits), so LP3's agents are held to the bits alone.
        speed, bound = out[b][m].norm(dim=-1), vmax[b][m] * (1 + 1e-4)
        assert (speed[torch.from_numpy(~in_lp3)] <= bound[torch.from_numpy(~in_lp3)]).all()


def test_benchmark_records():
    recs = benchmark_orca(batch_sizes=(2,), steps=1, warmup=1, repeats=1)
    assert recs == [{"name": "orca_agent_steps_per_s", "batch": 2, "value": recs[0]["value"],
                     "unit": "agent-steps/s", "device": "cpu", "compiled": False, "kernel": "c"}]
    assert recs[0]["value"] > 0
    (rec,) = benchmark_orca(batch_sizes=(2,), steps=1, warmup=1, repeats=1, kernel="torch")
    assert rec["kernel"] == "torch" and rec["value"] > 0


# ------------------------------------------------------------------------------------------------------
# An independent oracle: orca.md §2-§6 written out one float32 operation at a time (numpy scalars), ties by
# index. The RVO2 data only has zero-speed agents with half responsibility; this checks the default "full"
# static responsibility and LP3 on a crowded scene.

F = np.float32


def _det(ax, ay, bx, by):
    return F(ax * by) - F(ay * bx)


def _lp1(lines, i, radius, opt, direction_opt):
    px, py, dx, dy = lines[i]
    b = F(px * dx) + F(py * dy)
    disc = F(F(b * b) + F(radius * radius)) - F(F(px * px) + F(py * py))
    if disc < 0:
        return None
    t_left, t_right = -b - np.sqrt(disc), -b + np.sqrt(disc)
    for qx, qy, ex, ey in lines[:i]:
        den, num = _det(dx, dy, ex, ey), _det(ex, ey, F(px - qx), F(py - qy))
        if abs(den) <= F(1e-5):
            if num < 0:
                return None
            continue
        if den >= 0:
            t_right = min(t_right, F(num / den))
        else:
            t_left = max(t_left, F(num / den))
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if F(F(opt[0] * dx) + F(opt[1] * dy)) > 0 else t_left
    else:
        t = F(F(dx * F(opt[0] - px)) + F(dy * F(opt[1] - py)))
        t = t_left if t < t_left else (t_right if t > t_right else t)
    return F(px + F(t * dx)), F(py + F(t * dy))


def _lp2(lines, radius, opt, direction_opt):
    sq = F(F(opt[0] * opt[0]) + F(opt[1] * opt[1]))
    if direction_opt:
        res = F(opt[0] * radius), F(opt[1] * radius)
    elif sq > F(radius * radius):
        inv = F(F(1) / np.sqrt(sq))
        res = F(F(opt[0] * inv) * radius), F(F(opt[1] * inv) * radius)
    else:
        res = opt
    for i, (px, py, dx, dy) in enumerate(lines):
        if _det(dx, dy, F(px - res[0]), F(py - res[1])) > 0:
            new = _lp1(lines, i, radius, opt, direction_opt)
            if new is None:
                return i, res
            res = new
    return len(lines), res


def _lp3(lines, begin, radius, res):
    distance = F(0)
    for i in range(begin, len(lines)):
        px, py, dx, dy = lines[i]
        if _det(dx, dy, F(px - res[0]), F(py - res[1])) > distance:
            proj = []
            for qx, qy, ex, ey in lines[:i]:
                d = _det(dx, dy, ex, ey)
                if abs(d) <= F(1e-5):
                    if F(F(dx * ex) + F(dy * ey)) > 0:
                        continue
                    point = F(F(px + qx) * F(0.5)), F(F(py + qy) * F(0.5))
                else:
                    t = F(_det(ex, ey, F(px - qx), F(py - qy)) / d)
                    point = F(px + F(t * dx)), F(py + F(t * dy))
                ux, uy = F(ex - dx), F(ey - dy)
                inv = F(F(1) / np.sqrt(F(F(ux * ux) + F(uy * uy))))
                proj.append((*point, F(ux * inv), F(uy * inv)))
            count, new = _lp2(proj, radius, (-dy, dx), True)
            if count == len(proj):
                res = new
            distance = _det(dx, dy, F(px - res[0]), F(py - res[1]))
    return res


def _scalar_orca(p, v, pref, radius, vmax, static, time_step, neighbor_dist, max_neighbors, time_horizon):
    """One step of one environment, ``static_responsibility="full"``; returns the velocities ``[n, 2]`` and
    which agents LP3 solved (``[n]`` bool)."""
    n = len(p)
    out = np.zeros((n, 2), dtype=F)
    inv_tau, inv_dt = F(F(1) / F(time_horizon)), F(F(1) / F(time_step))
    v = np.where(static[:, None], F(0), v).astype(F)
    in_lp3 = np.zeros(n, dtype=bool)
    for a in range(n):
        if static[a]:
            continue
        near = []
        for b in range(n):
            dx, dy = F(p[a, 0] - p[b, 0]), F(p[a, 1] - p[b, 1])
            d2 = F(F(dx * dx) + F(dy * dy))
            if b != a and d2 < F(F(neighbor_dist) * F(neighbor_dist)):
                near.append((d2, b))
        near.sort(key=lambda item: item[0])
        lines = []
        for _, b in near[:max_neighbors]:
            xx, xy = F(p[b, 0] - p[a, 0]), F(p[b, 1] - p[a, 1])
            nux, nuy = F(v[a, 0] - v[b, 0]), F(v[a, 1] - v[b, 1])
            d2 = F(F(xx * xx) + F(xy * xy))
            R = F(radius[a] + radius[b])
            R2 = F(R * R)
            inv = inv_tau if d2 > R2 else inv_dt
            wx, wy = F(nux - F(inv * xx)), F(nuy - F(inv * xy))
            wl2, s = F(F(wx * wx) + F(wy * wy)), F(F(wx * xx) + F(wy * xy))
            if d2 <= R2 or (s < 0 and F(s * s) > F(R2 * wl2)):
                wl = np.sqrt(wl2)
                uwx, uwy = F(wx * F(F(1) / wl)), F(wy * F(F(1) / wl))
                dirx, diry = uwy, -uwx
                c = F(F(R * inv) - wl)
                ux, uy = F(c * uwx), F(c * uwy)
            else:
                leg, inv_d2 = np.sqrt(F(d2 - R2)), F(F(1) / d2)
                if _det(xx, xy, wx, wy) > 0:
                    dirx = F(F(F(xx * leg) - F(xy * R)) * inv_d2)
                    diry = F(F(F(xx * R) + F(xy * leg)) * inv_d2)
                else:
                    dirx = F(-F(F(xx * leg) + F(xy * R)) * inv_d2)
                    diry = F(-F(F(-F(xx * R)) + F(xy * leg)) * inv_d2)
                dp = F(F(nux * dirx) + F(nuy * diry))
                ux, uy = F(F(dp * dirx) - nux), F(F(dp * diry) - nuy)
            share = F(1) if static[b] else F(0.5)
            lines.append((F(v[a, 0] + F(share * ux)), F(v[a, 1] + F(share * uy)), dirx, diry))
        count, res = _lp2(lines, vmax[a], (F(pref[a, 0]), F(pref[a, 1])), False)
        if count < len(lines):
            res = _lp3(lines, count, vmax[a], res)
            in_lp3[a] = True
        out[a] = res
    return out, in_lp3


def test_matches_scalar_restatement_with_full_responsibility(mode):
    sc = default_scene(3, seed=4)
    p, v = sc["position"], torch.zeros_like(sc["position"])
    lp3_agents = 0
    for k in range(12):
        pref = preferred_velocity(p, sc["goal"], sc["v_pref"], 0.25)
        new_v = _orca(p, v, pref, sc["radius"], sc["v_pref"], static=sc["static"])
        if k >= 6:  # once the crowd has closed in
            for b in range(3):
                row = (t[b].numpy() for t in (p, v, pref, sc["radius"], sc["v_pref"], sc["static"]))
                ref, in_lp3 = _scalar_orca(*row, 0.25, 10.0, 10, 5.0)
                assert np.array_equal(ref, new_v[b].numpy()), (k, b)
                lp3_agents += int(in_lp3.sum())
        p, v = p + new_v * 0.25, new_v
    assert lp3_agents > 0  # the infeasible case was exercised


@pytest.mark.parametrize("responsibility", ["full", "half"])
def test_c_step_gives_the_torch_bits(responsibility):
    """The C step (``kernel="c"``) equals the torch step bit for bit on random scenes of 2-40 agents
    with absent agents, static discs, K from 0 to 12, per-agent time steps, horizons and neighbour
    distances (short ones, so that the range test matters), and two leading batch dims."""
    for seed in range(60):
        g = torch.Generator().manual_seed(seed)
        n = 2 + seed % 39
        p, v, pref, radius, vmax, static = _random_state(4, n, seed)
        present = torch.rand(4, n, generator=g) < 0.85
        kw = dict(time_step=0.1 + 0.3 * torch.rand(4, n, generator=g), max_neighbors=seed % 13,
                  neighbor_dist=0.5 + 4 * torch.rand(4, n, generator=g),
                  time_horizon=1 + 5 * torch.rand(4, n, generator=g), static=static, present=present,
                  static_responsibility=responsibility)
        shape = (2, 2, n)
        args = [t.reshape(*shape, *t.shape[2:]) for t in (p, v, pref, radius, vmax)]
        kw = {k: t.reshape(shape) if isinstance(t, torch.Tensor) else t for k, t in kw.items()}
        out = orca_velocities(*args, **kw, kernel="c")
        assert torch.equal(out, orca_velocities(*args, **kw, kernel="torch")), seed


def test_c_step_follows_the_crowd_and_rvo2(orca_reference):
    """Along RVO2's own 27-entity trajectory (per-agent parameters, half responsibility) the C step gives
    RVO2's final positions, and along 30 steps of 64 crowded scenes it gives the torch step's bits."""
    data, s = _load(orca_reference, "square_crossing_24_static_3")
    dt = data["timeStep"]
    p, v = s["position"].clone(), s["velocity"].clone()
    for pref, _, _ in _steps(data):
        v = _step(s, p, v, pref, dt, kernel="c")
        p = p + v * dt
    assert torch.equal(p, data_final_position(data))
    sc = default_scene(64, seed=5)
    p, v = sc["position"], torch.zeros_like(sc["position"])
    for _ in range(30):
        pref = preferred_velocity(p, sc["goal"], sc["v_pref"], 0.25)
        c = _orca(p, v, pref, sc["radius"], sc["v_pref"], static=sc["static"], kernel="c")
        torch_step = _orca(p, v, pref, sc["radius"], sc["v_pref"], static=sc["static"], kernel="torch")
        assert torch.equal(c, torch_step)
        p, v = p + c * 0.25, c


def test_kernel_choice_and_its_errors(monkeypatch):
    """``kernel="auto"`` takes the C step on the CPU without obstacles (whatever ``compile`` says), the
    torch step otherwise; ``kernel="c"`` where it cannot run and an unknown kernel are refused, saying
    why."""
    p, v, pref, radius, vmax, static = _random_state(2, 5, seed=1)
    calls = []
    real = orca_mod.orca_step_c
    monkeypatch.setattr(orca_mod, "orca_step_c", lambda *a: calls.append(1) or real(*a))
    _orca(p, v, pref, radius, vmax, static=static)
    _orca(p, v, pref, radius, vmax, static=static, compile=True)  # compile serves the torch step
    assert calls == [1, 1]
    _orca(p, v, pref, radius, vmax, static=static, kernel="torch")
    square = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
    walls = orca_mod.polygon_obstacles(torch.tensor([square]))  # one set, shared by both scenes
    _orca(p, v, pref, radius, vmax, obstacles=walls, time_horizon_obst=5.0)
    assert calls == [1, 1]
    with pytest.raises(ValueError, match="no polygon obstacles"):
        _orca(p, v, pref, radius, vmax, obstacles=walls, time_horizon_obst=5.0, kernel="c")
    with pytest.raises(ValueError, match="kernel must be one of"):
        _orca(p, v, pref, radius, vmax, kernel="fortran")
