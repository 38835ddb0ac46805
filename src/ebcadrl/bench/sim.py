"""``bench sim``: RVO2 itself, batched ORCA agent-steps/s (the C step, eager and compiled torch) and
``CrowdNavEnv`` env-steps/s over B."""

from __future__ import annotations

import functools
import math
import statistics

import torch

from ebcadrl.bench.budget import budgeted
from ebcadrl.bench.options import BenchOptions
from ebcadrl.bench.timing import progress, record, time_rate
from ebcadrl.config import Config
from ebcadrl.sim.orca import orca_kernel
from ebcadrl.sim.orca_bench import benchmark_orca, benchmark_rvo2, rvo2_unavailable
from ebcadrl.training.builders import make_env

# The window of the crowd's steps every ORCA solver is timed over (after WINDOW_WARMUP steps): 10 s of the
# default scene, in which its crowd closes in and crosses; RVO2 on RVO2_SCENES scenes of it.
WINDOW_WARMUP, WINDOW_STEPS, QUICK_WINDOW_STEPS = 3, 40, 4
RVO2_SCENES = 64



def window_steps(opts: BenchOptions) -> int:
    """Steps of the crowd every ORCA solver is timed over, RVO2 included: the same window from the
    scene's start for all, so that all see the same states (a solver timed for a fixed time would walk a
    faster one further, into the harder states of a crowd closing in)."""
    return QUICK_WINDOW_STEPS if opts.quick else WINDOW_STEPS


def bench_rvo2(opts: BenchOptions) -> dict:
    """RVO2 itself (``benchmark_rvo2``: ``pyrvo``, one core, ``doStep`` only) on the same 27-entity
    scene, over the same window of steps as the ORCA records, in this run: the baseline they are a ratio
    to. Without ``pyrvo`` the record holds no value and says why (``missing``)."""
    why = rvo2_unavailable()
    if why is not None:
        return {"name": "rvo2_agent_steps_per_s", "batch": RVO2_SCENES, "value": float("nan"),
                "unit": "agent-steps/s", "device": "cpu", "precision": "float64", "threads": 1,
                "missing": why}
    steps = window_steps(opts)
    rates = [benchmark_rvo2(scenes=RVO2_SCENES, steps=steps, warmup=WINDOW_WARMUP)["value"]
             for _ in range(opts.repeats)]
    median = statistics.median(rates)
    return record("rvo2_agent_steps_per_s", RVO2_SCENES, median, "agent-steps/s", opts, precision="float64",
                  calls=steps, repeats=opts.repeats, spread=(max(rates) - min(rates)) / median,
                  threads_used=1)


def bench_orca(batch: int, opts: BenchOptions, kernel: str = "torch", compile: bool = False,
               rvo2: float = math.nan) -> dict:
    """ORCA agent-steps/s (one agent-step: one of the 27 entities advanced by one 0.25 s step) of
    ``benchmark_orca`` on its default scene, over ``window_steps`` after ``WINDOW_WARMUP`` (as RVO2's).
    ``kernel``, ``compile``: ``orca_velocities``' (``"c"``: the C step; ``"torch"``, eager or compiled;
    a compiled step compiles in a first, untimed run); ``rvo2``: RVO2's agent-steps/s measured in this
    run (``vs_rvo2`` is the ratio; NaN when it was not measured)."""
    steps = window_steps(opts)
    run = functools.partial(benchmark_orca, (batch,), device=str(opts.device), threads=None,
                            warmup=WINDOW_WARMUP, steps=steps, compile=compile, kernel=kernel)
    if compile:
        run()
    rates = [run()[0]["value"] for _ in range(opts.repeats)]
    median = statistics.median(rates)
    return record("orca_agent_steps_per_s", batch, median, "agent-steps/s", opts, calls=steps,
                  compiled=compile, kernel=kernel, repeats=opts.repeats,
                  spread=(max(rates) - min(rates)) / median, rvo2=rvo2, vs_rvo2=median / rvo2)


def orca_variants(opts: BenchOptions) -> list[tuple[str, str, bool]]:
    """The ORCA steps ``bench sim`` times: ``(label, kernel, compile)``: the C step where it runs on this
    device, eager torch, and with ``--compile`` compiled torch."""
    variants = [("orca (C)", "c", False)] if orca_kernel("auto", opts.device) == "c" else []
    variants.append(("orca (torch)", "torch", False))
    if opts.compile:
        variants.append(("orca (torch, compiled)", "torch", True))
    return variants


def bench_env_step(batch: int, opts: BenchOptions, *, autoreset: bool) -> dict:
    """Env-steps/s (one env-step: one of ``batch`` scenes advanced by one step) of ``CrowdNavEnv`` on
    the default 27-entity scene with uniformly random discrete actions.

    ``autoreset=False`` times ``env.step`` alone (finished scenes keep being simulated); ``True`` times
    ``env.step_and_maybe_reset``, which also samples new scenes for finished rows, as a collector does,
    and reports ``reset_fraction`` (reset rows per row-step). Both include the oracle preview (the
    entities' next ORCA step) of every step. ORCA's cost depends on the crowd's state (how many rows
    need the LP3 fallback), so the two figures also differ by the states they visit.
    """
    cfg = Config()
    env = make_env(cfg, split="train", num_envs=batch, device=opts.device)
    actions = [env.action_spec.rand() for _ in range(64)]
    state = {"td": env.reset(), "k": 0, "resets": 0}

    def step() -> None:
        td = state["td"]
        td["action"] = actions[state["k"] % len(actions)]
        state["k"] += 1
        if autoreset:
            td, state["td"] = env.step_and_maybe_reset(td)
            state["resets"] += td["next", "done"]  # a tensor: no host sync inside the timed loop
        else:
            state["td"] = env.step(td)["next"]

    rate, info = time_rate(step, batch, opts)
    if not autoreset:
        return record("env_steps_per_s", batch, rate, "env-steps/s", opts, entities=env.num_entities, **info)
    resets = float(torch.as_tensor(state["resets"]).sum())
    return record("env_steps_autoreset_per_s", batch, rate, "env-steps/s", opts, entities=env.num_entities,
                  **info, reset_fraction=resets / (state["k"] * batch))


def run_sim(opts: BenchOptions) -> list[dict]:
    """The ``sim`` section: RVO2 itself, then ORCA (as a ratio to it) and env throughput for each batch
    size, each unless the section's share of ``--budget`` is spent."""
    rvo2 = budgeted(opts, "sim", "RVO2", functools.partial(bench_rvo2, opts))
    if rvo2 is None:
        return []
    records = [rvo2]
    if "missing" in rvo2:
        progress("sim", f"RVO2 not timed: {rvo2['missing']}")
    else:
        progress("sim", f"RVO2 (pyrvo, one core): {rvo2['value']:.3g} agent-steps/s")
    for batch in opts.section_batches("sim"):
        for label, kernel, compile in orca_variants(opts):
            rec = budgeted(opts, "sim", f"{label} B={batch}",
                           functools.partial(bench_orca, batch, opts, kernel, compile, rvo2=rvo2["value"]))
            if rec is None:
                return records
            records.append(rec)
            progress("sim", f"{label} B={batch}: {rec['value']:.3g} agent-steps/s")
        for autoreset, label in ((False, "env.step"), (True, "env.step_and_maybe_reset")):
            rec = budgeted(opts, "sim", f"{label} B={batch}",
                           functools.partial(bench_env_step, batch, opts, autoreset=autoreset))
            if rec is None:
                return records
            records.append(rec)
            progress("sim", f"{label} B={batch}: {rec['value']:.3g} env-steps/s")
    return records
