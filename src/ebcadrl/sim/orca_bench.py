"""Throughput of the batched ORCA step on the default 27-entity scene (docs/design.md §9).

``python -m ebcadrl.sim.orca_bench [--walls W]`` prints one record per batch size (``--walls``: W random
3 m x 1 m walls per scene, avoided as RVO2 polygon obstacles).
"""

from __future__ import annotations

import time

import torch

from ebcadrl.sim.orca import orca_kernel, orca_velocities, polygon_obstacles, preferred_velocity

__all__ = ["benchmark_orca", "benchmark_rvo2", "default_scene", "random_walls", "rvo2_unavailable"]


def default_scene(batch: int, *, num_moving: int = 24, num_static: int = 3, width: float = 11.0,
                  seed: int = 0, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """A square-crossing-like scene per environment: ``batch`` environments of ``num_moving`` moving
    entities (start and goal on opposite halves of a ``width`` m square, radius 0.1-0.6 m, v_pref
    0.3-1.5 m/s) and ``num_static`` static discs (radius 0.3-0.7 m) near the centre, placed without
    overlap by rejection sampling (200 tries per entity).

    Returns float32 tensors ``position``/``goal`` ``[B, N, 2]`` (m), ``radius``/``v_pref`` ``[B, N]``
    and ``static`` ``[B, N]`` bool, with ``N = num_moving + num_static`` and the static discs last.
    """
    g = torch.Generator().manual_seed(seed)
    n = num_moving + num_static
    half = width / 2
    is_static = torch.arange(n) >= num_moving
    radius = torch.where(is_static, 0.3 + 0.4 * torch.rand(batch, n, generator=g),
                         0.1 + 0.5 * torch.rand(batch, n, generator=g)) + 0.01
    v_pref = torch.where(is_static, 0.0, 0.3 + 1.2 * torch.rand(batch, n, generator=g))
    pos = torch.zeros(batch, n, 2)
    goal = torch.zeros(batch, n, 2)
    side = torch.where(torch.rand(batch, n, generator=g) < 0.5, -1.0, 1.0)
    for i in range(n):  # rejection sampling, vectorised over environments
        todo = torch.ones(batch, dtype=torch.bool)
        for _ in range(200):
            cand = (torch.rand(batch, 2, generator=g) - 0.5) * (width - 1.0)
            if i < num_moving:
                cand[:, 1] = side[:, i] * cand[:, 1].abs()
            else:
                cand = cand * 0.5  # static discs around the centre, where the crossings happen
            gap = (cand.unsqueeze(1) - pos[:, :i]).norm(dim=-1) - radius[:, :i] - radius[:, i : i + 1]
            ok = (gap > 0.05).all(dim=1) & todo
            pos[ok, i] = cand[ok]
            todo &= ~ok
            if not todo.any():
                break
        gx = (torch.rand(batch, generator=g) - 0.5) * (width - 1.0)
        gy = -side[:, i] * (torch.rand(batch, generator=g) * (half - 0.5))
        goal[:, i, 0] = torch.where(is_static[i], pos[:, i, 0], gx)
        goal[:, i, 1] = torch.where(is_static[i], pos[:, i, 1], gy)
    return {"position": pos.to(device), "goal": goal.to(device), "radius": radius.to(device),
            "v_pref": v_pref.to(device), "static": is_static.expand(batch, n).contiguous().to(device)}


def random_walls(batch: int, walls: int, *, seed: int = 0, extent: float = 3.0) -> torch.Tensor:
    """``walls`` axis-aligned 3 m x 1 m rectangles per scene, centres uniform in ``[-extent, extent]²``,
    half of them turned by 90°: counter-clockwise vertices ``[batch, walls, 4, 2]`` (m), for
    ``polygon_obstacles``. They may overlap each other and the scene's entities (a timing scene)."""
    g = torch.Generator().manual_seed(seed)
    centre = (torch.rand(batch, walls, 1, 2, generator=g) * 2 - 1) * extent
    half = torch.tensor([1.5, 0.5]).expand(batch, walls, 2).clone()
    turn = torch.rand(batch, walls, generator=g) < 0.5
    half[turn] = half[turn].flip(-1)
    corner = torch.tensor([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    return centre + corner * half.unsqueeze(2)


def benchmark_orca(batch_sizes=(1, 16, 256, 1024), steps: int = 10, device: str = "cpu", *,
                   threads: int | None = 1, warmup: int = 3, repeats: int = 1,
                   time_step: float = 0.25, compile: bool = False, walls: int = 0,
                   kernel: str = "auto") -> list[dict]:
    """Agent-steps per second of a crowd step (preferred velocity + ``orca_velocities`` + integration).

    One agent-step is one entity (moving or static, 27 per environment) advanced by one ``time_step``.
    ORCA parameters are the simulator's: max_neighbors 10, neighbor_dist 10 m, time_horizon 5 s,
    static discs with full responsibility. Each batch size runs ``warmup`` steps, then ``repeats`` timed
    windows of ``steps`` steps each on the evolving crowd; the fastest window is reported (the least
    disturbed by other processes). ``threads`` sets ``torch.set_num_threads`` for the run (and restores it);
    None leaves it alone. ``compile`` passes ``compile=True`` to ``orca_velocities`` (the warm-up
    includes the compilation). ``walls`` > 0 adds that many ``random_walls`` per scene as polygon
    obstacles (time_horizon_obst 5 s; the records then carry ``walls``). ``kernel``: ``orca_velocities``'
    (the records carry the one that ran: ``"c"`` or ``"torch"``). Returns one record per batch size.
    """
    records = []
    old_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        for B in batch_sizes:
            scene = default_scene(B, device=device)
            obstacles = polygon_obstacles(random_walls(B, walls).to(device)) if walls else None
            p = scene["position"]
            v = torch.zeros_like(p)
            n = p.shape[1]
            ran = orca_kernel(kernel, device, obstacles)

            def step(p, v, scene=scene, obstacles=obstacles, ran=ran):
                pv = preferred_velocity(p, scene["goal"], scene["v_pref"], time_step)
                v = orca_velocities(p, v, pv, scene["radius"], scene["v_pref"], time_step=time_step,
                                    neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0,
                                    static=scene["static"], compile=compile, obstacles=obstacles,
                                    time_horizon_obst=5.0 if walls else None, kernel=ran)
                return p + v * time_step, v

            for _ in range(warmup):
                p, v = step(p, v)
            best = float("inf")
            for _ in range(max(1, repeats)):
                if p.is_cuda:
                    torch.cuda.synchronize(p.device)
                t0 = time.perf_counter()
                for _ in range(steps):
                    p, v = step(p, v)
                if p.is_cuda:
                    torch.cuda.synchronize(p.device)
                best = min(best, time.perf_counter() - t0)
            records.append({"name": "orca_agent_steps_per_s", "batch": B, "value": B * n * steps / best,
                            "unit": "agent-steps/s", "device": str(device), "compiled": compile,
                            "kernel": ran,
                            **({"walls": walls} if walls else {})})
    finally:
        if threads is not None:
            torch.set_num_threads(old_threads)
    return records


def rvo2_unavailable() -> str | None:
    """Why RVO2 itself cannot be timed here (a phrase), or None: it needs the ``pyrvo`` bindings
    (``pip install 'ebcadrl[bench]'``)."""
    try:
        import pyrvo  # noqa: F401
    except ImportError:
        return "pyrvo (RVO2's Python bindings) is not installed: pip install 'ebcadrl[bench]'"
    return None


def benchmark_rvo2(scenes: int = 16, steps: int = 20, *, warmup: int = 3, time_step: float = 0.25,
                   seed: int = 0) -> dict:
    """Agent-steps per second of RVO2 itself (``pyrvo``, one core) on ``default_scene``: one
    ``RVOSimulator`` per scene with the simulator's ORCA parameters (max_neighbors 10, neighbor_dist
    10 m, time_horizon 5 s), static discs as agents of max speed 0; only ``doStep`` is timed (the
    preferred velocities are set between steps, outside the clock). Its cost per scene does not
    depend on how many scenes there are, so ``scenes`` only sets the sample. Raises ``ImportError``
    without ``pyrvo``."""
    import pyrvo

    scene = default_scene(scenes, seed=seed)
    n = scene["position"].shape[1]
    pos, goal = scene["position"].tolist(), scene["goal"].tolist()
    radius, v_pref = scene["radius"].tolist(), scene["v_pref"].tolist()
    sims = []
    for b in range(scenes):
        sim = pyrvo.RVOSimulator(time_step, 10.0, 10, 5.0, 5.0, 0.3, 1.0)
        for i in range(n):
            a = sim.add_agent(tuple(pos[b][i]))
            sim.set_agent_radius(a, radius[b][i])
            sim.set_agent_max_speed(a, v_pref[b][i])
        sims.append(sim)

    def set_preferred(b: int, sim) -> None:
        for i in range(n):
            p = sim.get_agent_position(i)
            dx, dy = goal[b][i][0] - p.x, goal[b][i][1] - p.y
            dist = (dx * dx + dy * dy) ** 0.5
            speed = min(v_pref[b][i], dist / time_step) / dist if dist > 1e-9 else 0.0
            sim.set_agent_pref_velocity(i, (dx * speed, dy * speed))

    timed = 0.0
    for k in range(warmup + steps):
        for b, sim in enumerate(sims):
            set_preferred(b, sim)
            t0 = time.perf_counter()
            sim.do_step()
            if k >= warmup:
                timed += time.perf_counter() - t0
    return {"name": "rvo2_agent_steps_per_s", "batch": scenes, "value": scenes * n * steps / timed,
            "unit": "agent-steps/s", "device": "cpu", "compiled": False}


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--walls", type=int, default=0, help="random 3 m x 1 m walls per scene")
    for rec in benchmark_orca(repeats=3, walls=parser.parse_args().walls):
        print(f"{rec['name']} B={rec['batch']:5d} {rec['value']:12.0f} {rec['unit']} ({rec['device']})")
