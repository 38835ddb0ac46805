"""Where a policy comes from: a training run (its config and a checkpoint), one of our checkpoints with
a composed config, the authors' release state_dict (its network's shape read off the weights) or the
non-learned ORCA robot, resolved into a ``PolicySource`` that builds the policy for an env; and the
config of the programs that play one (``SourceConfig``: ``ebcadrl.evaluate``, ``ebcadrl.render``)."""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torch import nn

from ebcadrl.compose import compose_config, load_run_config
from ebcadrl.config import Config, program_options, register_configs, to_objects, validate_config
from ebcadrl.models.compiled import FrozenValueNetwork
from ebcadrl.models.release import load_value_network_weights
from ebcadrl.policy.orca_robot import OrcaRobotPolicy
from ebcadrl.runtime import choose_precision
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.training.builders import make_lookahead, make_value_network
from ebcadrl.training.checkpoint import load_checkpoint

SOURCE_KEYS = ("run", "checkpoint", "release", "policy")
ORCA = "orca"  # policy=orca: the ORCA robot, an option of the ``policy`` group in these programs
# Release checkpoints: first-layer input width → the preset whose reward and features they were trained with.
RELEASE_PRESETS = {17: "eb_cadrl", 13: "sarl_gp"}

Policy = Callable[[TensorDictBase], TensorDictBase]


@dataclass
class SourceConfig(Config):
    """A program that plays one policy: its own keys over the training config, which its other
    overrides configure (``entities.child.count=[3,3]``, ``env=circle_crossing``, ``+experiment=…``).

    The policy source is exactly one of ``run``, ``checkpoint`` (alone; with ``run``, another checkpoint
    of that run: ``best``, ``last`` or a path), ``release`` and ``policy=orca``."""

    run: str | None = None  # a training run dir
    checkpoint: str | None = None
    release: str | None = None  # the authors' SARL state_dict
    split: str = "test"
    out: str | None = None  # where results go; default: in the run dir, else under outputs/
    name: str | None = None  # the policy's label (default from the method and the source)
    device: str | None = None  # auto | cpu | cuda[:k]; default trainer.device


def register_source_program(name: str, schema: type[SourceConfig]) -> None:
    """Register what ``conf/<name>.yaml`` composes: the training config's schema, ``<name>_options``
    (the keys ``schema`` adds: ``config.program_options``) and ``policy=orca``."""
    register_configs()
    store = ConfigStore.instance()
    store.store(name=f"{name}_options", node=program_options(schema))
    store.store(group="policy", name=ORCA, node={})  # the lookahead's settings do not apply to ORCA


def source_options(dcfg: DictConfig, choices: Mapping[str, Any]) -> dict[str, str | None]:
    """The ``resolve_source`` options of a program's composed config and its Hydra group ``choices``."""
    return {"run": dcfg.run, "checkpoint": dcfg.checkpoint, "release": dcfg.release, "name": dcfg.name,
            "policy": ORCA if choices.get("policy") == ORCA else None}


def config_overrides(overrides: Sequence[str], schema: type[SourceConfig],
                     also: Collection[str] = ()) -> list[str]:
    """A job's overrides (``hydra.overrides.task``) less the program's own keys (those ``schema`` adds,
    ``policy`` and ``also``): the overrides of the played policy's config, as written."""
    own = {f.name for f in fields(schema)} - {f.name for f in fields(Config)} | {"policy", *also}
    parsed = OverridesParser.create().parse_overrides(list(overrides))
    return [o.input_line for o in parsed if o.key_or_group not in own]


def _has_override(overrides: Sequence[str], key: str) -> bool:
    return any(o.lstrip("+~").split("=", 1)[0] == key for o in overrides)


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
