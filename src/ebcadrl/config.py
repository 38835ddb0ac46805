"""The structured configuration: one dataclass schema per Hydra group, registered in a ConfigStore.

``conf/config.yaml`` puts ``config_schema`` first in its defaults list, so every value merged from the
group files, experiment presets or the command line is checked against these types: a misspelled key
or a wrong type fails at start with the key's name.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf, open_dict

from ebcadrl.metrics import WeightedScoreConfig
from ebcadrl.models.factory import ModelConfig, build_value_network
from ebcadrl.objectives.td_labels import TIMEOUT_LABELS
from ebcadrl.objectives.v_learning import LABEL_MODES, LOSS_FUNCTIONS
from ebcadrl.policy.lookahead import PolicyConfig, validate_policy
from ebcadrl.runtime import PRECISIONS
from ebcadrl.sim.entities import EntitiesConfig
from ebcadrl.sim.env import EnvConfig, validate_env
from ebcadrl.sim.reward import RewardConfig, validate_reward
from ebcadrl.sim.scenarios import SPLIT_OFFSETS, sample_scenes, validate_scenario

# The Hydra config groups and presets: package data, so an installed ebcadrl finds them too.
CONF_DIR = str(Path(__file__).resolve().parent / "conf")

@dataclass
class AlgoConfig:
    """Imitation learning then Parallel Deep V-learning (paper §3.3, docs/design.md §5). Episode counts are
    finished episodes over all parallel envs."""

    gamma: float = 0.9  # per second of travel at v_pref: the per-step discount is gamma ** (dt * v_pref)
    # imitation phase (ORCA demonstrations, Monte-Carlo labels); 0 skips it (a model.init_from start)
    il_episodes: int = 3000
    il_epochs: int = 50
    il_lr: float = 0.01
    # RL phase
    episodes: int = 50000
    lr: float = 1e-3
    momentum: float = 0.9
    batch_size: int = 100
    updates_per_episode: int = 100
    replay_capacity: int = 100_000
    target_update_episodes: int = 64
    eps_start: float = 0.5
    eps_end: float = 0.05
    eps_decay_episodes: int = 25_000
    # the first RL episodes only fill the replay buffer: updates start once this many have finished
    warmup_episodes: int = 0
    # a timeout's TD label: terminal (y = r: its R_prox is the final payoff, as the release labels it)
    # or bootstrap (y = r + γ̄·V̂(s'), a time limit outside the task); objectives/v_learning.py
    timeout_labels: str = "terminal"
    labels: str = "store"  # store: TD labels when transitions are stored (Algorithm 2); sample: at sampling
    # TD(λ) store-time labels: 0 is the paper's one-step TD; above 0 an episode's transitions are
    # labelled with λ-returns (target network) and stored when it ends; 1 is the Monte-Carlo return
    lmbda: float = 0.0
    loss: str = "l2"
    # of the SGD updates, imitation's included: float32 or bfloat16 (autocast; weights stay float32),
    # or auto: bfloat16 where the device computes it natively, else float32 (runtime.choose_precision)
    precision: str = "auto"
    # torch.compile the updates' loss (forward and backward) and take the fused SGD kernel: it pays in
    # bfloat16 on a CPU (with the UnfuseAddmm pass), not in float32; the first update compiles
    # (docs/compilation.md, docs/performance.md)
    compile: bool = False


@dataclass
class TrainerConfig:
    """Where and how the loop runs: device, threads, workers, evaluation and checkpoint cadence."""

    device: str = "auto"  # auto | cpu | cuda | cuda:N
    threads: int = 1
    num_workers: int = 1  # >1: the collector runs a ParallelEnv of num_workers batched envs
    steps_per_batch: int = 1  # env steps per env per collector batch
    eval_num_envs: int = 100
    val_every_episodes: int = 1024
    val_episodes: int = 500
    test_episodes: int = 1000
    checkpoint_every_episodes: int = 256
    # beside each last.pt also write checkpoints/portable.pt: the same with the replay buffer packed
    # (~35 MB for the paper's, float16 states: training/portable.py), small enough to commit and
    # resume on another machine; resume=true takes it when there is no last.pt
    portable_checkpoint: bool = False
    log_every_episodes: int = 64  # training metrics are summarised over windows of this many episodes
    progress: bool = True
    # which weights the final test plays: the best by validation WS (best.pt) or the final ones
    test_checkpoint: str = "best"  # best | last
    ws: WeightedScoreConfig = field(default_factory=WeightedScoreConfig)


@dataclass
class LoggerConfig:
    """One TorchRL logger; ``backend`` wandb (offline unless ``mode=online``), csv, tensorboard or none."""

    backend: str = "wandb"
    mode: str = "offline"
    project: str = "ebcadrl"
    group: str | None = None
    name: str | None = None
    video: bool = True
    log_model: bool = True  # W&B: the best checkpoint as a model artifact (false for big sweeps)


LOGGER_BACKENDS = ("wandb", "csv", "tensorboard", "none")  # logger.backend (training.loggers makes them)


@dataclass
class Config:
    """The whole run. ``method`` names the preset (a label for tables and logs)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    entities: EntitiesConfig = field(default_factory=EntitiesConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    method: str = "eb_cadrl"
    seed: int = 0
    resume: bool = False  # continue the run in the run dir (training/run_dir.py: the resume contract)
    overwrite: bool = False  # discard the run in the run dir and start a new one there


SCENE_TRIALS = 32
# The demonstrations' scenes come from the train split at seed + DEMO_SEED_OFFSET (builders.make_env).
DEMO_SEED_OFFSET = 1_000_003
# Split seeds are base + SPLIT_OFFSETS[split] (sim/scenarios.py): run seeds below MAX_SEED keep the
# train and demonstration scene seeds below the validation offset, so the three splits never share a
# scene; env.scene_seed (the validation and test scenes) stays below the gap between their offsets.
MAX_SEED = SPLIT_OFFSETS["val"] - DEMO_SEED_OFFSET
MAX_SCENE_SEED = SPLIT_OFFSETS["test"] - SPLIT_OFFSETS["val"]


def non_finite_settings(node: Any, prefix: str = "") -> Iterator[tuple[str, float]]:
    """(dotted key, value) of every NaN or infinite float in a config dataclass tree (lists included)."""
    if is_dataclass(node):
        for f in fields(node):
            yield from non_finite_settings(getattr(node, f.name), f"{prefix}{f.name}.")
    elif isinstance(node, (list, tuple)):
        for i, item in enumerate(node):
            yield from non_finite_settings(item, f"{prefix}{i}.")
    elif isinstance(node, float) and not math.isfinite(node):
        yield prefix.rstrip("."), node


def validate_seeds(cfg: Config) -> None:
    """``seed`` and ``env.scene_seed`` in the ranges where train, validation and test scenes are disjoint."""
    if not 0 <= cfg.seed < MAX_SEED:
        raise ValueError(f"seed must be in [0, {MAX_SEED}) (2**40 - {DEMO_SEED_OFFSET}: the training and "
                         "demonstration scenes then never reach the validation and test scenes), "
                         f"got {cfg.seed}")
    if not 0 <= cfg.env.scene_seed < MAX_SCENE_SEED:
        raise ValueError(f"env.scene_seed must be in [0, 2**40) (the validation and test scenes are then "
                         f"disjoint from each other and from training), got {cfg.env.scene_seed}")


def validate_optimizer(a: AlgoConfig) -> None:
    """Learning rates and momentum that SGD can run: a diverging setting is refused before it trains."""
    for key, value in {"algo.lr": a.lr, "algo.il_lr": a.il_lr}.items():
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{key} must be a positive finite learning rate, got {value}")
    if not 0 <= a.momentum < 1:
        raise ValueError(f"algo.momentum must be in [0, 1), got {a.momentum}")


def validate_config(cfg: Config) -> None:
    """Check the whole run before anything is built; ``ValueError`` names the offending key."""
    bad = dict(non_finite_settings(cfg))
    if bad:
        listed = ", ".join(f"{key}={value}" for key, value in bad.items())
        raise ValueError(f"every setting must be a finite number, got {listed}")
    validate_seeds(cfg)
    validate_optimizer(cfg.algo)
    validate_env(cfg.env)
    validate_scenario(cfg.env.scenario, cfg.entities, cfg.env.robot)  # also checks ``entities``
    # A trial placement: a scene too crowded to place fails here, with the setting's name, not mid-run.
    sample_scenes(
        torch.arange(SCENE_TRIALS),
        seed=0,
        entities=cfg.entities,
        robot=cfg.env.robot,
        scenario=cfg.env.scenario,
    )
    validate_reward(cfg.reward)
    if cfg.reward.time_bonus and cfg.reward.t_pref >= cfg.env.time_limit:
        raise ValueError(
            f"reward.t_pref ({cfg.reward.t_pref}) must be < env.time_limit ({cfg.env.time_limit})"
        )
    validate_policy(cfg.policy)
    build_value_network(cfg.model)  # checks model.name, the widths and a model.init_from checkpoint
    a, t = cfg.algo, cfg.trainer
    positive = {
        "algo.episodes": a.episodes,
        "algo.batch_size": a.batch_size,
        "algo.replay_capacity": a.replay_capacity,
        "algo.target_update_episodes": a.target_update_episodes,
        "algo.updates_per_episode": a.updates_per_episode,
        "trainer.threads": t.threads,
        "trainer.num_workers": t.num_workers,
        "trainer.steps_per_batch": t.steps_per_batch,
        "trainer.eval_num_envs": t.eval_num_envs,
        "trainer.val_every_episodes": t.val_every_episodes,
        "trainer.val_episodes": t.val_episodes,
        "trainer.test_episodes": t.test_episodes,
        "trainer.log_every_episodes": t.log_every_episodes,
        "trainer.checkpoint_every_episodes": t.checkpoint_every_episodes,
    }
    for key, value in positive.items():
        if value < 1:
            raise ValueError(f"{key} must be >= 1, got {value}")
    for key, value in {
        "algo.il_episodes": a.il_episodes,
        "algo.il_epochs": a.il_epochs,
        "algo.warmup_episodes": a.warmup_episodes,
        "algo.eps_decay_episodes": a.eps_decay_episodes,
    }.items():
        if value < 0:
            raise ValueError(f"{key} must be >= 0, got {value}")
    if not 0 < a.gamma <= 1:
        raise ValueError(f"algo.gamma must be in (0, 1], got {a.gamma}")
    for key, value in {"algo.eps_start": a.eps_start, "algo.eps_end": a.eps_end}.items():
        if not 0 <= value <= 1:
            raise ValueError(f"{key} must be in [0, 1], got {value}")
    if t.test_checkpoint not in ("best", "last"):
        raise ValueError(f"trainer.test_checkpoint must be 'best' or 'last', got {t.test_checkpoint!r}")
    if a.labels not in LABEL_MODES:
        raise ValueError(f"algo.labels must be one of {LABEL_MODES}, got {a.labels!r}")
    if not 0.0 <= a.lmbda <= 1.0:
        raise ValueError(f"algo.lmbda must be in [0, 1], got {a.lmbda}")
    if a.lmbda > 0 and a.labels != "store":
        raise ValueError(f"algo.lmbda={a.lmbda} needs algo.labels=store (λ-returns are computed when an "
                         "episode is stored), got algo.labels={a.labels!r}")
    if a.timeout_labels not in TIMEOUT_LABELS:
        raise ValueError(f"algo.timeout_labels must be one of {TIMEOUT_LABELS}, got {a.timeout_labels!r}")
    if a.loss not in LOSS_FUNCTIONS:
        raise ValueError(f"algo.loss must be one of {LOSS_FUNCTIONS}, got {a.loss!r}")
    if a.replay_capacity < a.batch_size:
        raise ValueError(
            f"algo.replay_capacity ({a.replay_capacity}) must be >= algo.batch_size ({a.batch_size})"
        )
    if a.precision not in PRECISIONS:
        raise ValueError(f"algo.precision must be one of {list(PRECISIONS)}, got {a.precision!r}")
    if cfg.logger.backend not in LOGGER_BACKENDS:
        raise ValueError(f"logger.backend must be one of {LOGGER_BACKENDS}, got {cfg.logger.backend!r}")


MAX_DIRNAME = 240  # characters of a sweep job's dir name from its overrides (file systems stop at 255 bytes)


def short_dirname(name: str) -> str:
    """A sweep job's dir name from Hydra's ``override_dirname``: unchanged up to ``MAX_DIRNAME``
    characters, else its first ``MAX_DIRNAME - 9`` and an 8-hex-digit hash of the whole, so that long
    sweeps (many overrides, Optuna's full-precision floats) still get distinct, legal names."""
    if len(name) <= MAX_DIRNAME:
        return name
    return f"{name[: MAX_DIRNAME - 9]}~{hashlib.sha1(name.encode()).hexdigest()[:8]}"


# Config keys renamed since runs were recorded: old dotted key -> new one. A recorded config.yaml
# (resume=true, evaluate run=, render run=) is read with its old keys moved to the new names.
RENAMED_KEYS = {"env.d_max": "env.proximity_scale"}


def move_renamed_keys(recorded: DictConfig) -> DictConfig:
    """``recorded`` (a run's config as written then) with the keys renamed since (``RENAMED_KEYS``) moved
    to their new names, in place; returns it."""
    for old, new in RENAMED_KEYS.items():
        parent, leaf = old.rsplit(".", 1)
        node = OmegaConf.select(recorded, parent)
        if isinstance(node, DictConfig) and leaf in node:
            value = node[leaf]
            with open_dict(node):
                del node[leaf]
            OmegaConf.update(recorded, new, value, force_add=True)
    return recorded


def read_recorded_config(path: Path) -> DictConfig:
    """A run's recorded ``config.yaml`` on the schema: keys renamed since moved to their new names
    (``move_renamed_keys``), keys added since at their defaults; OmegaConf's error where it does not fit."""
    return OmegaConf.merge(OmegaConf.structured(Config), move_renamed_keys(OmegaConf.load(path)))


def register_configs() -> None:
    """Register the schema under the name ``config_schema`` and the ``short_dirname`` resolver that
    ``conf/config.yaml`` names sweep dirs with (idempotent)."""
    ConfigStore.instance().store(name="config_schema", node=Config)
    if not OmegaConf.has_resolver("short_dirname"):
        OmegaConf.register_new_resolver("short_dirname", short_dirname)


def program_options(schema: type[Config]) -> DictConfig:
    """The keys that a program's schema (a ``Config`` subclass) adds to ``Config``, as a node of type
    ``schema``.

    Merged after the training config in the program's defaults list (``conf/evaluate.yaml``), it makes
    the root a ``schema``: the program's own keys then take overrides and refuse typos as the training
    keys do. A whole ``schema`` would reset the composed training values to the dataclass defaults."""
    node = OmegaConf.structured(schema)
    with open_dict(node):
        for f in fields(Config):
            del node[f.name]
    return node


def unknown_keys(node: DictConfig, prefix: str = "") -> list[str]:
    """Dotted keys of ``node`` that its schema dataclasses do not declare.

    Hydra's ``+key=value`` adds a key even to a structured config (``force_add``), so a misspelt
    ``+algo.episodez=5`` would be stored and silently ignored; this finds such keys."""
    schema = OmegaConf.get_type(node)
    declared = {f.name for f in fields(schema)} if is_dataclass(schema) else None
    found = []
    for key in node.keys():
        name = f"{prefix}{key}"
        if declared is not None and key not in declared:
            found.append(name)
            continue
        child = node._get_node(key)
        if isinstance(child, DictConfig) and not child._is_none() and not child._is_missing():
            found += unknown_keys(child, f"{name}.")
    return found


def check_known_keys(cfg: DictConfig) -> None:
    """``ValueError`` naming every key the schema does not have (see ``unknown_keys``)."""
    unknown = unknown_keys(cfg)
    if unknown:
        raise ValueError(f"{', '.join(unknown)}: not a config key (a typo? '+' adds keys but the schema in "
                         "ebcadrl/config.py has no such setting); check the spelling")


def check_presets(overrides: Sequence[str], conf_dir: str | Path) -> None:
    """Refuse a list of experiment presets of which more than one sets ``method``: Hydra would merge them
    and the last would silently win (``+experiment=[cadrl,sarl]`` is SARL). A method preset combines with
    modifiers that set no method (``+experiment=[cadrl,smoke]``)."""
    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except HydraException:
        return  # Hydra reports malformed overrides itself
    for override in parsed:
        if override.key_or_group != "experiment" or override.is_sweep_override():
            continue
        names = override.value()
        if not isinstance(names, list):
            continue
        methods = [str(n) for n in names if "method" in _preset(conf_dir, str(n))]
        if len(methods) > 1:
            listed = override.get_value_element_as_str()
            raise ValueError(f"experiment={listed}: presets {', '.join(methods)} each set the method and a "
                             "run has one; combine one of them with modifiers such as smoke")


def _preset(conf_dir: str | Path, name: str) -> dict:
    path = Path(conf_dir) / "experiment" / f"{name}.yaml"
    loaded = OmegaConf.to_container(OmegaConf.load(path)) if path.is_file() else {}
    return loaded if isinstance(loaded, dict) else {}


def to_objects(cfg: DictConfig | Config) -> Config:
    """The typed ``Config`` dataclass tree of a composed DictConfig; ``ValueError`` for keys the schema
    lacks (``check_known_keys``)."""
    if isinstance(cfg, Config):
        return cfg
    check_known_keys(cfg)
    obj: Any = OmegaConf.to_object(cfg)
    return obj


def flatten(node: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys → leaf values of a nested config mapping (``{"a": {"b": 1}}`` → ``{"a.b": 1}``, the
    names Hydra overrides and W&B's config use; lists are leaves)."""
    out: dict[str, Any] = {}
    for key, value in node.items():
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out
