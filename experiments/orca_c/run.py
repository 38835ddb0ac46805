"""ORCA's three CPU steps against RVO2 itself along the crowd's evolution (issue 23, item 4).

    python experiments/orca_c/run.py [--batches 256,1024] [--steps 0,12,30] [--rounds 3]

``bench sim`` times the default crowd's first steps; the crowd closes in later, and every solver's
cost changes with it. Here the default 27-entity scene walks free (the C step moves it), and at the
chosen steps the C step, eager torch, compiled torch and RVO2 (``pyrvo``: 32 of the scenes rebuilt as
simulators on the very same states, ``doStep`` only) are timed alternately, one thread, ``--rounds``
times; the medians are printed with the ratios to RVO2.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from ebcadrl.sim.orca import orca_velocities, preferred_velocity
from ebcadrl.sim.orca_bench import default_scene

KERNELS = {"C": dict(kernel="c"), "eager torch": dict(kernel="torch"),
           "compiled torch": dict(kernel="torch", compile=True)}


def rvo2_rate(sc, p, v, pref, scenes: int = 32) -> float:
    """RVO2's agent-steps/s on the first ``scenes`` scenes of the state ``p, v, pref``."""
    import pyrvo

    n, seconds = p.shape[1], 0.0
    for b in range(scenes):
        sim = pyrvo.RVOSimulator(0.25, 10.0, 10, 5.0, 5.0, 0.3, 1.0)
        for i in range(n):
            a = sim.add_agent(tuple(p[b, i].tolist()))
            sim.set_agent_radius(a, float(sc["radius"][b, i]))
            sim.set_agent_max_speed(a, float(sc["v_pref"][b, i]))
            sim.set_agent_velocity(a, tuple(v[b, i].tolist()))
            sim.set_agent_pref_velocity(a, tuple(pref[b, i].tolist()))
        t = time.perf_counter()
        sim.do_step()
        seconds += time.perf_counter() - t
    return scenes * n / seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="256,1024")
    ap.add_argument("--steps", default="0,12,30")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    timed = {int(s) for s in args.steps.split(",")}
    for B in map(int, args.batches.split(",")):
        sc = default_scene(B, seed=0)
        n = sc["position"].shape[1]
        p, v = sc["position"], torch.zeros_like(sc["position"])
        for k in range(max(timed) + 1):
            pref = preferred_velocity(p, sc["goal"], sc["v_pref"], 0.25)

            def step(kw, p=p, v=v, pref=pref, sc=sc):
                return orca_velocities(p, v, pref, sc["radius"], sc["v_pref"], time_step=0.25,
                                       neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0,
                                       static=sc["static"], **kw)

            if k in timed:
                rates = {name: [] for name in (*KERNELS, "RVO2")}
                for kw in KERNELS.values():
                    step(kw)  # compiles once
                for _ in range(args.rounds):
                    for name, kw in KERNELS.items():
                        t = time.perf_counter()
                        for _ in range(3):
                            step(kw)
                        rates[name].append(B * n * 3 / (time.perf_counter() - t))
                    rates["RVO2"].append(rvo2_rate(sc, p, v, pref))
                med = {name: statistics.median(r) for name, r in rates.items()}
                print(f"B={B} step {k}: " + ", ".join(
                    f"{name} {med[name]:.3g} ({med[name] / med['RVO2']:.2f}x RVO2)" for name in KERNELS)
                    + f"; RVO2 {med['RVO2']:.3g} agent-steps/s", flush=True)
            new_v = step(KERNELS["C"])
            p, v = p + new_v * 0.25, new_v


if __name__ == "__main__":
    main()
