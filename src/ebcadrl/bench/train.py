"""``bench train``: SGD updates/s on a full replay buffer and env-steps/s of the real training loop,
at a fixed ε or along the ε schedule, plus the whole run's rate integrated over it."""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import torch

from ebcadrl.bench.budget import alarm, budgeted, seconds_left
from ebcadrl.bench.options import BenchOptions
from ebcadrl.bench.roof import matmul_roof, sarl_update_flops, sarl_update_shapes
from ebcadrl.bench.timing import progress, record, time_rate, time_rates
from ebcadrl.config import Config
from ebcadrl.models.sarl import SARL
from ebcadrl.training.builders import build_trainer

QUICK_UPDATES_PER_EPISODE = 10  # --quick's training loop (the paper's 100 under the defaults)


class _BudgetReached(Exception):
    """Raised by ``_BudgetProbe`` to end ``Trainer.reinforcement`` once its time budget is spent."""


class _DeadlinePassed(Exception):
    """Raised when the training loop overran its window by far (a guard: it stopped reporting)."""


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


def train_config(opts: BenchOptions, num_envs: int) -> Config:
    """The EB-CADRL training config (the paper's network, reward, batch 100, 100 updates per finished
    episode, ``QUICK_UPDATES_PER_EPISODE`` under ``--quick``, store-time labels) with ``num_envs``
    training envs, acting in ``opts.precision`` and updating in ``opts.update_precision`` (both
    compiled with ``opts.compile``), a tiny imitation phase (one demonstration per env, one epoch; no
    fitting when ``opts.weights`` gives the network's start), no logger, logging after every finished
    episode, and validation/checkpoints pushed out of reach.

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
    if opts.quick:  # a smoke run: the paper's 100 updates per episode are most of a quick loop's time
        cfg.algo.updates_per_episode = QUICK_UPDATES_PER_EPISODE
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


def bench_updates(trainer, opts: BenchOptions) -> list[dict]:
    """SGD updates/s of ``Trainer._update`` (sample a batch, V-learning loss, backward, SGD step,
    target-updater step) at the configured batch size on a filled replay buffer; for the SARL-type
    networks also the update's achieved GFLOP/s (``roof.sarl_update_flops`` per update) against the
    ``torch.mm`` roof of its own forward and backward products in ``algo.precision``, timed in repeats
    alternating with the updates' (``roof_fraction``: the median over those rounds of each round's
    fraction)."""
    held = fill_replay(trainer, opts.replay_fill)
    a, net = trainer.cfg.algo, trainer.value_network
    common = {"compiled": a.compile, "replay_size": held, "labels": a.labels}
    if not isinstance(net, SARL):
        rate, info = time_rate(trainer._update, 1, opts)
        return [record("updates_per_s", a.batch_size, rate, "updates/s", opts, a.precision, **common, **info)]
    entities = trainer.train_env.num_entities
    target_states = a.batch_size if a.labels == "sample" else 0
    _, flops = sarl_update_flops(net, a.batch_size, entities, target_states)
    roof_run, roof_flops = matmul_roof(sarl_update_shapes(net, a.batch_size, entities, target_states),
                                       getattr(torch, a.precision), opts.device)
    (rate, info), (roof_rate, roof_info) = time_rates([(trainer._update, 1), (roof_run, 1)], opts)
    fraction = statistics.median(flops * u / (roof_flops * r)
                                 for u, r in zip(info.pop("rates"), roof_info["rates"], strict=True))
    roof = roof_flops * roof_rate / 1e9
    return [
        record("updates_per_s", a.batch_size, rate, "updates/s", opts, a.precision, **common, **info),
        record("update_gflops", a.batch_size, flops * rate / 1e9, "GFLOP/s", opts, a.precision,
               compiled=a.compile, flops_per_update=flops, entities=entities, roof_gflops=roof,
               roof_fraction=fraction),
        record("update_matmul_roof_gflops", a.batch_size, roof, "GFLOP/s", opts, a.precision,
               compiled=a.compile, spread=roof_info["spread"]),
    ]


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
        with alarm(limit, _DeadlinePassed):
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
                  run_hours=total_s / 3600, weights=loops[0]["weights"],
                  updates_per_episode=loops[0]["updates_per_episode"])


def run_train(opts: BenchOptions) -> list[dict]:
    """The ``train`` section: one trainer per entry of ``train_envs`` (largest first) and exploration
    rate (``--epsilon``, or the ``--schedule`` points, each with a whole-run record); updates/s are
    measured on the first one. Under ``--budget`` each training-loop window is shortened to half of
    the section's time left per loop still to run (the other half builds the trainer, imitates and
    waits for the window to open), and a loop is skipped or stopped once the section's share is spent."""
    records = []
    epsilons = (schedule_epsilons(Config(), opts.schedule) if opts.schedule >= 2 else [opts.epsilon])
    runs = [(num_envs, epsilon) for num_envs in sorted(opts.train_envs, reverse=True) for epsilon in epsilons]
    loops: list[dict] = []
    for k, (num_envs, epsilon) in enumerate(runs):
        window = min(opts.train_seconds, seconds_left(opts) / (len(runs) - k) / 2)
        if 0 < window < opts.train_seconds:
            progress("train", f"B={num_envs}: window {window:.0f} s instead of {opts.train_seconds:g} s, "
                              "to fit --budget")
        loop_opts = replace(opts, epsilon=epsilon, train_seconds=max(window, 1.0))
        updates: list[dict] = []
        loop = budgeted(opts, "train", f"the training loop B={num_envs}",
                        partial(_train_once, loop_opts, num_envs, updates if k == 0 else None))
        records += updates  # measured before the loop starts: kept when the loop is stopped
        if loop is None:
            break
        loops.append(loop)
        if epsilon == epsilons[-1]:  # this B's last point
            records += loops
            if opts.schedule >= 2:
                rec = whole_run_record(loops, Config(), opts)  # the paper's schedule and episodes
                progress("train", f"B={num_envs}: whole run, {rec['value']:.3g} env-steps/s "
                                  f"({rec['run_hours']:.1f} h of acting + updating, "
                                  f"{rec['episodes']} episodes)")
                records.append(rec)
            loops = []
    return records + loops


def _train_once(opts: BenchOptions, num_envs: int, updates: list[dict] | None) -> dict:
    """Build a trainer and imitate; measure its updates into ``updates`` (unless None: then only fill
    its replay) as soon as they are measured, and return its training-loop record."""
    with tempfile.TemporaryDirectory(prefix="ebcadrl-bench-") as run_dir:
        trainer = build_trainer(train_config(opts, num_envs), Path(run_dir))
        t0 = time.perf_counter()
        trainer.imitation()
        imitation_s = time.perf_counter() - t0
        progress("train", f"B={num_envs}: imitation ({num_envs} episodes, "
                          f"{trainer.cfg.algo.il_epochs} epoch): {imitation_s:.1f} s")
        if updates is not None:
            updates += bench_updates(trainer, opts)
            roof = (f", {updates[1]['value']:.3g} GFLOP/s, {updates[1]['roof_fraction']:.0%} of its mm roof "
                    f"{updates[2]['value']:.3g}" if len(updates) > 1 else "")
            progress("train", f"updates (batch {updates[0]['batch']}): {updates[0]['value']:.3g} updates/s"
                     f"{roof} (replay {updates[0]['replay_size']})")
        else:
            fill_replay(trainer, opts.replay_fill)
        eps = "the schedule's start" if opts.epsilon is None else f"ε {opts.epsilon:.3g}"
        progress("train", f"B={num_envs}: training loop at {eps}, ~{opts.train_seconds:.0f} s of acting + "
                          "updating")
        rec = bench_training_loop(trainer, opts, imitation_s)
        progress("train", f"B={num_envs}: {rec['value']:.3g} env-steps/s (acting {rec['acting_s']:.1f} "
                          f"s, updating {rec['updating_s']:.1f} s, {rec['episodes']} episodes of "
                          f"{rec['steps_per_episode']:.0f} steps)")
        del trainer
    return rec
