"""``python -m ebcadrl.bench [sim|lookahead|train|eval|all]``: throughput of the pipeline (DESIGN §9).

Sections (each prints a table and adds records to ``--json``):

* ``sim``: RVO2 itself (``pyrvo``, the ``bench`` extra; one core) on the same scene, ORCA agent-steps/s
  (``orca_bench.benchmark_orca``) as a ratio to it, and
  ``CrowdNavEnv`` env-steps/s with random actions (the step includes the oracle preview, i.e. the next
  ORCA solve), without resets and with the collector's ``step_and_maybe_reset``.
* ``lookahead``: ``OneStepLookahead`` decisions/s with the paper-size EB-CADRL network in float32 and
  bfloat16 autocast, the network's achieved GFLOP/s inside it, and a plain ``torch.mm`` roof over the
  same layer shapes and row counts, timed alternately with the lookahead.
* ``train``: SGD updates/s on a full replay buffer (``Trainer._update``), and env-steps/s of the real
  training loop (``Trainer.reinforcement``) over a fixed time budget, acting in ``--precision`` and
  updating in ``--update-precision``, from ``--weights`` (e.g. the authors' network) or a random start.
* ``eval``: env-steps/s of greedy evaluation (``evaluate_policy``) on the test split.

``--compile`` adds the compiled variants (ORCA, ``policy.compile``: the frozen network through Inductor
and, in bfloat16 on a CPU with AMX, through the fused AMX kernel) beside the eager ones and makes the
train section's updates and acting compiled (``algo.compile``, ``policy.compile``).

Every record is ``{"name", "batch", "value", "unit", "device", "precision", ...extras}``; ``vs_b1`` is
the value divided by the B = 1 (serial) value of the same measurement when that was run too. Rates are
the median of ``repeats`` timed runs, each lasting about ``target_s`` seconds after warm-up.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import json
import math
import signal
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from ebcadrl.config import Config
from ebcadrl.models.compiled import FrozenValueNetwork
from ebcadrl.models.features import state_chunks
from ebcadrl.models.kernels.sarl_amx import amx_unavailable
from ebcadrl.models.sarl import SARL
from ebcadrl.runtime import bfloat16_unsupported, choose_precision, tune_allocator
from ebcadrl.sim.orca_bench import benchmark_orca, benchmark_rvo2, rvo2_unavailable
from ebcadrl.training.builders import build_trainer, discount_of, make_env, make_lookahead, make_value_network
from ebcadrl.training.checkpoint import write_text_atomic
from ebcadrl.training.evaluation import evaluate_policy

SECTIONS = ("sim", "lookahead", "train", "eval")
PRECISIONS = ("float32", "bfloat16")
ORCA_BENCH_AGENTS = 27  # agents per environment of orca_bench.default_scene (24 moving + 3 static)
DEFAULT_BATCHES = {"sim": (1, 16, 256, 1024), "lookahead": (1, 16, 256)}
QUICK_BATCHES = {"sim": (1, 16), "lookahead": (1, 4)}


@dataclass
class BenchOptions:
    """Run-wide settings (see ``build_parser`` for their meaning and defaults)."""

    device: torch.device
    threads: int
    quick: bool
    batches: tuple[int, ...] | None  # None: each section's default
    target_s: float  # seconds per timed repeat
    repeats: int
    warmup: int  # untimed calls before calibration
    precision: str  # acting precision of the train and eval sections
    update_precision: str  # precision of the SGD updates in the train section (algo.precision)
    train_envs: tuple[int, ...]
    train_seconds: float  # RL budget per entry of train_envs
    replay_fill: int  # transitions in the replay buffer while timing updates
    eval_envs: tuple[int, ...]
    eval_rounds: int  # episodes per env row in eval
    weights: str | None  # value-network checkpoint of the train and eval sections (None: random init)
    epsilon: float | None = None  # the training loop's fixed exploration rate (None: the schedule's start)
    schedule: int = 0  # train: ≥ 2 runs the loop at that many ε along the schedule (schedule_epsilons)
    compile: bool = False  # also time the compiled variants (ORCA, frozen network; train: updates, acting)

    def section_batches(self, section: str) -> tuple[int, ...]:
        """Batch sizes of ``section``: ``--batches`` or the section's (quick) default."""
        if self.batches is not None:
            return self.batches
        return (QUICK_BATCHES if self.quick else DEFAULT_BATCHES)[section]


# ----------------------------------------------------------------------------------------------- timing


def sync(device: torch.device) -> None:
    """Wait for queued kernels on CUDA (no-op on the CPU), so wall-clock timings are complete."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def progress(section: str, text: str) -> None:
    """One progress line on stderr (the tables go to stdout)."""
    print(f"[{section}] {text}", file=sys.stderr, flush=True)


def time_rates(fns: Sequence[tuple[Callable[[], object], float]], opts: BenchOptions,
               before_repeats: Callable[[], None] | None = None) -> list[tuple[float, dict]]:
    """Median rates of several ``(fn, units_per_call)`` in units/s, their timed repeats interleaved
    (fn 0, fn 1, …, fn 0, fn 1, …) so that a slow phase of a busy machine hits all of them alike.

    Per fn: ``opts.warmup`` untimed calls and one timed calibration call that fixes the number of calls
    per repeat (enough to last ``opts.target_s`` seconds, at least one); then ``before_repeats()`` (when
    given: e.g. to zero counters that should cover the timed calls only) and ``opts.repeats`` rounds of
    one timed repeat per fn. Returns per fn its median rate and ``{"calls", "repeats", "seconds",
    "spread", "rates"}`` (seconds: all its timed repeats together; spread: (max − min) / median of the
    repeats' rates; rates: the repeats' rates in order, round k of every fn timed back to back).
    """
    device = opts.device
    calls = []
    for fn, _ in fns:
        for _ in range(opts.warmup):
            fn()
        sync(device)
        t0 = time.perf_counter()
        fn()
        sync(device)
        once = time.perf_counter() - t0
        calls.append(max(1, math.ceil(opts.target_s / max(once, 1e-9))))
    if before_repeats is not None:
        before_repeats()
    rates: list[list[float]] = [[] for _ in fns]
    totals = [0.0] * len(fns)
    for _ in range(opts.repeats):
        for k, (fn, units_per_call) in enumerate(fns):
            sync(device)
            t0 = time.perf_counter()
            for _ in range(calls[k]):
                fn()
            sync(device)
            elapsed = time.perf_counter() - t0
            totals[k] += elapsed
            rates[k].append(units_per_call * calls[k] / elapsed)
    out = []
    for k in range(len(fns)):
        median = statistics.median(rates[k])
        out.append((median, {"calls": calls[k], "repeats": opts.repeats, "seconds": totals[k],
                             "spread": (max(rates[k]) - min(rates[k])) / median, "rates": rates[k]}))
    return out


def time_rate(fn: Callable[[], object], units_per_call: float, opts: BenchOptions,
              before_repeats: Callable[[], None] | None = None) -> tuple[float, dict]:
    """``time_rates`` of one ``fn``: its median rate and ``{"calls", "repeats", "seconds", "spread"}``."""
    rate, info = time_rates([(fn, units_per_call)], opts, before_repeats)[0]
    del info["rates"]
    return rate, info


def record(name: str, batch: int, value: float, unit: str, opts: BenchOptions, precision: str = "float32",
           **extra: object) -> dict:
    """One JSON record; ``extra`` holds measurement-specific fields."""
    return {"name": name, "batch": int(batch), "value": float(value), "unit": unit,
            "device": opts.device.type, "precision": precision, "threads": opts.threads, **extra}


# ------------------------------------------------------------------------------------------------- sim


def bench_rvo2(opts: BenchOptions) -> dict:
    """RVO2 itself (``benchmark_rvo2``: ``pyrvo``, one core, ``doStep`` only) on the same 27-entity
    scene, in this run: the baseline the ORCA records are a ratio to. Without ``pyrvo`` the record
    holds no value and says why (``missing``)."""
    why = rvo2_unavailable()
    if why is not None:
        return {"name": "rvo2_agent_steps_per_s", "batch": 16, "value": float("nan"), "unit": "agent-steps/s",
                "device": "cpu", "precision": "float64", "threads": 1, "missing": why}
    calib = benchmark_rvo2(steps=1, warmup=max(opts.warmup, 1))
    steps = max(1, math.ceil(opts.target_s * calib["value"] / (16 * ORCA_BENCH_AGENTS)))
    rates = [benchmark_rvo2(steps=steps, warmup=0)["value"] for _ in range(opts.repeats)]
    median = statistics.median(rates)
    return record("rvo2_agent_steps_per_s", 16, median, "agent-steps/s", opts, precision="float64",
                  calls=steps, repeats=opts.repeats, spread=(max(rates) - min(rates)) / median,
                  threads_used=1)


def bench_orca(batch: int, opts: BenchOptions, compile: bool = False, rvo2: float = math.nan) -> dict:
    """ORCA agent-steps/s (one agent-step: one of the 27 entities advanced by one 0.25 s step) of
    ``benchmark_orca`` on its default scene; the run length is calibrated like ``time_rate``.
    ``compile``: with the compiled step (``orca_velocities(compile=True)``); ``rvo2``: RVO2's
    agent-steps/s measured in this run (``vs_rvo2`` is the ratio; NaN when it was not measured)."""
    device = str(opts.device)
    warm = max(opts.warmup, 1)
    run = functools.partial(benchmark_orca, (batch,), device=device, threads=None, warmup=warm,
                            compile=compile)
    calib = run(steps=1)[0]
    per_step_s = batch * ORCA_BENCH_AGENTS / calib["value"]
    steps = max(1, math.ceil(opts.target_s / per_step_s))
    rates = [run(steps=steps)[0]["value"] for _ in range(opts.repeats)]
    median = statistics.median(rates)
    return record("orca_agent_steps_per_s", batch, median, "agent-steps/s", opts, calls=steps,
                  compiled=compile, repeats=opts.repeats, spread=(max(rates) - min(rates)) / median,
                  rvo2=rvo2, vs_rvo2=median / rvo2)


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
    size."""
    rvo2 = bench_rvo2(opts)
    records = [rvo2]
    if "missing" in rvo2:
        progress("sim", f"RVO2 not timed: {rvo2['missing']}")
    else:
        progress("sim", f"RVO2 (pyrvo, one core): {rvo2['value']:.3g} agent-steps/s")
    for batch in opts.section_batches("sim"):
        for compile in (False, True) if opts.compile else (False,):
            records.append(bench_orca(batch, opts, compile, rvo2=rvo2["value"]))
            label = "orca (compiled)" if compile else "orca"
            progress("sim", f"{label} B={batch}: {records[-1]['value']:.3g} agent-steps/s")
        for autoreset, label in ((False, "env.step"), (True, "env.step_and_maybe_reset")):
            records.append(bench_env_step(batch, opts, autoreset=autoreset))
            progress("sim", f"{label} B={batch}: {records[-1]['value']:.3g} env-steps/s")
    return records


# ------------------------------------------------------------------------------------------- lookahead


def sarl_layer_shapes(net: SARL, states: int, entities: int) -> list[tuple[int, int, int]]:
    """The matrix products of ``net`` on ``states`` joint states of ``entities`` slots, as
    ``(rows, in, out)`` triples in the order the forward pass runs them, chunked as ``SARL.forward``
    chunks its input (``chunk_rows`` entity rows per chunk, whole joint states).

    Per chunk of ``e`` states (``e·N`` entity rows): φ_g (mlp1), ψ_α's first layer on g_i and (with the
    global state) once per state on g_m, ψ_α's other layers, ψ_h (mlp2) but its last layer, which
    runs once per state on the attention-weighted sum; then f_v (mlp3) once on all states. Absent
    entity slots are computed like present ones, so they count.
    """
    chunks = [c.stop - c.start for c in state_chunks(states, net.chunk_rows, entities)]
    g_dim = net.mlp1[-1].out_features
    a0 = net.attention[0]
    shapes: list[tuple[int, int, int]] = []
    for e in chunks:
        rows = e * entities
        shapes += [(rows, layer.in_features, layer.out_features) for layer in net.mlp1]
        shapes.append((rows, g_dim, a0.out_features))
        if net.with_global_state:
            shapes.append((e, g_dim, a0.out_features))
        shapes += [(rows, layer.in_features, layer.out_features) for layer in net.attention[1:]]
        shapes += [(rows, layer.in_features, layer.out_features) for layer in net.mlp2[:-1]]
        shapes.append((e, net.mlp2[-1].in_features, net.mlp2[-1].out_features))
    shapes += [(states, layer.in_features, layer.out_features) for layer in net.mlp3]
    return shapes


def sarl_flops(net: SARL, states: int, entities: int) -> tuple[int, int]:
    """FLOPs of ``net`` on ``states`` joint states of ``entities`` slots: ``(matmul, total)``.

    matmul: 2·in·out per row of every Linear (``sarl_layer_shapes``). total adds the pooling products:
    the masked mean of g_i (2·N·G per state, with the global state) and the attention-weighted sum of
    ψ_h's last hidden layer (2·N·H per state). Biases, ReLUs, the softmax and the feature construction
    are not counted. For EB-CADRL (17 → …, paper widths) and N = 27 that is 10.39 + 0.022 MFLOP per
    joint state.
    """
    matmul = sum(2 * r * i * o for r, i, o in sarl_layer_shapes(net, states, entities))
    g_dim, c_dim = net.mlp1[-1].out_features, net.mlp2[-1].in_features
    pooling = 2 * entities * c_dim + (2 * entities * g_dim if net.with_global_state else 0)
    return matmul, matmul + states * pooling


def matmul_roof(shapes: Sequence[tuple[int, int, int]], dtype: torch.dtype,
                device: torch.device) -> tuple[Callable[[], None], int]:
    """Plain ``torch.mm`` over ``shapes`` (``(rows, in, out)``, run in order) in ``dtype`` on random
    inputs: what the same matrix products achieve without the network around them. Returns the
    function that runs them once (under inference mode) and its FLOPs."""
    gen = torch.Generator().manual_seed(0)
    xs = {(r, i): torch.randn(r, i, generator=gen).to(device, dtype) for r, i, _ in shapes}
    ws = {(i, o): (torch.randn(i, o, generator=gen) / math.sqrt(i)).to(device, dtype)
          for _, i, o in shapes}

    def run() -> None:
        with torch.inference_mode():
            for r, i, o in shapes:
                torch.mm(xs[(r, i)], ws[(i, o)])

    return run, sum(2 * r * i * o for r, i, o in shapes)


class ForwardTimer:
    """Wall time spent inside ``module.forward`` (forward pre-/post-hooks; synchronised on CUDA), to
    split a measurement into the module's share and the rest. ``remove()`` detaches the hooks."""

    def __init__(self, module: torch.nn.Module, device: torch.device) -> None:
        self.device, self.seconds, self.calls, self._t0 = device, 0.0, 0, 0.0
        self._handles = [module.register_forward_pre_hook(self._start),
                         module.register_forward_hook(self._stop)]

    def zero(self) -> None:
        """Forget what was timed so far."""
        self.seconds, self.calls = 0.0, 0

    def _start(self, module, args) -> None:
        sync(self.device)
        self._t0 = time.perf_counter()

    def _stop(self, module, args, output) -> None:
        sync(self.device)
        self.seconds += time.perf_counter() - self._t0
        self.calls += 1

    def remove(self) -> None:
        for handle in self._handles:
            handle.remove()


def bench_lookahead(batch: int, precision: str, opts: BenchOptions, compiled: bool = False,
                    kernel: str = "inductor") -> list[dict]:
    """Decisions/s of ``OneStepLookahead`` (one decision: one env's action chosen among the 81) with
    the paper-size EB-CADRL network on ``batch`` default scenes; the network's FLOP rate over the whole
    decision (network FLOPs per decision × decisions/s) and inside its own forward calls; the share of
    the decision time spent in the network (the rest: candidate moves, reward scoring, features); and
    the ``torch.mm`` roof of the network's layer shapes in ``precision``, timed in repeats alternating
    with the lookahead's; ``roof_fraction`` is the median over those rounds of each round's fraction.
    ``compiled``: act with the frozen compiled copy of ``policy.compile`` (``FrozenValueNetwork``)
    instead of eager autocast, run by ``kernel`` (``inductor`` or, bfloat16 only, ``amx``)."""
    cfg = Config()
    cfg.policy.precision = precision
    env = make_env(cfg, split="train", num_envs=batch, device=opts.device)
    net = make_value_network(cfg, opts.device).eval()
    if not isinstance(net, SARL):
        raise TypeError(f"the lookahead bench expects the SARL/EB-CADRL network, got {type(net).__name__}")
    acting = FrozenValueNetwork(net, precision, kernel=kernel) if compiled else net
    lookahead = make_lookahead(cfg, acting, env)
    td = env.reset()
    actions, entities = env.actions.shape[0], env.num_entities

    timer, wall = ForwardTimer(acting, opts.device), [0.0]

    def decide() -> None:
        t0 = time.perf_counter()
        lookahead(td)
        sync(opts.device)
        wall[0] += time.perf_counter() - t0

    def zero() -> None:  # the network's share and FLOP rate cover the timed repeats only
        timer.zero()
        wall[0] = 0.0

    states = batch * actions
    matmul_flops, total_flops = sarl_flops(net, states, entities)
    per_decision = total_flops / batch
    roof_run, roof_flops = matmul_roof(sarl_layer_shapes(net, states, entities), getattr(torch, precision),
                                       opts.device)
    try:  # the roof's repeats alternate with the lookahead's: both see the same machine
        (decisions_per_s, info), (roof_calls_per_s, roof_info) = time_rates(
            [(decide, batch), (roof_run, 1)], opts, before_repeats=zero)
    finally:
        timer.remove()
    achieved = per_decision * decisions_per_s / 1e9
    roof = roof_flops * roof_calls_per_s / 1e9
    # the fraction of each round (lookahead repeat, roof repeat right after it), median over the rounds
    fraction = statistics.median(per_decision * d / (roof_flops * r)
                                 for d, r in zip(info.pop("rates"), roof_info["rates"], strict=True))
    shape = {"actions": actions, "entities": entities, "compiled": compiled}
    if compiled:
        shape["kernel"] = kernel
    return [
        record("lookahead_decisions_per_s", batch, decisions_per_s, "decisions/s", opts, precision,
               **shape, **info, network_share=timer.seconds / wall[0]),
        record("lookahead_gflops", batch, achieved, "GFLOP/s", opts, precision, **shape,
               flops_per_decision=per_decision, matmul_flops_per_decision=matmul_flops / batch,
               network_gflops=total_flops * timer.calls / timer.seconds / 1e9, roof_gflops=roof,
               roof_fraction=fraction),
        record("matmul_roof_gflops", batch, roof, "GFLOP/s", opts, precision, **shape,
               spread=roof_info["spread"]),
    ]


def lookahead_variants(compile: bool, device: torch.device) -> list[tuple[str, bool, str]]:
    """``(precision, compiled, kernel)`` of the lookahead section: eager float32 and bfloat16; with
    ``compile`` also both through Inductor, and on a CPU with AMX bfloat16 through the AMX kernel.
    Where ``device`` only emulates bfloat16 (many times slower) the bfloat16 variants are skipped,
    with the reason printed."""
    precisions = PRECISIONS
    if (why := bfloat16_unsupported(device)) is not None:
        precisions = ("float32",)
        progress("lookahead", f"no bfloat16 variants: {why}")
    variants = [(p, False, "eager") for p in precisions]
    if compile:
        variants += [(p, True, "inductor") for p in precisions]
        reason = "it runs on the CPU only" if device.type != "cpu" else why or amx_unavailable()
        if reason is None:
            variants.append(("bfloat16", True, "amx"))
        else:
            progress("lookahead", f"no AMX kernel variant: {reason}")
    return variants


def run_lookahead(opts: BenchOptions) -> list[dict]:
    """The ``lookahead`` section: each batch size in float32 and bfloat16 autocast (and, with
    ``--compile``, with the frozen network through Inductor in each precision and through the AMX
    kernel in bfloat16)."""
    records = []
    for precision, compiled, kernel in lookahead_variants(opts.compile, opts.device):
        for batch in opts.section_batches("lookahead"):
            recs = bench_lookahead(batch, precision, opts, compiled, kernel)
            label = f"{precision}{f' {kernel}' if compiled else ''}"
            progress("lookahead", f"{label} B={batch}: {recs[0]['value']:.3g} decisions/s, "
                     f"{recs[1]['value']:.3g} GFLOP/s (mm roof {recs[2]['value']:.3g})")
            records += recs
    return records


# ----------------------------------------------------------------------------------------------- train


class _BudgetReached(Exception):
    """Raised by ``_BudgetProbe`` to end ``Trainer.reinforcement`` once its time budget is spent."""


class _DeadlinePassed(Exception):
    """Raised by ``_deadline`` when the training loop overran its budget by far."""


@dataclass
class _LoopPoint:
    """The training loop's cumulative figures at one of its reports."""

    acting_s: float
    updating_s: float
    env_steps: int
    episodes: int
    updates: int


class _BudgetProbe:
    """Stands in for the trainer's logger (it only needs ``log_metrics``). At each report of the
    training loop it reads the loop's cumulative ``perf/acting_s`` and ``perf/updating_s`` and the
    trainer's counters. The first report at which ``warmup_episodes`` episodes have finished starts
    the measured window; the first report ``budget_s`` seconds of acting + updating later ends it and
    stops the loop. With ``trainer.log_every_episodes = 1`` the loop reports after every collector batch
    in which an episode finished."""

    def __init__(self, counters, budget_s: float, warmup_episodes: int) -> None:
        self.counters, self.budget_s, self.warmup_episodes = counters, float(budget_s), int(warmup_episodes)
        self.start: _LoopPoint | None = None
        self.end: _LoopPoint | None = None

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        if "perf/acting_s" not in metrics:
            return
        c = self.counters
        point = _LoopPoint(metrics["perf/acting_s"], metrics["perf/updating_s"], c.env_steps, c.episodes,
                           c.updates)
        if self.start is None:
            if point.episodes >= self.warmup_episodes:
                self.start = point
            return
        self.end = point
        spent = (point.acting_s + point.updating_s) - (self.start.acting_s + self.start.updating_s)
        if spent >= self.budget_s:
            raise _BudgetReached


@contextlib.contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    """Raise ``_DeadlinePassed`` in the main thread after ``seconds`` of wall time (SIGALRM): a guard
    so that a training loop that stops reporting cannot run forever. A no-op off the main thread or
    where SIGALRM does not exist."""
    if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_alarm(signum, frame):
        raise _DeadlinePassed

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def train_config(opts: BenchOptions, num_envs: int) -> Config:
    """The EB-CADRL training config (the paper's network, reward, batch 100, 100 updates per finished
    episode, store-time labels) with ``num_envs`` training envs, acting in ``opts.precision`` and
    updating in ``opts.update_precision`` (both compiled with ``opts.compile``), a tiny imitation phase (one
    demonstration per env, one epoch; no fitting when ``opts.weights`` gives the network's start), no
    logger, logging after every finished episode, and validation/checkpoints pushed out of reach.

    The network's start sets the episodes' length and so the updates per env step: a network barely
    fitted for one epoch collides within a few steps; a trained one (the authors') walks to its goal in
    about 115 steps when greedy and lasts about 50 steps under the loop's starting ε of 0.5, as the
    paper's RL phase does after its 3000 demonstrations × 50 epochs. ``opts.epsilon`` fixes ε instead
    (e.g. 0.05, the schedule's end, where the paper's run spends its second 25,000 episodes)."""
    cfg = Config()
    cfg.env.num_envs = num_envs
    cfg.policy.precision = opts.precision
    cfg.algo.precision = opts.update_precision
    cfg.algo.compile = opts.compile
    cfg.policy.compile = opts.compile
    cfg.model.init_from = opts.weights
    cfg.algo.labels = "store"
    cfg.algo.il_episodes = num_envs
    cfg.algo.il_epochs = 0 if opts.weights else 1
    if opts.epsilon is not None:
        cfg.algo.eps_start = cfg.algo.eps_end = opts.epsilon
    cfg.algo.episodes = 10**9
    cfg.trainer.device = str(opts.device)
    cfg.trainer.threads = opts.threads
    cfg.trainer.progress = False
    cfg.trainer.val_every_episodes = cfg.trainer.checkpoint_every_episodes = 10**9
    cfg.trainer.val_episodes = cfg.trainer.test_episodes = cfg.trainer.eval_num_envs = 1
    cfg.trainer.log_every_episodes = 1  # perf/* after every batch with a finished episode
    cfg.logger.backend = "none"
    return cfg


def fill_replay(trainer, size: int) -> int:
    """Repeat the replay buffer's contents (the imitation transitions) until it holds ``size``
    transitions, or its capacity; returns the number held."""
    replay = trainer.replay
    size = min(size, trainer.cfg.algo.replay_capacity)
    data = replay.storage[: len(replay)].clone()
    while len(replay) < size:
        replay.extend(data[: size - len(replay)])
    return len(replay)


def bench_updates(trainer, opts: BenchOptions) -> dict:
    """SGD updates/s of ``Trainer._update`` (sample a batch, V-learning loss, backward, SGD step,
    target-updater step) at the configured batch size on a filled replay buffer."""
    held = fill_replay(trainer, opts.replay_fill)
    rate, info = time_rate(trainer._update, 1, opts)
    a = trainer.cfg.algo
    return record("updates_per_s", a.batch_size, rate, "updates/s", opts, a.precision, compiled=a.compile,
                  replay_size=held, labels=a.labels, **info)


def bench_training_loop(trainer, opts: BenchOptions, imitation_s: float) -> dict:
    """Env-steps/s of ``Trainer.reinforcement`` (ε-greedy lookahead acting, storing TD-labelled
    transitions, ``updates_per_episode`` updates per finished episode) over a window of about
    ``train_seconds`` of acting + updating, by the loop's own ``perf/*`` timers.

    The window opens once ``num_envs`` episodes have finished (one per env on average): before that
    only the shortest episodes (early collisions) have finished, and each brings its 100 updates, so
    the updates per env step would be overstated. The loop stops at the first report past the budget,
    so the window may last one collector batch (and that batch's updates) longer. ``steps_per_episode``
    is the window's env steps per finished episode."""
    cfg, c = trainer.cfg, trainer.counters
    probe = _BudgetProbe(c, opts.train_seconds, warmup_episodes=c.episodes + cfg.env.num_envs)
    trainer.logger = probe
    t0 = time.perf_counter()
    limit = 3 * opts.train_seconds + 900  # a guard only: the warm-up takes one episode length
    try:
        with _deadline(limit):
            trainer.reinforcement()
    except (_BudgetReached, _DeadlinePassed):
        pass
    wall = time.perf_counter() - t0
    start, end = probe.start, probe.end
    if start is None or end is None:
        raise RuntimeError(
            f"the training loop gave no measured window in {wall:.0f} s (Trainer.reinforcement logs "
            "perf/acting_s and perf/updating_s after batches with finished episodes: has its logging "
            "changed, or is the budget too short?)"
        )
    acting, updating = end.acting_s - start.acting_s, end.updating_s - start.updating_s
    steps, episodes = end.env_steps - start.env_steps, end.episodes - start.episodes
    return record("train_env_steps_per_s", cfg.env.num_envs, steps / (acting + updating), "env-steps/s",
                  opts, cfg.policy.precision, update_precision=cfg.algo.precision,
                  compiled=cfg.algo.compile, compiled_acting=cfg.policy.compile, acting_s=acting,
                  updating_s=updating, env_steps=steps,
                  episodes=episodes, steps_per_episode=steps / max(episodes, 1),
                  updates=end.updates - start.updates, warmup_episodes=start.episodes, wall_s=wall,
                  imitation_s=imitation_s, updates_per_episode=cfg.algo.updates_per_episode,
                  weights=opts.weights or "random", epsilon=float(trainer.egreedy.eps),
                  deadline_hit=wall >= limit)


def schedule_epsilons(cfg: Config, points: int) -> list[float]:
    """``points`` (≥ 2) exploration rates evenly spaced along the ε schedule's decay, from
    ``algo.eps_start`` at episode 0 to ``algo.eps_end`` at ``algo.eps_decay_episodes``."""
    a = cfg.algo
    return [a.eps_start + (a.eps_end - a.eps_start) * i / (points - 1) for i in range(points)]


def whole_run_record(loops: Sequence[dict], cfg: Config, opts: BenchOptions) -> dict:
    """Env-steps/s of a whole training run (``algo.episodes`` episodes; ε decays linearly over
    ``algo.eps_decay_episodes``, then stays at ``algo.eps_end``) from training-loop records measured at
    ``schedule_epsilons`` (in that order): the steps and the acting + updating seconds per episode are
    integrated over the decay by the trapezoid rule, and the episodes after it take the last point's.
    Validation, imitation and checkpoints are not counted."""
    a = cfg.algo
    steps = [r["env_steps"] / r["episodes"] for r in loops]
    seconds = [(r["acting_s"] + r["updating_s"]) / r["episodes"] for r in loops]
    decay = min(a.eps_decay_episodes, a.episodes)
    rest = a.episodes - decay

    def total(per_episode: list[float]) -> float:
        inner = sum(per_episode[1:-1]) + (per_episode[0] + per_episode[-1]) / 2
        return decay * inner / (len(per_episode) - 1) + rest * per_episode[-1]

    total_steps, total_s = total(steps), total(seconds)
    return record("train_run_env_steps_per_s", loops[0]["batch"], total_steps / total_s, "env-steps/s", opts,
                  loops[0]["precision"], update_precision=loops[0]["update_precision"],
                  compiled=loops[0]["compiled"], compiled_acting=loops[0]["compiled_acting"],
                  epsilons=[r["epsilon"] for r in loops], steps_per_episode_at=steps,
                  seconds_per_episode_at=seconds, episodes=a.episodes, decay_episodes=decay,
                  run_hours=total_s / 3600, weights=loops[0]["weights"])


def run_train(opts: BenchOptions) -> list[dict]:
    """The ``train`` section: one trainer per entry of ``train_envs`` (largest first) and exploration
    rate (``--epsilon``, or the ``--schedule`` points, each with a whole-run record); updates/s are
    measured on the first one."""
    records = []
    epsilons = (schedule_epsilons(Config(), opts.schedule) if opts.schedule >= 2 else [opts.epsilon])
    for k, num_envs in enumerate(sorted(opts.train_envs, reverse=True)):
        loops = []
        for j, epsilon in enumerate(epsilons):
            updates, loop = _train_once(replace(opts, epsilon=epsilon), num_envs, measure_updates=k == j == 0)
            records += [updates] if updates else []
            loops.append(loop)
        records += loops
        if opts.schedule >= 2:
            rec = whole_run_record(loops, Config(), opts)  # the paper's schedule and episodes
            progress("train", f"B={num_envs}: whole run, {rec['value']:.3g} env-steps/s "
                              f"({rec['run_hours']:.1f} h of acting + updating, {rec['episodes']} episodes)")
            records.append(rec)
    return records


def _train_once(opts: BenchOptions, num_envs: int, measure_updates: bool) -> tuple[dict | None, dict]:
    """Build a trainer and imitate; return its updates/s record (``measure_updates``; else None) and
    its training-loop record."""
    with tempfile.TemporaryDirectory(prefix="ebcadrl-bench-") as run_dir:
        trainer = build_trainer(train_config(opts, num_envs), Path(run_dir))
        t0 = time.perf_counter()
        trainer.imitation()
        imitation_s = time.perf_counter() - t0
        progress("train", f"B={num_envs}: imitation ({num_envs} episodes, "
                          f"{trainer.cfg.algo.il_epochs} epoch): {imitation_s:.1f} s")
        updates = None
        if measure_updates:
            updates = bench_updates(trainer, opts)
            progress("train", f"updates (batch {updates['batch']}): {updates['value']:.3g} updates/s "
                     f"(replay {updates['replay_size']})")
        else:
            fill_replay(trainer, opts.replay_fill)
        eps = "the schedule's start" if opts.epsilon is None else f"ε {opts.epsilon:.3g}"
        progress("train", f"B={num_envs}: training loop at {eps}, ~{opts.train_seconds:g} s of acting + "
                          "updating")
        rec = bench_training_loop(trainer, opts, imitation_s)
        progress("train", f"B={num_envs}: {rec['value']:.3g} env-steps/s (acting {rec['acting_s']:.1f} "
                          f"s, updating {rec['updating_s']:.1f} s, {rec['episodes']} episodes of "
                          f"{rec['steps_per_episode']:.0f} steps)")
        del trainer
    return updates, rec


# ------------------------------------------------------------------------------------------------ eval


def bench_eval(num_envs: int, opts: BenchOptions, compiled: bool = False) -> dict:
    """Env-steps/s of greedy evaluation (``evaluate_policy``: lookahead + env step + episode metrics)
    of the paper-size EB-CADRL network on the test split, ``num_envs × eval_rounds`` episodes on
    ``num_envs`` envs. Env-steps count every simulated row step, as ``evaluate_policy`` does.
    ``compiled``: as ``ebcadrl.evaluate policy.compile=true env.orca.compile=true`` runs it (the frozen
    compiled network, the compiled ORCA step), after one untimed round of ``num_envs`` episodes in which
    every graph gets compiled."""
    cfg = Config()
    cfg.policy.precision = opts.precision
    cfg.model.init_from = opts.weights
    cfg.env.orca.compile = compiled
    env = make_env(cfg, split="test", num_envs=num_envs, device=opts.device)
    net = make_value_network(cfg, opts.device).eval()
    acting = FrozenValueNetwork(net, opts.precision) if compiled else net
    kernel = {"kernel": acting.kernel} if compiled else {}
    lookahead = make_lookahead(cfg, acting, env)
    episodes = num_envs * opts.eval_rounds
    discount = discount_of(cfg)
    if compiled:  # an untimed round first: the graphs compile when first needed (LP3's stages mid-episode)
        evaluate_policy(env, lookahead, num_envs, discount=discount, progress=False)
    else:
        lookahead(env.reset())  # warm-up
    sync(opts.device)
    t0 = time.perf_counter()
    _, summary = evaluate_policy(env, lookahead, episodes, discount=discount, progress=False)
    sync(opts.device)
    elapsed = time.perf_counter() - t0
    return record("eval_env_steps_per_s", num_envs, summary["env_steps"] / elapsed, "env-steps/s", opts,
                  opts.precision, compiled=compiled, **kernel, episodes=episodes,
                  env_steps=summary["env_steps"],
                  seconds=elapsed, weights=opts.weights or "random", SR=summary["SR"])


def run_eval(opts: BenchOptions) -> list[dict]:
    """The ``eval`` section: one evaluation per entry of ``eval_envs``."""
    records = []
    for num_envs, compiled in itertools.product(opts.eval_envs, (False, True) if opts.compile else (False,)):
        episodes = num_envs * opts.eval_rounds
        label = f"{opts.precision}{' compiled' if compiled else ''}"
        progress("eval", f"B={num_envs}: {episodes} test episodes ({label}) ...")
        rec = bench_eval(num_envs, opts, compiled)
        progress("eval", f"B={num_envs}: {rec['value']:.3g} env-steps/s ({rec['seconds']:.1f} s, "
                         f"SR {rec['SR']:.3f})")
        records.append(rec)
    return records


RUNNERS = {"sim": run_sim, "lookahead": run_lookahead, "train": run_train, "eval": run_eval}


# ---------------------------------------------------------------------------------------------- output


def add_serial_ratios(records: list[dict]) -> None:
    """Set ``vs_b1`` = value / (value of the B = 1 record with the same name, precision and device)."""
    def key(r: dict) -> tuple:
        return r["name"], r["precision"], r["device"], r.get("compiled", False), r.get("kernel")

    serial = {key(r): r["value"] for r in records if r["batch"] == 1}
    for r in records:
        base = serial.get(key(r))
        if base:
            r["vs_b1"] = r["value"] / base


def _note(rec: dict) -> str:
    """The table's free-text column for the extras worth reading at a glance."""
    if rec["name"].startswith(("lookahead", "matmul", "eval")) and rec.get("compiled"):
        how = "the AMX kernel" if rec.get("kernel") == "amx" else "compiled"
        return f"{how}, frozen weights; " + _plain_note(rec)
    if rec["name"] in ("train_env_steps_per_s", "train_run_env_steps_per_s") and rec.get("compiled_acting"):
        return "compiled updates and acting; " + _plain_note(rec)
    if rec["name"] in ("updates_per_s", "train_env_steps_per_s", "train_run_env_steps_per_s") and rec.get(
            "compiled"):
        return "compiled updates; " + _plain_note(rec)
    return _plain_note(rec)


def _plain_note(rec: dict) -> str:
    if "missing" in rec:
        return f"not timed: {rec['missing']}"
    if rec["name"] == "rvo2_agent_steps_per_s":
        return "RVO2 itself (pyrvo): one core, doStep only"
    if "vs_rvo2" in rec:
        lines = ", compiled" if rec.get("compiled") else ""
        if math.isnan(rec["vs_rvo2"]):
            return f"RVO2 not timed in this run{lines}"
        return f"×{rec['vs_rvo2']:.2f} RVO2 (same run){lines}"
    if "roof_fraction" in rec:
        return f"{rec['roof_fraction']:.0%} of mm roof; {rec['network_gflops']:.3g} inside the network"
    if "network_share" in rec:
        return f"{rec['network_share']:.0%} of the time in the network"
    if "reset_fraction" in rec:
        return f"{rec['reset_fraction']:.1%} of rows reset per step"
    if "acting_s" in rec:
        return (f"acting {rec['acting_s']:.1f} s, updating {rec['updating_s']:.1f} s "
                f"({rec['update_precision']}), {rec['episodes']} episodes of {rec['steps_per_episode']:.0f} "
                f"steps at ε {rec['epsilon']:.2f}, {rec['updates']} updates, weights {rec['weights']}")
    if "run_hours" in rec:
        at = ", ".join(f"{e:.3g}" for e in rec["epsilons"])
        return (f"{rec['episodes']} episodes, {rec['run_hours']:.1f} h of acting + updating; measured at "
                f"ε {at}, weights {rec['weights']}")
    if "replay_size" in rec:
        return f"replay {rec['replay_size']}, labels={rec['labels']}"
    if "episodes" in rec:
        return f"{rec['episodes']} episodes in {rec['seconds']:.1f} s, weights {rec['weights']}"
    return ""


def format_table(title: str, records: Sequence[dict]) -> str:
    """A plain-text table of ``records``: name, B, precision, value, unit, speed-up over B = 1, note."""
    header = f"{'name':<28} {'B':>5} {'precision':<9} {'value':>10} {'unit':<14} {'×B=1':>7}  note"
    lines = [title, header, "-" * len(header)]
    for r in records:
        ratio = f"{r['vs_b1']:.2f}" if "vs_b1" in r else "—"
        lines.append(f"{r['name']:<28} {r['batch']:>5} {r['precision']:<9} {r['value']:>10.4g} "
                     f"{r['unit']:<14} {ratio:>7}  {_note(r)}")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------- CLI


def _int_list(text: str) -> tuple[int, ...]:
    """``"1,16,256"`` → ``(1, 16, 256)``; positive ints only."""
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m ebcadrl.bench",
        description="Throughput of the EB-CADRL pipeline (DESIGN §9): ORCA and env steps, lookahead "
                    "decisions, SGD updates, end-to-end training and evaluation env-steps, each beside "
                    "the B = 1 figure. Progress goes to stderr, tables to stdout.",
    )
    p.add_argument("section", nargs="?", default="all", choices=[*SECTIONS, "all"],
                   help="what to measure (default: all, in the order sim, lookahead, train, eval)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (CUDA when present)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write all records as a JSON list to OUT")
    p.add_argument("--batches", type=_int_list, metavar="B,...",
                   help="batch sizes for sim and lookahead (default sim 1,16,256,1024; lookahead 1,16,256)")
    p.add_argument("--quick", action="store_true",
                   help="short smoke run: small batches, ~0.05 s per measurement, one repeat")
    p.add_argument("--seconds", type=float, help="seconds per timed repeat (default 1, quick 0.05)")
    p.add_argument("--repeats", type=int, help="timed repeats per measurement, median reported (default 3)")
    p.add_argument("--precision", choices=("auto", *PRECISIONS), default="auto",
                   help="acting precision in train and eval (auto: bfloat16 where native, else float32; "
                        "lookahead measures both where bfloat16 is native)")
    p.add_argument("--update-precision", choices=("auto", *PRECISIONS), default="auto",
                   help="precision of the SGD updates in train (algo.precision; bfloat16 = autocast)")
    p.add_argument("--train-envs", type=_int_list, metavar="B,...",
                   help="training envs per training-loop run (default 64,1; quick 2)")
    p.add_argument("--train-seconds", type=float,
                   help="time budget of each training-loop run, acting + updating (default 120, quick 2): "
                        "each finished episode brings its 100 updates at once, so a steady rate needs a "
                        "window that many episodes finish in")
    p.add_argument("--replay-fill", type=int,
                   help="replay transitions while timing updates (default 100000 = capacity; quick 2000)")
    p.add_argument("--eval-envs", type=_int_list, metavar="B,...",
                   help="evaluation envs (default 1,100; quick 2)")
    p.add_argument("--compile", action="store_true",
                   help="also time the compiled variants: sim, ORCA with orca_velocities(compile=True); "
                        "lookahead and eval, policy.compile (the frozen compiled network, compiled "
                        "candidates; eval also compiles ORCA); train: the compiled updates and acting "
                        "(algo.compile, policy.compile: the live network compiled)")
    p.add_argument("--eval-rounds", type=int, default=1, help="test episodes per eval env (default 1)")
    p.add_argument("--weights", metavar="PATH",
                   help="value-network checkpoint (ours or the authors') for train and eval: the start of "
                        "the training loop (no imitation fit) and the evaluated policy; default random init")
    p.add_argument("--epsilon", type=float,
                   help="train: a fixed exploration rate for the training loop (default: the schedule, "
                        "which starts at algo.eps_start = 0.5); 0.05 is the schedule's end")
    p.add_argument("--schedule", type=int, default=0, metavar="N",
                   help="train: run the training loop at N (>= 2) exploration rates evenly spaced along "
                        "the schedule's decay (algo.eps_start to algo.eps_end) and add the whole run's "
                        "env-steps/s (train_run_env_steps_per_s), integrated over the schedule")
    p.add_argument("--append", action="store_true",
                   help="with --json: keep the records already in OUT and add these (e.g. a --threads 2 run)")
    return p


def resolve_bench_device(name: str) -> torch.device:
    """``auto`` → CUDA when present, else CPU; a CUDA device without CUDA is a ``ValueError``."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except RuntimeError:
        raise ValueError(f"--device {name}: expected cpu, cuda, cuda:N or auto") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {name}: CUDA is not available on this machine (torch "
                         f"{torch.__version__}, built {'with' if torch.version.cuda else 'without'} CUDA)")
    if device.type not in ("cpu", "cuda"):
        raise ValueError(f"--device {name}: expected cpu, cuda, cuda:N or auto")
    return device


def options_from_args(args: argparse.Namespace) -> BenchOptions:
    """``BenchOptions`` from the parsed command line, with the (quick) defaults filled in."""
    q = args.quick
    for flag, value in (("--threads", args.threads), ("--repeats", args.repeats),
                        ("--eval-rounds", args.eval_rounds), ("--replay-fill", args.replay_fill)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    for flag, value in (("--seconds", args.seconds), ("--train-seconds", args.train_seconds)):
        if value is not None and value <= 0:
            raise ValueError(f"{flag} must be positive, got {value}")
    if args.epsilon is not None and not 0.0 <= args.epsilon <= 1.0:
        raise ValueError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if args.schedule and (args.schedule < 2 or args.epsilon is not None):
        raise ValueError(f"--schedule must be >= 2 and without --epsilon, got {args.schedule}"
                         + (f" with --epsilon {args.epsilon}" if args.epsilon is not None else ""))
    device = resolve_bench_device(args.device)
    return BenchOptions(
        device=device,
        threads=args.threads,
        quick=q,
        batches=args.batches,
        target_s=args.seconds or (0.05 if q else 1.0),
        repeats=args.repeats or (1 if q else 3),
        warmup=1,
        precision=choose_precision("--precision", args.precision, device).chosen,
        update_precision=choose_precision("--update-precision", args.update_precision, device).chosen,
        train_envs=args.train_envs or ((2,) if q else (64, 1)),
        train_seconds=args.train_seconds or (2.0 if q else 120.0),
        replay_fill=args.replay_fill or (2000 if q else 100_000),
        eval_envs=args.eval_envs or ((2,) if q else (1, 100)),
        eval_rounds=args.eval_rounds,
        weights=args.weights,
        epsilon=args.epsilon,
        schedule=args.schedule,
        compile=args.compile,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the chosen sections, print their tables, write ``--json``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        opts = options_from_args(args)
    except ValueError as err:
        parser.error(str(err))
    old_threads = torch.get_num_threads()
    tune_allocator()  # as every entry point does (runtime.configure_torch)
    torch.set_num_threads(opts.threads)
    torch.manual_seed(0)
    sections = SECTIONS if args.section == "all" else (args.section,)
    device_name = torch.cuda.get_device_name(opts.device) if opts.device.type == "cuda" else "cpu"
    records: list[dict] = []
    kept: list[dict] = []
    if args.append and args.json is not None and args.json.is_file():
        kept = json.loads(args.json.read_text())
        if not isinstance(kept, list):
            parser.error(f"--append: {args.json} does not hold a JSON list of records")
    try:
        for section in sections:
            new = RUNNERS[section](opts)
            records += new
            add_serial_ratios(records)
            print(format_table(f"\n== {section} ({device_name}, {opts.threads} thread"
                               f"{'s' if opts.threads > 1 else ''}) ==", new), flush=True)
            if args.json is not None:  # after every section, so a long run keeps what it measured
                write_text_atomic(json.dumps(kept + records, indent=2, allow_nan=True), args.json)
    finally:
        torch.set_num_threads(old_threads)
    return 0


def cli() -> None:
    """The console script ``ebcadrl-bench`` (and ``python -m ebcadrl.bench``)."""
    sys.exit(main())


if __name__ == "__main__":
    cli()
