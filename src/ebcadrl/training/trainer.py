"""The training loop: imitation, then Parallel Deep V-learning with validation, checkpoints and resume.

``Trainer`` owns the built components (envs, networks, loss, optimizer, replay buffer, logger) and
the counters; ``ebcadrl.train`` builds them top to bottom and calls ``Trainer.run``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import HardUpdate, ValueEstimators
from torchrl.record.loggers import Logger
from tqdm.auto import tqdm

from ebcadrl.config import Config
from ebcadrl.metrics import EpisodeRecord, EpisodeTracker, summarize, write_episodes_csv
from ebcadrl.models.compiled import FrozenValueNetwork
from ebcadrl.objectives.v_learning import VLearningLoss, next_key
from ebcadrl.policy.lookahead import OneStepLookahead
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.training.checkpoint import (
    CheckpointError,
    load_checkpoint,
    remove_stale_temporaries,
    rng_state,
    save_atomic,
    set_rng_state,
    write_error,
    write_text_atomic,
)
from ebcadrl.training.episodes import evaluate_policy
from ebcadrl.training.faults import fault_point
from ebcadrl.training.imitation import collect_demonstrations, fit_value_network
from ebcadrl.training.inductor_passes import UnfuseAddmm
from ebcadrl.training.loggers import log_scalars
from ebcadrl.training.pending import PendingEpisodes
from ebcadrl.training.portable import pack_checkpoint, unpack_checkpoint
from ebcadrl.training.transitions import transitions_from_step
from ebcadrl.training.wandb_run import (
    BEST_EPISODE,
    BEST_WS,
    TABLE_SUFFIX,
    log_csv_table,
    log_episode_video,
    log_model,
    update_summary,
)
from ebcadrl.viz.drawing import render_frames
from ebcadrl.viz.episode import record_episode

log = logging.getLogger(__name__)
TABLE_KEYS = ("SR", "CR", "CR_adult", "CR_bicycle", "CR_child", "CR_obstacle", "Time", "WS")


@dataclass
class Counters:
    """Progress of a run; saved in every checkpoint."""

    il_done: bool = False
    episodes: int = 0  # finished RL episodes, all envs together
    updates: int = 0
    env_steps: int = 0
    best_ws: float = -math.inf
    best_episode: int = -1
    next_validation: int = 0
    next_checkpoint: int = 0
    wall_s: float = 0.0  # seconds of this run's wall time so far, over all its sessions (resumes)


class TrainingDiverged(RuntimeError):
    """A non-finite loss or non-finite weights: the run stops before it writes a checkpoint of them."""


def epsilon_at(episode: int, start: float, end: float, decay_episodes: int) -> float:
    """Linear ε schedule: ``start`` at episode 0 to ``end`` at ``decay_episodes``, then ``end``."""
    if decay_episodes <= 0:
        return end
    frac = min(max(episode / decay_episodes, 0.0), 1.0)
    return start + frac * (end - start)


class Trainer:
    """Runs one training job in ``run_dir`` (see the module docstring)."""

    def __init__(
        self,
        cfg: Config,
        *,
        run_dir: Path,
        train_env: Any,
        demo_env: CrowdNavEnv,
        val_env: CrowdNavEnv,
        test_env: CrowdNavEnv,
        value_network: nn.Module,
        lookahead: OneStepLookahead,
        egreedy: EGreedyModule,
        demonstrator: Any,
        loss: VLearningLoss,
        target_updater: HardUpdate,
        optimizer: torch.optim.Optimizer,
        replay: TensorDictReplayBuffer,
        logger: Logger | None,
        discount: float,
        device: torch.device,
    ) -> None:
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.train_env, self.demo_env, self.val_env, self.test_env = train_env, demo_env, val_env, test_env
        self.value_network, self.lookahead, self.egreedy = value_network, lookahead, egreedy
        self.explorer = TensorDictSequential(lookahead, egreedy)
        self.demonstrator = demonstrator
        self.loss, self.target_updater, self.optimizer = loss, target_updater, optimizer
        self.replay, self.logger = replay, logger
        self.discount, self.device = discount, device
        self.entity_type = bool(getattr(value_network, "entity_type", True))
        self.counters = Counters(
            next_validation=cfg.trainer.val_every_episodes,
            next_checkpoint=cfg.trainer.checkpoint_every_episodes,
        )
        self.ckpt_dir = self.run_dir / "checkpoints"
        self._clock = time.perf_counter()  # wall time is added to counters.wall_s from here
        self.ws_weights = asdict(cfg.trainer.ws)
        self._pending_rng: dict | None = None
        # the sum of the RL losses since the last check: non-finite once any of them was (the check
        # reads it once per round of updates, not once per update)
        self._loss_sum = torch.zeros((), device=device)
        self._saved_episode: int | None = None  # the episode of the last checkpoint written or loaded
        # TD(λ) labels (algo.lmbda > 0): transitions wait here for their episode's end
        self.pending: PendingEpisodes | None = None
        if loss.value_type is ValueEstimators.TDLambda:
            max_steps = math.ceil(cfg.env.time_limit / cfg.env.time_step) + 1
            self.pending = PendingEpisodes(train_env.batch_size.numel(), max_steps)
        self._video_env: CrowdNavEnv | None = None
        # the training episodes in flight and those finished since the last train/ row: checkpointed,
        # so that a resumed run logs the same train.csv rows as an uninterrupted one
        self.tracker = EpisodeTracker(train_env.batch_size.numel(), time_step=cfg.env.time_step,
                                      discount=discount, keep_danger_values=False, device=device)
        self._window: list[EpisodeRecord] = []
        self._window_loss: torch.Tensor | float = 0.0  # the updates' loss since the last train/ row
        self._window_updates = 0
        if cfg.algo.precision not in ("float32", "bfloat16"):
            raise ValueError(f"Trainer runs algo.precision float32 or bfloat16, got {cfg.algo.precision!r} "
                             "(build_trainer resolves 'auto')")
        self._update_autocast = cfg.algo.precision == "bfloat16"
        self._loss_value = self._loss_value_eager
        if cfg.algo.compile:
            # Replay batches all have one shape; a static graph stays static (dynamo turns a graph
            # dynamic when it sees a second shape, and the dynamic one ran slower: docs/performance.md).
            # Nothing swaps the loss's modules or their attributes after the build (weights change in
            # place), so the guards on them are skipped, and with them part of each update's cache lookup.
            options = {"guard_filter_fn": torch.compiler.skip_guard_on_all_nn_modules_unsafe}
            if self._update_autocast and device.type == "cpu":  # measured there (inductor_passes)
                options["post_grad_custom_post_pass"] = UnfuseAddmm()
            self._loss_value = torch.compile(self._loss_value_eager, dynamic=False, options=options)

    # ------------------------------------------------------------------ paths
    @property
    def last_path(self) -> Path:
        return self.ckpt_dir / "last.pt"

    @property
    def portable_path(self) -> Path:
        return self.ckpt_dir / "portable.pt"

    @property
    def best_path(self) -> Path:
        return self.ckpt_dir / "best.pt"

    # ------------------------------------------------------------ checkpoints
    def _tick_wall(self) -> float:
        """Add the wall time since the last tick to ``counters.wall_s``; returns the new total."""
        now = time.perf_counter()
        self.counters.wall_s += now - self._clock
        self._clock = now
        return self.counters.wall_s

    def save(self) -> None:
        """Write ``checkpoints/last.pt`` atomically: model, target, optimizer, replay, counters, RNG
        and the training envs' simulator state. Non-finite weights are never saved: the run stops
        (``TrainingDiverged``) and keeps its last finite checkpoint."""
        self._check_weights()
        self._tick_wall()
        state: dict[str, Any] = {
            "method": self.cfg.method,
            "value_network": self.value_network.state_dict(),
            "loss": self.loss.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "replay": self.replay.state_dict(),
            "counters": asdict(self.counters),
            # HardUpdate's own step counter: where the next target copy falls between checkpoints
            "target_counter": int(self.target_updater.counter),
            "epsilon": float(self.egreedy.eps),
            "rng": rng_state(),
        }
        if self.pending is not None:
            state["pending"] = self.pending.state_dict()
        state.update(self._simulator_state())
        state["log_window"] = self._log_window_state()
        save_atomic(state, self.last_path)
        if self.cfg.trainer.portable_checkpoint:
            save_atomic(pack_checkpoint(state, self.loss.tensor_keys.features), self.portable_path)
        self._saved_episode = self.counters.episodes

    def _simulator_state(self) -> dict[str, Any]:
        """The training envs' simulator state for ``save``: ``simulator`` (one env) or ``workers``
        (a ``ParallelEnv``: each worker's); nothing before the first reset."""
        env = self.train_env
        if isinstance(env, CrowdNavEnv):
            return {"simulator": env.simulator_state()} if env._state is not None else {}
        states = env.saved_simulator()  # called in each worker, one result per worker
        return {"workers": states} if all(s is not None for s in states) else {}

    def _restore_simulator(self, state: dict[str, Any]) -> None:
        """Put back what ``_simulator_state`` saved (the collector's first reset then continues it)."""
        env = self.train_env
        if "simulator" in state and isinstance(env, CrowdNavEnv):
            env.restore_simulator_state(state["simulator"])
        elif "workers" in state and not isinstance(env, CrowdNavEnv):
            # a method call, answered by each worker through its pipe: ParallelEnv.load_state_dict
            # leaves a worker's done flag set (torchrl 0.14), and the next reset then reads its buffer
            # before the worker has written it
            env.restore_own_simulator(state["workers"])

    def _log_window_state(self) -> dict[str, Any]:
        """The training episodes in flight (the tracker) and those not yet logged, with their updates'
        loss: what the next ``train.csv`` row sums."""
        return {"tracker": self.tracker.state_dict(), "records": [r.to_state() for r in self._window],
                "loss": torch.as_tensor(self._window_loss, dtype=torch.float32).clone(),
                "updates": self._window_updates}

    def _load_log_window(self, saved: dict[str, Any]) -> None:
        """Put back what ``_log_window_state`` saved."""
        self.tracker.load_state_dict(saved["tracker"])
        self._window = [EpisodeRecord.from_state(r) for r in saved["records"]]
        self._window_loss, self._window_updates = saved["loss"].to(self.device), int(saved["updates"])

    def close(self) -> None:
        """Close every env the trainer holds, a ``ParallelEnv``'s worker processes included (else the
        interpreter waits for them at exit); safe to call more than once."""
        for env in (self.train_env, self.demo_env, self.val_env, self.test_env, self._video_env):
            if env is not None and not env.is_closed:
                env.close(raise_if_closed=False)

    # ------------------------------------------------------------ divergence
    def _diverged(self, what: str, keys: str) -> TrainingDiverged:
        """The error that stops a diverged run: where, what, the likely keys, the checkpoint kept."""
        c = self.counters
        kept = (f"checkpoints/last.pt keeps episode {self._saved_episode}, the last finite state"
                if self._saved_episode is not None else "no checkpoint was written")
        return TrainingDiverged(f"training diverged at episode {c.episodes} (update {c.updates}): {what}; "
                                f"start a new run with a smaller {keys}; {kept}")

    def _rl_keys(self) -> str:
        a = self.cfg.algo
        return f"algo.lr (now {a.lr}) or algo.momentum (now {a.momentum})"

    def _check_loss(self) -> None:
        """Stop on a non-finite RL loss since the last check (one host sync)."""
        if not bool(torch.isfinite(self._loss_sum)):
            raise self._diverged("a non-finite loss", self._rl_keys())
        self._loss_sum.zero_()

    def _check_weights(self) -> None:
        """Stop on non-finite weights (before they are saved, validated or tested)."""
        finite = torch.stack([torch.isfinite(p).all() for p in self.value_network.parameters()]).all()
        if not bool(finite):
            keys = self._rl_keys() if self.counters.il_done else self._il_keys()
            raise self._diverged("non-finite weights", keys)

    def _il_keys(self) -> str:
        a = self.cfg.algo
        return f"algo.il_lr (now {a.il_lr}) or algo.momentum (now {a.momentum}) (the imitation fit)"

    def load(self, path: Path) -> None:
        """Restore everything ``save`` wrote, from ``last.pt`` or ``portable.pt`` (call before the
        collector is created)."""
        saved = load_checkpoint(path, map_location=self.device)
        state = unpack_checkpoint(saved, self.loss.tensor_keys.features)
        if state.get("method") != self.cfg.method:
            raise ValueError(
                f"checkpoint {path} is from method {state.get('method')!r}, this run is {self.cfg.method!r}"
            )
        self.value_network.load_state_dict(state["value_network"])
        self.loss.load_state_dict(state["loss"])
        fused = [group.get("fused") for group in self.optimizer.param_groups]
        self.optimizer.load_state_dict(state["optimizer"])
        for group, flag in zip(self.optimizer.param_groups, fused, strict=True):
            group["fused"] = flag  # this run's kernel choice (algo.compile), not the checkpoint's
        self.replay.load_state_dict(state["replay"])
        self.counters = Counters(**state["counters"])
        self._saved_episode = self.counters.episodes
        self._clock = time.perf_counter()
        self.target_updater.counter = int(state.get("target_counter", 0))
        if self.pending is not None and "pending" in state:
            self.pending.load_state_dict(state["pending"])
        self.egreedy.eps.fill_(state["epsilon"])
        self._restore_simulator(state)
        if "log_window" in state:
            self._load_log_window(state["log_window"])
        self._pending_rng = state["rng"]  # applied by reinforcement(), around the collector's build
        # Rows a killed run logged after this checkpoint will be logged again: drop them.
        for name in ("train.csv", "val.csv"):
            self._truncate_csv(self.run_dir / "metrics" / name, self.counters.episodes)

    def _save_weights(self, path: Path, *, episode: int, **extra: Any) -> None:
        """A weights-only checkpoint (what ``ebcadrl.evaluate`` reads): method, value network, episode."""
        save_atomic(
            {"method": self.cfg.method, "value_network": self.value_network.state_dict(), "episode": episode,
             **extra},
            path,
        )

    # --------------------------------------------------------------- phases
    def imitation(self) -> dict[str, float]:
        """Demonstrations by the ORCA robot, Monte-Carlo labels, fit; fills the replay buffer. With
        ``algo.il_episodes=0`` there is no imitation: RL starts from the built network (random, or
        ``model.init_from``) and an empty buffer."""
        a = self.cfg.algo
        if a.il_episodes == 0:
            self._sync_target()
            self._save_weights(self.ckpt_dir / "imitation.pt", episode=0)
            return {}
        data, records = collect_demonstrations(
            self.demo_env,
            self.demonstrator,
            a.il_episodes,
            keys=self.loss.tensor_keys,
            entity_type=self.entity_type,
            discount=self.discount,
            progress=self.cfg.trainer.progress,
        )
        losses = fit_value_network(
            self.value_network,
            data,
            keys=self.loss.tensor_keys,
            epochs=a.il_epochs,
            lr=a.il_lr,
            momentum=a.momentum,
            batch_size=a.batch_size,
            progress=self.cfg.trainer.progress,
            precision=a.precision,
        )
        if not all(math.isfinite(x) for x in losses):
            raise self._diverged("a non-finite loss in the imitation fit", self._il_keys())
        self._check_weights()
        self._store(data[-a.replay_capacity :])
        self._sync_target()
        self._save_weights(self.ckpt_dir / "imitation.pt", episode=0)  # the start RL is compared with
        demo = summarize(records, self.ws_weights)
        metrics = {f"il/{k}": demo[k] for k in ("SR", "CR", "Time")}
        metrics["il/final_loss"] = losses[-1] if losses else math.nan
        metrics["il/states"] = float(data.batch_size[0])
        for epoch, loss in enumerate(losses, start=1):  # il/step counts imitation epochs
            log_scalars(self.logger, {"il/loss": loss}, step=epoch)
        log_scalars(self.logger, metrics, step=len(losses))
        return metrics

    def _sync_target(self) -> None:
        """Copy the online weights into the target network now."""
        with warnings.catch_warnings():  # HardUpdate warns on a second init_; the copy is what we want
            warnings.simplefilter("ignore", UserWarning)
            self.target_updater.init_()

    def _current_lookahead(self) -> OneStepLookahead:
        """The lookahead, valuing candidates with the current weights: a frozen snapshot through the AMX
        kernel (``build_trainer`` makes one where it runs) is retaken from them; any other network is
        the live one. Acting calls it after every round of updates, validation and the test before
        they play."""
        network = self.lookahead.value_network
        if isinstance(network, FrozenValueNetwork):
            network.refreeze(self.value_network)
        return self.lookahead

    def validate(self) -> dict[str, float]:
        """Greedy evaluation on the fixed validation scenes; keeps the best model by WS."""
        self._check_weights()
        t = self.cfg.trainer
        _, summary = evaluate_policy(
            self.val_env,
            self._current_lookahead(),
            t.val_episodes,
            discount=self.discount,
            ws_weights=self.ws_weights,
            progress=t.progress,
            desc="validation",
        )
        c = self.counters
        if summary["WS"] > c.best_ws:
            c.best_ws, c.best_episode = summary["WS"], c.episodes
            self._save_weights(self.best_path, episode=c.episodes, val=summary)
        row = {"episode": c.episodes, "updates": c.updates, "wall_s": round(self._tick_wall(), 1), **summary}
        self._append_csv(self.run_dir / "metrics" / "val.csv", row)
        log_scalars(self.logger, {f"val/{k}": v for k, v in summary.items()}, step=c.episodes)
        if math.isfinite(c.best_ws):  # the model selection's pick, which summary="max" cannot tell
            update_summary(self.logger, {BEST_WS: c.best_ws, BEST_EPISODE: c.best_episode})
        if self.cfg.logger.video and type(self.logger).__name__ == "WandbLogger":
            self._log_validation_video()
        return summary

    def _log_validation_video(self) -> None:
        """One validation scene (scene 0), played greedily and logged to W&B as a video."""
        if self._video_env is None:
            self._video_env = CrowdNavEnv(
                self.cfg.env, self.cfg.entities, self.cfg.reward, num_envs=1, split="val", device=self.device
            )
        episode = record_episode(self._video_env, self._current_lookahead(), 0)
        log_episode_video(self.logger, render_frames(episode), step=self.counters.episodes)

    def test(self) -> dict[str, float]:
        """Evaluate on the test scenes the best model by validation WS (``trainer.test_checkpoint=best``;
        the last one if none was validated) or the final weights (``last``)."""
        tested = {"checkpoint": "last", "training_episode": self.counters.episodes}
        if self.cfg.trainer.test_checkpoint == "best" and self.best_path.is_file():
            best = load_checkpoint(self.best_path, self.device)
            self.value_network.load_state_dict(best["value_network"])
            tested = {"checkpoint": "best", "training_episode": best["episode"]}
        t = self.cfg.trainer
        records, summary = evaluate_policy(
            self.test_env,
            self._current_lookahead(),
            t.test_episodes,
            discount=self.discount,
            ws_weights=self.ws_weights,
            progress=t.progress,
            desc="test",
        )
        episodes_csv = write_episodes_csv(records, self.test_metrics_path.parent / "episodes.csv")
        info = {**tested, "training_episodes": self.counters.episodes, "episodes": t.test_episodes}
        write_text_atomic(json.dumps(info, indent=2), self.test_metrics_path.parent / "info.json")
        # written last and atomically: a metrics.json is always a finished test (see ``run``)
        write_text_atomic(json.dumps(summary, indent=2, allow_nan=True), self.test_metrics_path)
        c = self.counters
        log_scalars(self.logger, {f"test/{k}": v for k, v in summary.items()}, step=c.episodes)
        log_csv_table(self.logger, f"test/{TABLE_SUFFIX}", episodes_csv, step=c.episodes)
        if self.cfg.logger.log_model:
            numbers = {"val_WS": c.best_ws, **{f"test_{k}": summary.get(k, math.nan) for k in TABLE_KEYS}}
            log_model(self.logger, self.best_path, aliases=["best"],
                      metadata={"method": self.cfg.method, "episode": c.best_episode,
                                **{k: v for k, v in numbers.items() if math.isfinite(v)}})
        return summary

    def reinforcement(self) -> None:
        """Parallel Deep V-learning: collect with the ε-greedy lookahead, store TD-labelled transitions,
        ``updates_per_episode`` SGD batches per finished episode (none while fewer than
        ``warmup_episodes`` have finished), validate and checkpoint on schedule."""
        a, t, c = self.cfg.algo, self.cfg.trainer, self.counters
        num_rows = self.train_env.batch_size.numel()
        collector = self._make_collector()
        self._current_lookahead()  # the weights imitation or a checkpoint left
        tracker = self.tracker
        bar = tqdm(
            total=a.episodes,
            initial=min(c.episodes, a.episodes),
            desc=self.cfg.method,
            disable=not t.progress,
            unit="ep",
            dynamic_ncols=True,
        )
        postfix: dict[str, str] = {}
        window = self._window  # finished training episodes not yet logged
        acting_s = updating_s = 0.0
        session_steps = session_updates = 0
        tick = time.perf_counter()
        try:
            for batch in collector:
                if c.episodes >= a.episodes:
                    break
                acting_s += time.perf_counter() - tick
                tick = time.perf_counter()
                rollout = batch.reshape(num_rows, -1)
                self._collect(transitions_from_step(rollout, self.entity_type, self.loss.tensor_keys))
                records = tracker.update_rollout(rollout)
                c.env_steps += rollout.numel()
                session_steps += rollout.numel()
                # warm-up: the first algo.warmup_episodes episodes only fill the buffer
                updates = len(records) * a.updates_per_episode if c.episodes >= a.warmup_episodes else 0
                fault_point("rl:batch")
                for _ in range(updates):
                    self._update()
                if updates:
                    self._check_loss()
                    self._current_lookahead()  # acting sees the new weights
                session_updates += updates
                c.episodes += len(records)
                updating_s += time.perf_counter() - tick
                self.egreedy.eps.fill_(epsilon_at(c.episodes, a.eps_start, a.eps_end, a.eps_decay_episodes))
                window += records
                if len(window) >= t.log_every_episodes:
                    self._log_training(window, session_steps, session_updates, acting_s, updating_s)
                    window.clear()
                bar.update(min(c.episodes, a.episodes) - bar.n)
                if c.episodes >= c.next_validation or c.episodes >= a.episodes:
                    val = self.validate()
                    c.next_validation = (c.episodes // t.val_every_episodes + 1) * t.val_every_episodes
                    postfix.update(SR=f"{val['SR']:.2f}", CR=f"{val['CR']:.2f}", WS=f"{val['WS']:.2f}")
                if c.episodes >= c.next_checkpoint or c.episodes >= a.episodes:
                    every = t.checkpoint_every_episodes
                    c.next_checkpoint = (c.episodes // every + 1) * every
                    self.save()
                bar.set_postfix(eps=f"{float(self.egreedy.eps):.3f}", **postfix)
                tick = time.perf_counter()
                if c.episodes >= a.episodes:
                    break
        finally:
            bar.close()
            collector.shutdown(close_env=False)

    def _make_collector(self) -> Collector:
        """The training collector. Building it draws from the global RNG: from the checkpoint written
        right after imitation (no RL step yet) the saved RNG state is restored before the build, as the
        uninterrupted run built it right after that checkpoint; from a checkpoint of the RL loop, after
        it (the uninterrupted run built its collector long before)."""
        saved, self._pending_rng = self._pending_rng, None
        before_rl = self.counters.env_steps == 0
        if saved is not None and before_rl:
            set_rng_state(saved)
        collector = Collector(
            self.train_env,
            self.explorer,
            frames_per_batch=self.train_env.batch_size.numel() * self.cfg.trainer.steps_per_batch,
            total_frames=-1,
            device=self.device,
            auto_register_policy_transforms=False,
        )
        if saved is not None and not before_rl:
            set_rng_state(saved)
        return collector

    def _log_training(
        self, records: list, steps: int, updates: int, acting_s: float, updating_s: float
    ) -> None:
        """Training-episode metrics of the last window (``train/``) and this process's throughput
        (``perf/``: ``steps`` env steps and ``updates`` SGD steps in ``acting_s + updating_s`` seconds),
        to the logger and ``metrics/train.csv``."""
        c = self.counters
        train = summarize(records, self.ws_weights, n_boot=0)
        row = {f"train/{k}": train[k] for k in ("SR", "CR", "WS", "discounted_return", "Time")}
        row["train/epsilon"] = float(self.egreedy.eps)
        if self._window_updates:  # the mean V-learning loss of the window's updates
            row["train/loss"] = float(self._window_loss) / self._window_updates
        self._window_loss, self._window_updates = 0.0, 0
        row["perf/env_steps_per_s"] = steps / max(acting_s + updating_s, 1e-9)
        row["perf/updates_per_s"] = updates / max(updating_s, 1e-9)
        row["perf/acting_s"], row["perf/updating_s"] = acting_s, updating_s
        log_scalars(self.logger, row, step=c.episodes)
        self._append_csv(self.run_dir / "metrics" / "train.csv", {"episode": c.episodes, **row})

    def _collect(self, transitions: TensorDictBase) -> None:
        """Label and store a collector batch's transitions ``[rows, steps]``: one-step TD labels now,
        or (``algo.lmbda > 0``) TD(λ) labels of each episode once it has ended."""
        keys = self.loss.tensor_keys
        if self.pending is None:
            transitions = transitions.reshape(-1)
            if self.loss.labels == "store":
                transitions.set(keys.value_target, self.loss.value_targets(transitions))
            self._store(transitions)
            return
        done = transitions.get(next_key(keys.done))
        for t in range(transitions.shape[1]):
            episodes = self.pending.add(transitions[:, t], done[:, t])
            if episodes is not None:
                episodes.set(keys.value_target, self.loss.value_targets(episodes))
                self._store(episodes)

    def _store(self, transitions: TensorDictBase) -> None:
        """Add ``transitions [M]`` to the replay buffer, keeping only the entries the loss reads
        (``loss.in_keys``): with store-time labels the next state has served its purpose once the label
        is computed, and dropping it halves the buffer (about 184 MB at the paper's 100,000
        transitions of 27 entities) and the bytes each sampled batch gathers."""
        self.replay.extend(transitions.select(*self.loss.in_keys).to(self.replay.storage.device))

    def _loss_value_eager(self, batch: TensorDictBase) -> torch.Tensor:
        """The V-learning loss of a replay batch (scalar), in ``algo.precision``; compiled as a whole
        (forward and backward graphs) with ``algo.compile``."""
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self._update_autocast):
            return self.loss(batch)["loss_value"]

    def _update(self) -> None:
        """One SGD step on a replay batch, then the target updater's step."""
        loss = self._loss_value(self.replay.sample())
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.target_updater.step()
        self._loss_sum += loss.detach()  # no host sync here: _check_loss reads it after the round
        self.counters.updates += 1
        # summed on the device, read once per log window: no host sync per update
        self._window_loss = self._window_loss + loss.detach().float()
        self._window_updates += 1

    def run(self) -> dict[str, float]:
        """The whole job: resume if asked, imitation (once), RL, test; returns the test metrics."""
        # a run killed inside an atomic write leaves its temporary file behind
        folders = (self.run_dir, self.run_dir / ".hydra", self.ckpt_dir, self.run_dir / "metrics",
                   self.test_metrics_path.parent)
        for path in remove_stale_temporaries(*folders):
            log.info("removed %s, left by a killed write", path)
        if self.cfg.resume:
            # last.pt is exact; portable.pt (a run moved from another machine) rounds the replay
            checkpoint = next((p for p in (self.last_path, self.portable_path) if p.is_file()), None)
            if checkpoint is not None:
                self._resume_from(checkpoint)
            elif (summary := self._finished_test()) is not None:
                return summary  # a finished run kept without its checkpoints (weights and test only)
            else:  # killed before its first checkpoint: it starts over, and so do its metrics
                for name in ("train.csv", "val.csv"):
                    self._truncate_csv(self.run_dir / "metrics" / name, -1)
        if not self.counters.il_done:  # the first checkpoint is written right after imitation
            self.imitation()
            self.validate()  # episode 0: the imitation start, the first point of the curves
            self.counters.il_done = True
            self.save()
        if self.counters.episodes < self.cfg.algo.episodes:
            self.reinforcement()
        elif self.cfg.resume and self.test_metrics_path.is_file():
            # a finished run resumed (a relaunched sweep, a requeued job): its test is already done
            summary = json.loads(self.test_metrics_path.read_text())
            if summary.get("episodes") == self.cfg.trainer.test_episodes:
                return summary
        return self.test()

    def _resume_from(self, path: Path) -> None:
        """``load(path)``; a damaged file fails with what to do instead."""
        try:
            self.load(path)
        except CheckpointError as err:
            portable = path == self.last_path and self.portable_path.is_file()
            other = (f"move it aside to resume from {self.portable_path.name}" if portable
                     else "there is no other checkpoint")
            raise CheckpointError(f"resume=true: {err}; {other}, or start over with overwrite=true") from None

    def _finished_test(self) -> dict[str, float] | None:
        """The test summary of a run that trained all ``algo.episodes`` and tested as configured
        (its ``eval/test/info.json`` says so), else None."""
        info_path = self.test_metrics_path.parent / "info.json"
        if not (self.test_metrics_path.is_file() and info_path.is_file()):
            return None
        summary, info = json.loads(self.test_metrics_path.read_text()), json.loads(info_path.read_text())
        done = info.get("training_episodes", -1) >= self.cfg.algo.episodes
        return summary if done and summary.get("episodes") == self.cfg.trainer.test_episodes else None

    @property
    def test_metrics_path(self) -> Path:
        """``eval/test/metrics.json`` of the run dir (the test summary)."""
        return self.run_dir / "eval" / "test" / "metrics.json"

    @staticmethod
    def _truncate_csv(path: Path, last_episode: int) -> None:
        """Keep the rows of ``path`` whose ``episode`` is at most ``last_episode`` (atomically: a run
        killed here keeps every row)."""
        if not path.is_file():
            return
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            fields, rows = reader.fieldnames or [], list(reader)
        kept = [r for r in rows if int(r["episode"]) <= last_episode]
        if len(kept) < len(rows):
            Trainer._rewrite_csv(path, fields, kept)

    @staticmethod
    def _rewrite_csv(path: Path, fields: list[str], rows: list[dict[str, Any]]) -> None:
        """Replace the CSV at ``path`` by ``rows`` under ``fields``, atomically."""
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(text.getvalue(), path)

    @staticmethod
    def _append_csv(path: Path, row: dict[str, Any]) -> None:
        """Append ``row`` to the CSV at ``path``; a row with new columns (a run resumed by a newer
        version) rewrites the file under the union of the columns, old rows' new cells empty."""
        path.parent.mkdir(parents=True, exist_ok=True)
        fields: list[str] = []
        if path.exists():
            with path.open(newline="") as f:
                fields = next(csv.reader(f), [])
        missing = [k for k in row if k not in fields]
        if fields and missing:
            with path.open(newline="") as f:
                rows = list(csv.DictReader(f))
            Trainer._rewrite_csv(path, fields + missing, rows)
            fields += missing
        text = io.StringIO(newline="")
        writer = csv.DictWriter(text, fieldnames=fields or list(row))
        if not fields:
            writer.writeheader()
        writer.writerow(row)
        try:  # one write() of the whole row: a killed run never leaves half a row
            with path.open("a", newline="") as f:
                f.write(text.getvalue())
        except OSError as err:
            raise write_error(err, path) from err
        fault_point(f"{path.name}:appended")
