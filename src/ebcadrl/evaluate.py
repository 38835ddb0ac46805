"""``ebcadrl-evaluate run=<run dir> split=test``: the paper's Table-1 metrics of one policy.

A Hydra app (``conf/evaluate.yaml``): the evaluation's own keys (``EvaluateConfig``) over the training
config, which every other override configures (``entities.child.count=[3,3]``, ``env=circle_crossing``,
``+experiment=sarl_gp``); ``--help`` lists the keys, ``--cfg job`` prints the composed config, and ``-m``
sweeps them (``-m run=a,b split=val,test``, with the launchers of ``conf/hydra/launcher``). Exactly one
policy source:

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
``progress=true|false``. Hydra's grammar quotes a path with ``=`` or ``,`` in it, as sweep job dirs
have: ``"run='multirun/eb_cadrl/<date>/0-seed=1'"``.

Output: ``eval/<split>/episodes.csv`` (one row per episode, ``metrics.CSV_COLUMNS``),
``eval/<split>/metrics.json`` (``metrics.summarize`` keys plus ``env_steps``, ``wall_s``,
``env_steps_per_s``) and ``eval/<split>/info.json`` (source, checkpoint, overrides), under the run dir,
or under ``out`` (default ``outputs/eval/<name>`` for the other sources). An ``out`` folder also gets the
resolved ``config.yaml``, so that ``ebcadrl.report`` treats it as a run. In a run dir, ``eval/test`` is
the training's own test (its ``metrics.json``, ``episodes.csv`` and ``info.json``, which a resumed
finished run reads) and an evaluation never writes there: it writes to ``eval/<split>-episodes=<N>``,
plus ``checkpoint=<choice>`` when one was named and the config overrides, e.g.
``eval/test-episodes=1000`` or ``eval/val-episodes=2,entities.child.count=_2,2_``. ``batch`` and
``device`` name no folder: the scenes and the policy are the same. Hydra writes nothing of its own but
a multirun's ``multirun/evaluate/<date>/multirun.yaml``.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ebcadrl.config import CONF_DIR, Config, short_dirname
from ebcadrl.metric_labels import EVAL_PRINT_METRICS, format_value
from ebcadrl.metrics import EpisodeRecord, write_episodes_csv
from ebcadrl.models.compiled import FrozenValueNetwork
from ebcadrl.runtime import configure_torch, cpu_model, resolve_device
from ebcadrl.training.builders import discount_of, make_env, resolve_precisions
from ebcadrl.training.episodes import evaluate_policy
from ebcadrl.training.loggers import close_logger, log_scalars, make_logger, read_run_id
from ebcadrl.training.output_location import check_output_location, results_printed_above
from ebcadrl.training.policy_sources import (
    Policy,
    PolicySource,
    SourceConfig,
    config_overrides,
    register_source_program,
    resolve_source,
    source_options,
)
from ebcadrl.training.run_summary import play_header, play_title
from ebcadrl.training.sweeps import run_job
from ebcadrl.training.wandb_run import TABLE_SUFFIX, log_csv_table, run_identity
from ebcadrl.wandb_offline import read_offline_run

DEFAULT_EPISODES = {"val": 500, "test": 1000}


@dataclass
class EvaluateConfig(SourceConfig):
    """``ebcadrl.evaluate``'s keys over the training config (the module docstring)."""

    episodes: int | None = None  # default DEFAULT_EPISODES[split]
    batch: int | None = None  # envs stepped together; default min(trainer.eval_num_envs, episodes)
    log: bool = False  # log the metrics and the episodes to the run's logger (W&B: the run's own run)
    progress: bool = True


register_source_program("evaluate", EvaluateConfig)


def overrides_slug(overrides: Sequence[str]) -> str:
    """A folder-name tag for overrides: ``entities.child.count=[3,3]`` → ``entities.child.count=_3,3_``."""
    return re.sub(r"[^A-Za-z0-9._,=+-]", "_", ",".join(overrides))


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


def evaluate(dcfg: DictConfig, choices: Mapping[str, Any], task_overrides: Sequence[str]) -> EvalResult:
    """One evaluation: ``dcfg`` the composed ``EvaluateConfig``, ``choices`` its config-group choices
    and ``task_overrides`` the command line's overrides (``hydra.overrides.task``)."""
    split = dcfg.split
    if split not in DEFAULT_EPISODES:
        raise ValueError(f"split={split}: expected val or test")
    for key in ("episodes", "batch"):
        if dcfg[key] is not None and dcfg[key] < 1:
            raise ValueError(f"{key}={dcfg[key]}: must be >= 1")
    if dcfg.out is not None:
        check_output_location(dcfg.out, "out", create=False)
    overrides = config_overrides(task_overrides, EvaluateConfig)
    source = resolve_source(source_options(dcfg, choices), overrides)
    cfg = source.cfg
    episodes = dcfg.episodes or DEFAULT_EPISODES[split]
    batch = min(dcfg.batch or cfg.trainer.eval_num_envs, episodes)
    device = resolve_device(dcfg.device or cfg.trainer.device)
    configure_torch(cfg.trainer.threads, cfg.seed)
    precisions = resolve_precisions(cfg, device)
    what = f"{split}, {episodes} episodes"
    print(play_header(source, what, device=str(device), batch=batch), flush=True)
    result = evaluate_source(source, split=split, episodes=episodes, batch=batch, device=device,
                             progress=dcfg.progress)
    s = result.summary
    # the results are printed before anything is written, so that a failed write loses none of them
    print(format_summary(s, play_title(source, what)))
    print(f"  wall {s['wall_s']:.1f} s, {int(s['env_steps'])} env steps, "
          f"{s['env_steps_per_s']:.0f} env steps/s (batch {batch}, {device}"
          f"{f'; value network {result.acting}' if result.acting else ''})", flush=True)
    info = {"source": source.kind, "name": source.name, "method": cfg.method, "weights": source.weights,
            "run": source.run_dir, "training_episode": source.episode, "split": split, "episodes": episodes,
            "batch": batch, "device": str(device), "cpu": cpu_model(),
            "precision": precisions["policy.precision"], "acting": result.acting,
            "overrides": list(overrides)}
    with results_printed_above(dcfg.out):
        out_dir = output_dir(source, split, overrides, dcfg.out, episodes, dcfg.checkpoint)
        write_results(result, out_dir, info)
    print(f"  wrote {out_dir}/episodes.csv, metrics.json")
    if dcfg.log:
        log_results(source, result, source.run_dir or out_dir.parent.parent)
    return result


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="evaluate")
def main(dcfg: DictConfig) -> None:
    """The console script ``ebcadrl-evaluate`` (and ``python -m ebcadrl.evaluate``): a refused argument
    ends a single run with one line; in a multirun it is recorded and the sweep goes on."""
    hc = HydraConfig.get()
    run_job("ebcadrl.evaluate", hc, lambda: evaluate(dcfg, hc.runtime.choices, hc.overrides.task),
            refusals=(ValueError,), failed=None)


if __name__ == "__main__":
    main()
