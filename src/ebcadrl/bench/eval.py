"""``bench eval``: env-steps/s of greedy evaluation on the test split."""

from __future__ import annotations

import itertools
import time
from functools import partial

from ebcadrl.bench.budget import budgeted
from ebcadrl.bench.options import BenchOptions
from ebcadrl.bench.timing import progress, record, sync
from ebcadrl.config import Config
from ebcadrl.models.compiled import FrozenValueNetwork
from ebcadrl.training.builders import discount_of, make_env, make_lookahead, make_value_network
from ebcadrl.training.episodes import evaluate_policy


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
    """The ``eval`` section: one evaluation per entry of ``eval_envs``, each unless the section's share
    of ``--budget`` is spent."""
    records = []
    for num_envs, compiled in itertools.product(opts.eval_envs, (False, True) if opts.compile else (False,)):
        episodes = num_envs * opts.eval_rounds
        label = f"{opts.precision}{' compiled' if compiled else ''}"
        progress("eval", f"B={num_envs}: {episodes} test episodes ({label}) ...")
        rec = budgeted(opts, "eval", f"B={num_envs} ({label})", partial(bench_eval, num_envs, opts, compiled))
        if rec is None:
            return records
        progress("eval", f"B={num_envs}: {rec['value']:.3g} env-steps/s ({rec['seconds']:.1f} s, "
                         f"SR {rec['SR']:.3f})")
        records.append(rec)
    return records
