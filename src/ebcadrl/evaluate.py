"""``python -m ebcadrl.evaluate run=<run dir> split=test``: the paper's Table-1 metrics of one policy.

Arguments are ``key=value`` pairs, Hydra style. Exactly one policy source:

====================  ===============================================================================
``run=<dir>``         a training run: its ``config.yaml`` and ``checkpoints/best.pt`` (else ``last.pt``);
                      ``checkpoint=best|last|<path>`` picks another checkpoint of that config
``checkpoint=<path>`` one of our checkpoints (``{"value_network": state_dict, "method": …}``) with the
                      config composed from ``conf/`` and the overrides (``+experiment=<preset>``)
``release=<path>``    the authors' SARL state_dict: 17 inputs (EB-CADRL) or 13 (SARL-GP), detected from
                      the weights, with the paper's config and that method's preset (reward included)
``policy=orca``       the non-learned ORCA robot
====================  ===============================================================================

Options: ``split=val|test`` (default test), ``episodes=N`` (default 500 val / 1000 test), ``batch=B``
(envs stepped together; default ``min(trainer.eval_num_envs, N)``), ``device=auto|cpu|cuda[:k]``,
``out=<dir>``, ``name=<label>``, ``log=true|false`` (log ``<split>/…`` and the episodes to the run's
logger: a run's own W&B run, re-attached by its id; a new ``evaluate`` W&B run for other sources),
``progress=true|false``. Every other argument is a Hydra override of the config, e.g.
``entities.child.count=[3,3]``, ``env=circle_crossing``, ``+experiment=sarl_gp``.

Output: ``eval/<split>/episodes.csv`` (one row per episode, ``metrics.CSV_COLUMNS``),
``eval/<split>/metrics.json`` (``metrics.summarize`` keys plus ``env_steps``, ``wall_s``,
``env_steps_per_s``) and ``eval/<split>/info.json`` (source, checkpoint, overrides), under the run dir,
or under ``out`` (default ``outputs/eval/<name>`` for the other sources). An ``out`` folder also gets the
resolved ``config.yaml``, so that ``ebcadrl.report`` treats it as a run. In a run dir, ``eval/test`` is
the training's own test (its ``metrics.json``, ``episodes.csv`` and ``info.json``, which a resumed
finished run reads) and an evaluation never writes there: it writes to ``eval/<split>-episodes=<N>``,
plus ``checkpoint=<choice>`` when one was named and the config overrides, e.g.
``eval/test-episodes=1000`` or ``eval/val-episodes=2,entities.child.count=_2,2_``. ``batch`` and
``device`` name no folder: the scenes and the policy are the same.
"""

from __future__ import annotations

import json
import re
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException
from tensordict import TensorDictBase
from torch import nn

from ebcadrl.config import (
    CONF_DIR,
    Config,
    check_known_keys,
    check_presets,
    register_configs,
    short_dirname,
    to_objects,
    validate_config,
)
from ebcadrl.metric_labels import EVAL_PRINT_METRICS, format_value
from ebcadrl.metrics import EpisodeRecord, write_episodes_csv
from ebcadrl.models.compiled import FrozenValueNetwork
from ebcadrl.models.release import load_value_network_weights
from ebcadrl.policy.orca_robot import OrcaRobotPolicy
from ebcadrl.runtime import choose_precision, configure_torch, cpu_model, resolve_device
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.training.builders import (
    discount_of,
    make_env,
    make_lookahead,
    make_value_network,
    resolve_precisions,
)
from ebcadrl.training.checkpoint import load_checkpoint
from ebcadrl.training.evaluation import evaluate_policy
from ebcadrl.training.loggers import close_logger, log_scalars, make_logger, read_run_id
from ebcadrl.training.wandb_run import TABLE_SUFFIX, log_csv_table, run_identity
from ebcadrl.wandb_offline import read_offline_run

SOURCE_KEYS = ("run", "checkpoint", "release", "policy")
DEFAULT_EPISODES = {"val": 500, "test": 1000}
EVAL_OPTIONS = {
    "run": None, "checkpoint": None, "release": None, "policy": None, "split": "test", "episodes": None,
    "batch": None, "device": None, "out": None, "name": None, "log": "false", "progress": "true",
}
# Release checkpoints: first-layer input width → the preset whose reward and features they were trained with.
RELEASE_PRESETS = {17: "eb_cadrl", 13: "sarl_gp"}
_MISSING = object()

Policy = Callable[[TensorDictBase], TensorDictBase]


# ------------------------------------------------------------------------------------------- arguments
def split_arguments(
    argv: Sequence[str], options: Mapping[str, str | None]
) -> tuple[dict[str, str | None], list[str]]:
    """Split ``key=value`` arguments into this command's ``options`` (defaults filled in) and the
    remaining config overrides (Hydra syntax, including ``+key=…`` and ``~key``)."""
    values = dict(options)
    overrides = []
    for arg in argv:
        if arg.startswith("~"):
            overrides.append(arg)
            continue
        key, sep, value = arg.partition("=")
        if not sep or not key:
            raise ValueError(f"argument {arg!r}: expected key=value (e.g. split=test)")
        if key in options:
            values[key] = value
        else:
            overrides.append(arg)
    return values, overrides


def parse_bool(key: str, value: str | None) -> bool:
    """``true``/``false`` (also 1/0, yes/no) of argument ``key``."""
    text = str(value).strip().lower()
    if text in ("true", "1", "yes", "on"):
        return True
    if text in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"{key}={value!r}: expected true or false")


def parse_int(key: str, value: str | None, *, minimum: int = 1) -> int:
    """An integer argument ``key`` >= ``minimum``."""
    try:
        number = int(str(value))
    except ValueError:
        raise ValueError(f"{key}={value!r}: expected an integer") from None
    if number < minimum:
        raise ValueError(f"{key}={number}: must be >= {minimum}")
    return number


def parse_float(key: str, value: str | None, *, minimum: float = 0.0) -> float:
    """A float argument ``key`` >= ``minimum``."""
    try:
        number = float(str(value))
    except ValueError:
        raise ValueError(f"{key}={value!r}: expected a number") from None
    if not number >= minimum:
        raise ValueError(f"{key}={number}: must be >= {minimum}")
    return number


def overrides_slug(overrides: Sequence[str]) -> str:
    """A folder-name tag for overrides: ``entities.child.count=[3,3]`` → ``entities.child.count=_3,3_``."""
    return re.sub(r"[^A-Za-z0-9._,=+-]", "_", ",".join(overrides))


# ---------------------------------------------------------------------------------------------- config
def compose_config(overrides: Sequence[str]) -> DictConfig:
    """The config of ``conf/config.yaml`` with Hydra ``overrides`` (full grammar, schema-checked)."""
    register_configs()
    check_presets(overrides, CONF_DIR)
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return compose(config_name="config", overrides=list(overrides))
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(f"config overrides {list(overrides)}: {err}") from err


def apply_overrides(dcfg: DictConfig, overrides: Sequence[str]) -> DictConfig:
    """Apply Hydra-syntax overrides to an already composed config (a run's ``config.yaml``).

    ``key=value`` / ``+key=value`` set a value, ``~key`` deletes one, and ``group=option`` for a config
    group of ``conf/`` (``entities=crowdnav``, ``env=circle_crossing``) replaces that whole node by the
    composed group option, as selecting it in Hydra would. Sweeps and experiment presets are refused: a
    run's config already fixes its method.
    """
    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except HydraException as err:
        raise ValueError(f"overrides {list(overrides)}: {err}") from err
    for override in parsed:
        try:
            _apply_override(dcfg, override)
        except OmegaConfBaseException as err:
            raise ValueError(f"override {override.input_line!r}: {err}") from err
    return dcfg


def _apply_override(dcfg: DictConfig, override: Override) -> None:
    """One parsed override (see ``apply_overrides``), in place."""
    key, line = override.key_or_group, override.input_line
    if override.is_sweep_override():
        raise ValueError(f"override {line!r}: evaluation takes one value, not a sweep")
    if key == "experiment":
        raise ValueError(f"override {line!r}: a run's config.yaml already fixes its method; use "
                         "checkpoint=<path> +experiment=<preset> to evaluate a checkpoint under a preset")
    if override.is_delete():
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(dcfg, parent) if parent else dcfg
        if node is None or leaf not in node:
            raise ValueError(f"override {line!r}: no key {key!r} in the run's config")
        with open_dict(node):
            del node[leaf]
        return
    value = override.value()
    if "." not in key and isinstance(value, str) and (Path(CONF_DIR) / key / f"{value}.yaml").is_file():
        dcfg[key] = compose_config([f"{key}={value}"])[key]  # the group option with its own defaults
        return
    if not override.is_add() and OmegaConf.select(dcfg, key, default=_MISSING) is _MISSING:
        raise ValueError(f"override {line!r}: no key {key!r} in the run's config (+{key}=… adds one)")
    OmegaConf.update(dcfg, key, value, merge=True, force_add=override.is_add())


def load_run_config(run_dir: Path, overrides: Sequence[str]) -> DictConfig:
    """A run's ``config.yaml``, checked against the schema, with ``overrides`` applied."""
    path = run_dir / "config.yaml"
    if not path.is_file():
        raise ValueError(f"run={run_dir}: no config.yaml there (is it a training run directory?)")
    register_configs()
    schema = OmegaConf.structured(Config)
    try:
        dcfg = OmegaConf.merge(schema, OmegaConf.load(path))
    except Exception as err:  # OmegaConf raises several error types; name the file in all of them
        raise ValueError(f"run={run_dir}: config.yaml does not fit the config schema: {err}") from err
    dcfg = apply_overrides(dcfg, overrides)
    check_known_keys(dcfg)  # a '+key=…' the schema lacks
    return OmegaConf.merge(schema, dcfg)  # re-check the overridden values' types


def _has_override(overrides: Sequence[str], key: str) -> bool:
    return any(o.lstrip("+~").split("=", 1)[0] == key for o in overrides)


# --------------------------------------------------------------------------------------------- sources
@dataclass
class PolicySource:
    """Where a policy comes from and the config it runs under.

    kind: ``run`` | ``checkpoint`` | ``release`` | ``orca``. dcfg: the resolved config (written as
    ``config.yaml`` outside run dirs); cfg: its typed ``Config``. weights: the checkpoint file (None for
    ORCA); state: the value-network state_dict read from it (None for ORCA and releases, whose weights
    come through ``model.init_from``). run_dir: the run (``run`` sources). episode: the training episode
    of the checkpoint (the logging step), when known.
    """

    kind: str
    name: str
    dcfg: DictConfig
    cfg: Config
    weights: Path | None = None
    state: Mapping[str, torch.Tensor] | None = None
    run_dir: Path | None = None
    episode: int | None = None

    @property
    def action_mode(self) -> str:
        """``velocity`` for the ORCA robot, ``discrete`` (81 actions) for value-network policies."""
        return "velocity" if self.kind == "orca" else "discrete"

    def make_policy(self, env: CrowdNavEnv) -> Policy:
        """The greedy policy for ``env`` (built with ``action_mode``) on ``env``'s device."""
        if self.kind == "orca":
            return OrcaRobotPolicy(self.cfg.env.orca, time_step=self.cfg.env.time_step)
        return make_lookahead(self.cfg, self.value_network(env.device), env)

    def value_network(self, device: torch.device) -> nn.Module:
        """The value network with this source's weights, in eval mode; with ``policy.compile`` a
        compiled copy with frozen weights in ``policy.precision``, run by ``policy.kernel``."""
        net = make_value_network(self.cfg, device)
        if self.state is not None:
            load_value_network_weights(net, self.state)
        net.eval()
        if not self.cfg.policy.compile:
            return net
        precision = choose_precision("policy.precision", self.cfg.policy.precision, device).chosen
        return FrozenValueNetwork(net, precision, kernel=self.cfg.policy.kernel)

    def describe(self) -> str:
        """One line naming the source, for logs."""
        if self.kind == "orca":
            return "ORCA robot"
        episode = f", episode {self.episode}" if self.episode is not None else ""
        if self.run_dir is not None and self.weights is not None:
            return f"run {self.run_dir}, {self.weights.name}{episode}"
        return f"{self.kind} {self.weights}{episode}"


def _run_checkpoint(run_dir: Path, choice: str | None) -> Path:
    ckpts = run_dir / "checkpoints"
    if choice in (None, "best"):
        for name in (("best.pt", "last.pt") if choice is None else ("best.pt",)):
            if (ckpts / name).is_file():
                return ckpts / name
        raise ValueError(f"run={run_dir}: no checkpoints/best.pt" + (" or last.pt" if choice is None else ""))
    if choice == "last":
        if not (ckpts / "last.pt").is_file():
            raise ValueError(f"run={run_dir}: no checkpoints/last.pt")
        return ckpts / "last.pt"
    path = Path(choice)
    if not path.is_file():
        raise ValueError(f"checkpoint={choice}: not best, last or an existing file")
    return path


def _read_checkpoint(path: Path, method: str) -> tuple[Mapping[str, torch.Tensor], int | None]:
    """A training checkpoint's value-network state_dict and training episode; checks its method."""
    try:
        state = load_checkpoint(path)
    except Exception as err:
        raise ValueError(f"checkpoint={path}: cannot load it with weights_only=True: {err}") from err
    if not isinstance(state.get("value_network"), Mapping):
        raise ValueError(f"checkpoint={path}: no 'value_network' state_dict (keys: {sorted(state)[:12]}); "
                         "for the authors' checkpoints use release=<path>")
    saved = state.get("method")
    if saved is not None and saved != method:
        raise ValueError(
            f"checkpoint={path} is from method {saved!r} but the config is {method!r}: pass "
            f"+experiment={saved} (with the run's other overrides)"
        )
    episode = state.get("episode", state.get("counters", {}).get("episodes"))
    return state["value_network"], (int(episode) if episode is not None else None)


def _release_model_overrides(path: Path) -> tuple[int, dict[str, Any]]:
    """Input width and ``model`` settings (widths, entity_type) read off a release state_dict."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise ValueError(f"release={path}: cannot load it with weights_only=True: {err}") from err
    if not isinstance(state, Mapping) or "mlp1.0.weight" not in state:
        raise ValueError(f"release={path}: not a SARL release state_dict (no mlp1.0.weight)")

    def widths(module: str) -> list[int]:
        weights = [k for k in state if k.startswith(f"{module}.") and k.endswith(".weight")]
        index = sorted(int(k.split(".")[1]) for k in weights)
        return [int(state[f"{module}.{i}.weight"].shape[0]) for i in index]

    input_dim = int(state["mlp1.0.weight"].shape[1])
    if input_dim not in RELEASE_PRESETS:
        raise ValueError(f"release={path}: first layer takes {input_dim} inputs; expected 17 (EB-CADRL, "
                         "with the entity type) or 13 (SARL-GP)")
    mlp1 = widths("mlp1")
    model = {
        "name": "sarl", "entity_type": input_dim == 17, "mlp1": mlp1, "mlp2": widths("mlp2"),
        "attention": widths("attention")[:-1], "mlp3": widths("mlp3")[:-1],
        "with_global_state": int(state["attention.0.weight"].shape[1]) == 2 * mlp1[-1],
        "init_from": str(path.resolve()),
    }
    return input_dim, model


def _finish(dcfg: DictConfig) -> tuple[DictConfig, Config]:
    cfg = to_objects(dcfg)
    validate_config(cfg)
    return dcfg, cfg


def resolve_source(options: Mapping[str, str | None], overrides: Sequence[str]) -> PolicySource:
    """The ``PolicySource`` named by the ``run`` / ``checkpoint`` / ``release`` / ``policy`` options."""
    run, ckpt, release, policy = (options.get(k) for k in SOURCE_KEYS)
    if policy is not None and policy != "orca":
        raise ValueError(f"policy={policy}: the only non-learned policy is policy=orca")
    named = [k for k, v in (("run", run), ("release", release), ("policy", policy)) if v is not None]
    if ckpt is not None and run is None:
        named.append("checkpoint")
    if len(named) != 1:
        raise ValueError(
            "name exactly one policy source: run=<run dir>, checkpoint=<path>, release=<path> or policy=orca"
            + (f" (got {', '.join(named)})" if named else "")
        )
    name = options.get("name")
    if run is not None:
        run_dir = Path(run)
        if not run_dir.is_dir():
            raise ValueError(f"run={run}: not a directory")
        dcfg = load_run_config(run_dir, overrides)
        dcfg.model.init_from = None  # the checkpoint holds the weights
        dcfg, cfg = _finish(dcfg)
        weights = _run_checkpoint(run_dir, ckpt)
        state, episode = _read_checkpoint(weights, cfg.method)
        return PolicySource("run", name or f"{cfg.method}-{run_dir.name}", dcfg, cfg, weights, state, run_dir,
                            episode)
    if ckpt is not None:
        weights = Path(ckpt)
        if not weights.is_file():
            raise ValueError(f"checkpoint={ckpt}: no such file")
        dcfg = compose_config([*overrides, "model.init_from=null"])
        dcfg, cfg = _finish(dcfg)
        state, episode = _read_checkpoint(weights, cfg.method)
        return PolicySource("checkpoint", name or f"{cfg.method}-{weights.stem}", dcfg, cfg, weights, state,
                            episode=episode)
    if release is not None:
        weights = Path(release)
        if not weights.is_file():
            raise ValueError(f"release={release}: no such file")
        input_dim, model = _release_model_overrides(weights)
        preset = RELEASE_PRESETS[input_dim]
        extra = [] if _has_override(overrides, "experiment") else [f"+experiment={preset}"]
        dcfg = compose_config([*extra, *overrides])
        dcfg.model = OmegaConf.merge(dcfg.model, model)
        dcfg.method = f"release_{dcfg.method}"
        dcfg, cfg = _finish(dcfg)
        return PolicySource("release", name or f"release-{weights.stem}", dcfg, cfg, weights)
    dcfg = compose_config(overrides)
    dcfg.method = "orca"
    dcfg, cfg = _finish(dcfg)
    return PolicySource("orca", name or "orca", dcfg, cfg)


# ------------------------------------------------------------------------------------------ evaluation
@dataclass
class EvalResult:
    """Records (scene order), the summary (``summarize`` keys, ``env_steps``, ``wall_s``,
    ``env_steps_per_s``), how the value network ran (``acting_description``) and where they were
    written."""

    records: list[EpisodeRecord]
    summary: dict[str, float]
    out_dir: Path | None = None
    acting: str = ""


def acting_description(policy: Policy, cfg: Config) -> str:
    """How ``policy`` values its candidates, for logs: e.g. ``bfloat16, frozen, amx kernel``,
    ``float32, eager``; empty for a policy without a value network (the ORCA robot)."""
    net = getattr(policy, "value_network", None)
    if net is None:
        return ""
    if isinstance(net, FrozenValueNetwork):
        return f"{net.precision}, frozen, {net.kernel} kernel"
    return f"{cfg.policy.precision}, eager"


def evaluate_source(
    source: PolicySource, *, split: str, episodes: int, batch: int, device: torch.device,
    progress: bool = True,
) -> EvalResult:
    """Play scenes ``0 … episodes − 1`` of ``split`` with ``source``'s greedy policy, ``batch`` at a time."""
    cfg = source.cfg
    env = make_env(cfg, split=split, num_envs=batch, device=device, action_mode=source.action_mode)
    policy = source.make_policy(env)
    start = time.perf_counter()
    records, summary = evaluate_policy(
        env, policy, episodes, discount=discount_of(cfg), ws_weights=asdict(cfg.trainer.ws),
        progress=progress, desc=f"{source.name} {split}",
    )
    wall = time.perf_counter() - start
    summary["wall_s"] = wall
    summary["env_steps_per_s"] = summary["env_steps"] / max(wall, 1e-9)
    return EvalResult(records, summary, acting=acting_description(policy, cfg))


def write_results(result: EvalResult, out_dir: Path, info: Mapping[str, Any]) -> Path:
    """``episodes.csv``, ``metrics.json`` and ``info.json`` in ``out_dir``; returns ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_episodes_csv(result.records, out_dir / "episodes.csv")
    (out_dir / "metrics.json").write_text(json.dumps(result.summary, indent=2, allow_nan=True))
    (out_dir / "info.json").write_text(json.dumps(dict(info), indent=2, default=str))
    result.out_dir = out_dir
    return out_dir


def run_eval_tag(split: str, episodes: int, checkpoint: str | None, overrides: Sequence[str]) -> str:
    """The ``eval/`` folder name of an evaluation in a run dir: never ``eval/test``, the training's own
    test, but the split, the episodes, a named checkpoint and the overrides (module docstring)."""
    parts = [f"episodes={episodes}", *([f"checkpoint={Path(checkpoint).stem}"] if checkpoint else []),
             *overrides]
    return short_dirname(f"{split}-{overrides_slug(parts)}")


def output_dir(source: PolicySource, split: str, overrides: Sequence[str], out: str | None,
               episodes: int, checkpoint: str | None = None) -> Path:
    """Where results go (see the module docstring); writes ``config.yaml`` for non-run sources."""
    if source.kind == "run" and out is None:
        assert source.run_dir is not None
        return source.run_dir / "eval" / run_eval_tag(split, episodes, checkpoint, overrides)
    tag = f"{split}-{overrides_slug(overrides)}" if overrides and source.kind == "run" else split
    base = Path(out) if out is not None else Path("outputs") / "eval" / (
        source.name + (f"-{overrides_slug(overrides)}" if overrides else ""))
    base.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(source.dcfg, base / "config.yaml", resolve=True)  # makes the folder a run for reports
    return base / "eval" / tag


def _training_run(run_dir: Path | None) -> dict[str, Any] | None:
    """The W&B run a training run dir logged to (``wandb_run_id.txt``, written by the trainer):
    ``{"id", "group", "name"}``, group and name from its offline file when there is one (an online
    run's are on the server already); ``None`` when the run never logged to W&B."""
    run_id = read_run_id(run_dir) if run_dir is not None else None
    if run_id is None:
        return None
    found: dict[str, Any] = {"id": run_id, "group": None, "name": None}
    for path in sorted(Path(run_dir, "wandb").glob(f"offline-run-*-{run_id}")):
        offline = read_offline_run(path)
        found.update(group=offline.group or None, name=offline.name or None)
        break
    return found


def log_key_prefix(out_dir: Path) -> str:
    """The W&B key prefix of an evaluation written to ``out_dir``: its folder name (``test``, or
    ``test-<overrides>`` for another scenario, so that the run's own test keys are never overwritten),
    with characters W&B keys do not take replaced by ``_``."""
    return re.sub(r"[^\w-]+", "_", out_dir.name).strip("_")


def log_results(source: PolicySource, result: EvalResult, log_dir: Path) -> None:
    """``<prefix>/<metric>`` scalars and ``<prefix>/episode_table`` to the source's logger, at the
    checkpoint's training episode (``<prefix>/step``); ``prefix`` is ``log_key_prefix(result.out_dir)``.

    A training run that logged to W&B gets them in that same W&B run (the evaluation of that run);
    other sources get a new run of ``job_type`` ``evaluate``."""
    cfg = source.cfg
    assert result.out_dir is not None, "write_results first"
    prefix = log_key_prefix(result.out_dir)
    training = _training_run(source.run_dir) if cfg.logger.backend == "wandb" else None
    name = cfg.logger.name or f"{cfg.method}-{log_dir.name}"  # the trainer's default, for a run dir
    if training is not None:
        logger = make_logger(
            cfg.logger.backend, log_dir, name=training["name"] or name, mode=cfg.logger.mode,
            project=cfg.logger.project, group=training["group"], run_id=training["id"],
        )
    else:
        identity = run_identity(cfg.method, job_type="evaluate", group=cfg.logger.group)
        logger = make_logger(
            cfg.logger.backend, log_dir, name=name,
            mode=cfg.logger.mode, project=cfg.logger.project, group=identity.group, config=asdict(cfg),
            job_type=identity.job_type, tags=identity.tags,
        )
    step = source.episode or 0
    try:
        log_scalars(logger, {f"{prefix}/{k}": v for k, v in result.summary.items()}, step=step)
        log_csv_table(logger, f"{prefix}/{TABLE_SUFFIX}", result.out_dir / "episodes.csv", step=step)
    finally:
        close_logger(logger)


def format_summary(summary: Mapping[str, float], title: str) -> str:
    """The Table-1 row (and danger time, WS) as aligned text lines with 95% intervals."""
    lines = [title]
    for m in EVAL_PRINT_METRICS:
        value = format_value(summary.get(m.key, float("nan")), m.digits)
        lo, hi = summary.get(f"{m.key}_lo"), summary.get(f"{m.key}_hi")
        interval = f"[{format_value(lo, m.digits)}, {format_value(hi, m.digits)}]" if lo is not None else ""
        lines.append(f"  {m.label:<12} {value:>8}  {interval:<18} {m.unit}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> EvalResult:
    """The command line (see the module docstring)."""
    options, overrides = split_arguments(sys.argv[1:] if argv is None else argv, EVAL_OPTIONS)
    split = options["split"]
    if split not in DEFAULT_EPISODES:
        raise ValueError(f"split={split}: expected val or test")
    source = resolve_source(options, overrides)
    cfg = source.cfg
    episodes = parse_int("episodes", options["episodes"]) if options["episodes"] else DEFAULT_EPISODES[split]
    batch = parse_int("batch", options["batch"]) if options["batch"] else cfg.trainer.eval_num_envs
    batch = min(batch, episodes)
    device = resolve_device(options["device"] or cfg.trainer.device)
    configure_torch(cfg.trainer.threads, cfg.seed)
    precisions = resolve_precisions(cfg, device)
    result = evaluate_source(source, split=split, episodes=episodes, batch=batch, device=device,
                             progress=parse_bool("progress", options["progress"]))
    out_dir = output_dir(source, split, overrides, options["out"], episodes, options["checkpoint"])
    info = {"source": source.kind, "name": source.name, "method": cfg.method, "weights": source.weights,
            "run": source.run_dir, "training_episode": source.episode, "split": split, "episodes": episodes,
            "batch": batch, "device": str(device), "cpu": cpu_model(),
            "precision": precisions["policy.precision"], "acting": result.acting,
            "overrides": list(overrides)}
    write_results(result, out_dir, info)
    s = result.summary
    print(format_summary(s, f"{source.name} [{source.describe()}] — {split}, {episodes} episodes"))
    print(f"  wall {s['wall_s']:.1f} s, {int(s['env_steps'])} env steps, "
          f"{s['env_steps_per_s']:.0f} env steps/s (batch {batch}, {device}"
          f"{f'; value network {result.acting}' if result.acting else ''})")
    print(f"  wrote {out_dir}/episodes.csv, metrics.json")
    if parse_bool("log", options["log"]):
        log_results(source, result, source.run_dir or out_dir.parent.parent)
    return result


def cli() -> None:
    """The console script ``ebcadrl-evaluate`` (and ``python -m ebcadrl.evaluate``): a bad argument exits with
    one line."""
    try:
        main()
    except ValueError as err:
        sys.exit(f"ebcadrl.evaluate: {err}")


if __name__ == "__main__":
    cli()
