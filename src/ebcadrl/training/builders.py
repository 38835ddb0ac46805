"""Builders: one function per component, from the typed config (the sota-implementations shape)."""

from __future__ import annotations

import functools
import logging
import multiprocessing
import warnings
from dataclasses import asdict
from pathlib import Path

import torch
from torch import nn
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.envs import EnvBase, ParallelEnv
from torchrl.modules import EGreedyModule
from torchrl.objectives import ValueEstimators

from ebcadrl.config import DEMO_SEED_OFFSET, Config, validate_config
from ebcadrl.models.compiled import CompiledValueNetwork, FrozenValueNetwork, frozen_kernel
from ebcadrl.models.factory import build_value_network
from ebcadrl.objectives.v_learning import VLearningLoss, step_discount, target_updater
from ebcadrl.policy.lookahead import OneStepLookahead
from ebcadrl.policy.orca_robot import OrcaRobotPolicy
from ebcadrl.runtime import choose_precision, cpu_model, resolve_device, usable_cores
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.training.loggers import make_logger, read_run_id, write_run_id
from ebcadrl.training.run_dir import record_launch
from ebcadrl.training.trainer import Trainer
from ebcadrl.training.wandb_run import run_identity

log = logging.getLogger(__name__)


def resolve_precisions(cfg: Config, device: torch.device) -> dict[str, dict[str, str]]:
    """Replace ``auto`` in ``policy.precision`` and ``algo.precision`` (in place) by what ``device``
    computes well, log each choice, and return them as ``{key: {"requested", "chosen", "reason"}}``."""
    choices = {}
    for section, key in ((cfg.policy, "policy.precision"), (cfg.algo, "algo.precision")):
        choice = choose_precision(key, section.precision, device)
        section.precision = choice.chosen
        log.info("%s: %s (%s)", key, choice.chosen, choice.reason)
        choices[key] = {"requested": choice.requested, "chosen": choice.chosen, "reason": choice.reason}
    return choices


def make_env(
    cfg: Config,
    *,
    split: str,
    num_envs: int,
    device: torch.device | str = "cpu",
    action_mode: str = "discrete",
    seed: int | None = None,
) -> CrowdNavEnv:
    """A batched ``CrowdNavEnv`` of ``num_envs`` scenes of ``split``."""
    return CrowdNavEnv(
        cfg.env,
        cfg.entities,
        cfg.reward,
        num_envs=num_envs,
        split=split,
        action_mode=action_mode,
        device=device,
        seed=cfg.seed if seed is None else seed,
    )


def _worker_env(cfg: Config, num_envs: int, threads: int) -> CrowdNavEnv:
    torch.set_num_threads(threads)
    return make_env(cfg, split="train", num_envs=num_envs)


def worker_start_method() -> str:
    """How a ``ParallelEnv`` starts its workers: ``forkserver`` where the platform has it, else ``spawn``.
    Both start them from a clean interpreter (never a fork of this threaded one), but a forkserver imports
    torch and the simulator once per process and forks every later worker from that, where ``spawn``
    imports them again in each worker."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    multiprocessing.set_forkserver_preload([__name__])  # _worker_env's module, and with it torch and torchrl
    return "forkserver"


def make_train_env(cfg: Config, device: torch.device) -> EnvBase:
    """The training env: one batched env, or a ``ParallelEnv`` of ``trainer.num_workers`` of them."""
    workers = cfg.trainer.num_workers
    if workers < 1:
        raise ValueError(f"trainer.num_workers must be >= 1, got {workers}")
    if workers == 1:
        return make_env(cfg, split="train", num_envs=cfg.env.num_envs, device=device)
    cores = usable_cores()
    if workers > cores:
        warnings.warn(f"trainer.num_workers={workers} exceeds the {cores} CPU cores this process may use: "
                      "the worker processes will contend for them and run slower than one per core",
                      stacklevel=2)
    env = ParallelEnv(
        workers, functools.partial(_worker_env, cfg, cfg.env.num_envs, cfg.trainer.threads), device=device,
        mp_start_method=worker_start_method(),
    )
    env.set_seed(cfg.seed)
    return env


def discount_of(cfg: Config) -> float:
    """The per-step discount γ̄ = γ^(Δt·v_pref)."""
    return step_discount(cfg.algo.gamma, cfg.env.time_step, cfg.env.robot.v_pref)


def make_value_network(cfg: Config, device: torch.device) -> nn.Module:
    """The configured value network (``build_value_network`` loads ``model.init_from`` when set)."""
    return build_value_network(cfg.model).to(device)


def make_lookahead(cfg: Config, value_network: nn.Module, env: CrowdNavEnv) -> OneStepLookahead:
    """The greedy one-step lookahead over ``env``'s action set, scored by ``env``'s reward. A compiled
    network (``policy.compile``: ``FrozenValueNetwork`` in evaluation, ``CompiledValueNetwork`` in
    training) carries its own precision (no autocast around it), and the candidates' moves, rewards and
    features are then compiled too. ``policy.precision=auto`` is resolved for ``env``'s device."""
    compiled = isinstance(value_network, (FrozenValueNetwork, CompiledValueNetwork))
    return OneStepLookahead(
        value_network,
        env.reward_fn,
        env.actions,
        time_step=cfg.env.time_step,
        discount=discount_of(cfg),
        human_model=cfg.policy.human_model,
        precision="float32" if compiled else choose_precision("policy.precision", cfg.policy.precision,
                                                              env.device).chosen,
        bootstrap_terminal=cfg.policy.bootstrap_terminal,
        compile_candidates=compiled,
    ).to(env.device)


def make_exploration(cfg: Config, env: CrowdNavEnv) -> EGreedyModule:
    """ε-greedy over the actions (ε is set per episode count by the trainer)."""
    a = cfg.algo
    return EGreedyModule(
        spec=env.action_spec_unbatched, eps_init=a.eps_start, eps_end=a.eps_end, annealing_num_steps=1
    ).to(env.device)


def make_replay_buffer(cfg: Config, device: torch.device) -> TensorDictReplayBuffer:
    """Uniform replay of ``algo.replay_capacity`` transitions, batches of ``algo.batch_size``."""
    a = cfg.algo
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(a.replay_capacity, device=device),
        sampler=RandomSampler(),
        batch_size=a.batch_size,
    )


def _acting_kind(acting: nn.Module) -> str:
    if isinstance(acting, FrozenValueNetwork):
        return f"{acting.precision}, frozen snapshot, {acting.kernel} kernel"
    if isinstance(acting, CompiledValueNetwork):
        return f"{acting.precision}, compiled live network (Inductor)"
    return "eager, autocast in policy.precision"


def build_trainer(cfg: Config, run_dir: Path, *, sweep_group: str | None = None,
                  hydra: dict | None = None) -> Trainer:
    """Every component of a training job, top to bottom. ``sweep_group``: the sweep's name (a multirun
    job); ``hydra``: the job's overrides and choices (``wandb_run.hydra_metadata``), for the W&B run."""
    validate_config(cfg)
    device = resolve_device(cfg.trainer.device)
    precisions = resolve_precisions(cfg, device)
    train_env = make_train_env(cfg, device)
    try:
        return _assemble_trainer(cfg, run_dir, train_env, device, precisions, sweep_group, hydra)
    except BaseException:
        train_env.close(raise_if_closed=False)  # a ParallelEnv's workers would keep the process alive
        raise


def _assemble_trainer(cfg: Config, run_dir: Path, train_env: EnvBase, device: torch.device,
                      precisions: dict, sweep_group: str | None, hydra: dict | None) -> Trainer:
    """``build_trainer``'s components around the built ``train_env``."""
    a, t = cfg.algo, cfg.trainer
    eval_envs = min(t.eval_num_envs, max(t.val_episodes, t.test_episodes))
    val_env = make_env(cfg, split="val", num_envs=min(eval_envs, t.val_episodes), device=device)
    test_env = make_env(cfg, split="test", num_envs=min(eval_envs, t.test_episodes), device=device)
    demo_env = make_env(
        cfg,
        split="train",
        num_envs=cfg.env.num_envs,
        device=device,
        action_mode="velocity",
        seed=cfg.seed + DEMO_SEED_OFFSET,
    )
    value_network = make_value_network(cfg, device)
    # policy.compile: where the AMX kernel runs, act, validate and test through a frozen snapshot of
    # the weights, repacked after every round of updates and at each evaluation (cheap against a round
    # of updates), which runs faster than the live bfloat16 graph (docs/performance.md); elsewhere
    # through the compiled live network, which sees every update
    acting = value_network
    if cfg.policy.compile and frozen_kernel(value_network, cfg.policy.precision, cfg.policy.kernel) == "amx":
        acting = FrozenValueNetwork(value_network, cfg.policy.precision, kernel="amx")
    elif cfg.policy.compile:
        acting = CompiledValueNetwork(value_network, cfg.policy.precision)
    runtime = {"cpu": cpu_model(), "device": str(device), "torch": torch.__version__, "threads": t.threads,
               "precision": precisions, "acting": _acting_kind(acting)}
    log.info("acting: %s", runtime["acting"])
    record_launch(run_dir, runtime, resume=bool(cfg.resume), overrides=(hydra or {}).get("overrides"))
    lookahead = make_lookahead(cfg, acting, val_env)
    loss = VLearningLoss(
        value_network, discount_of(cfg), labels=a.labels, loss_function=a.loss, timeouts=a.timeout_labels
    ).to(device)
    if a.lmbda > 0:  # λ-returns of whole episodes, labelled when each ends (Trainer.pending)
        loss.make_value_estimator(ValueEstimators.TDLambda, lmbda=a.lmbda)
    updater = target_updater(loss, every=a.target_update_episodes * a.updates_per_episode)
    # algo.compile's updates also take PyTorch's fused SGD kernel: one pass over the parameters
    # instead of a few ops per tensor (docs/performance.md). The same step; only its last float bit
    # may differ from the per-tensor loop, as the compiled loss's may from eager.
    optimizer = torch.optim.SGD(loss.parameters(), lr=a.lr, momentum=a.momentum, fused=a.compile)
    identity = run_identity(cfg.method, job_type="train", hydra=hydra, sweep=sweep_group,
                            group=cfg.logger.group)
    logger = make_logger(
        cfg.logger.backend,
        run_dir,
        name=cfg.logger.name or f"{cfg.method}-{run_dir.name}",
        mode=cfg.logger.mode,
        project=cfg.logger.project,
        group=identity.group,
        config={**asdict(cfg), "runtime": runtime, "hydra": identity.hydra},
        run_id=read_run_id(run_dir) if cfg.resume else None,
        job_type=identity.job_type,
        tags=identity.tags,
        notes=identity.notes,
    )
    write_run_id(run_dir, logger)
    return Trainer(
        cfg,
        run_dir=run_dir,
        train_env=train_env,
        demo_env=demo_env,
        val_env=val_env,
        test_env=test_env,
        value_network=value_network,
        lookahead=lookahead,
        egreedy=make_exploration(cfg, val_env),
        demonstrator=OrcaRobotPolicy(cfg.env.orca, time_step=cfg.env.time_step),
        loss=loss,
        target_updater=updater,
        optimizer=optimizer,
        replay=make_replay_buffer(cfg, device),
        logger=logger,
        discount=discount_of(cfg),
        device=device,
    )
