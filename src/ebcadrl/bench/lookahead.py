"""``bench lookahead``: ``OneStepLookahead`` decisions/s with the paper-size network, its GFLOP/s and a
plain ``torch.mm`` roof over the same layer shapes (``bench.roof``)."""

from __future__ import annotations

import statistics
import time
from functools import partial

import torch

from ebcadrl.bench.budget import budgeted
from ebcadrl.bench.options import PRECISIONS, BenchOptions
from ebcadrl.bench.roof import matmul_roof, sarl_flops, sarl_layer_shapes
from ebcadrl.bench.timing import progress, record, sync, time_rates
from ebcadrl.config import Config
from ebcadrl.models.compiled import FrozenValueNetwork
from ebcadrl.models.kernels.sarl_amx import amx_unavailable
from ebcadrl.models.sarl import SARL
from ebcadrl.runtime import bfloat16_unsupported
from ebcadrl.training.builders import make_env, make_lookahead, make_value_network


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
    kernel in bfloat16), each unless the section's share of ``--budget`` is spent."""
    records = []
    for precision, compiled, kernel in lookahead_variants(opts.compile, opts.device):
        for batch in opts.section_batches("lookahead"):
            label = f"{precision}{f' {kernel}' if compiled else ''}"
            recs = budgeted(opts, "lookahead", f"{label} B={batch}",
                            partial(bench_lookahead, batch, precision, opts, compiled, kernel))
            if recs is None:
                return records
            progress("lookahead", f"{label} B={batch}: {recs[0]['value']:.3g} decisions/s, "
                     f"{recs[1]['value']:.3g} GFLOP/s (mm roof {recs[2]['value']:.3g})")
            records += recs
    return records
