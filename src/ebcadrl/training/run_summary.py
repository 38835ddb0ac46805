"""What a training run says first and last: a header (run dir, method and presets, scene, phases with
their sizes, device, threads, precision) and a footer (where its results are, and how to upload an
offline W&B run); and the line the programs that play a policy (``ebcadrl.evaluate``,
``ebcadrl.render``) start with."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ebcadrl.config import Config
from ebcadrl.sim.entities import TYPE_NAMES
from ebcadrl.training.policy_sources import PolicySource


def _count(count: list[int]) -> str:
    lo, hi = count
    return str(lo) if lo == hi else f"{lo}–{hi}"


def _presets(choices: Mapping[str, Any]) -> str:
    """``experiment=eb_cadrl, recipe=fast`` from Hydra's group choices (the preset groups only)."""
    picked = [f"{group}={value}" for group, value in choices.items()
              if group in ("experiment", "recipe", "study") and value]
    return ", ".join(picked) or "none"


def _threads(n: int) -> str:
    return f"{n} thread{'s' if n > 1 else ''}"


def scene_line(cfg: Config) -> str:
    """The scene in one line: the scenario, its size, the crowd per type, walls, step and time limit."""
    env = cfg.env
    crowd = ", ".join(f"{_count(getattr(cfg.entities, name).count)} {name}" for name in TYPE_NAMES)
    walls = env.scenario.walls.count
    return (f"{env.scenario.kind} {env.scenario.square_width:g} m, {crowd}"
            f"{f', {walls} walls' if walls else ''}; {env.time_step:g} s steps, {env.time_limit:g} s limit")


def run_header(cfg: Config, run_dir: Path, *, device: str,
               choices: Mapping[str, Any] | None = None) -> list[str]:
    """The lines a run starts with, from its config once ``auto`` precisions are resolved
    (``builders.resolve_precisions``). ``device``: the resolved device; ``choices``: Hydra's
    config-group choices."""
    env, a, t = cfg.env, cfg.algo, cfg.trainer
    scene = scene_line(cfg)
    rl = (f"RL {a.episodes} episodes × {a.updates_per_episode} updates of {a.batch_size} on {env.num_envs} "
          f"envs, ε {a.eps_start:g} → {a.eps_end:g} over {a.eps_decay_episodes}")
    evaluation = (f"validation every {t.val_every_episodes} episodes on {t.val_episodes} scenes, test on "
                  f"{t.test_episodes}")
    return [
        f"run dir: {run_dir}",
        f"method: {cfg.method} (presets: {_presets(choices or {})}), seed {cfg.seed}",
        f"scene: {scene}",
        f"phases: imitation {a.il_episodes} demonstrations × {a.il_epochs} epochs; {rl}; {evaluation}",
        f"device: {device}, {_threads(t.threads)}; precision: acting "
        f"{cfg.policy.precision}, updates {cfg.algo.precision}",
    ]


def play_title(source: PolicySource, what: str) -> str:
    """``<name> [<source>] — <what>``: the policy a program plays and on what (``what``: ``test, 1000
    episodes``; ``test scene 3``)."""
    return f"{source.name} [{source.describe()}] — {what}"


def play_header(source: PolicySource, what: str, *, device: str, batch: int | None = None) -> str:
    """The line a program that plays a policy starts with, once ``auto`` precisions are resolved:
    ``play_title``, the method, the scene (``scene_line``), the envs stepped together (``batch``, when
    given), the device, the threads and the acting precision."""
    cfg = source.cfg
    batched = f"batch {batch}, " if batch is not None else ""
    return (f"{play_title(source, what)}: method {cfg.method}; {scene_line(cfg)}; {batched}{device}, "
            f"{_threads(cfg.trainer.threads)}, {cfg.policy.precision}")


def run_footer(run_dir: Path) -> list[str]:
    """The lines a run ends with: where its metrics, checkpoints, test and W&B files are."""
    lines = [f"results in {run_dir}:"]
    for rel, what in (("metrics", "train.csv, val.csv"), ("eval/test", "metrics.json, episodes.csv"),
                      ("checkpoints", "best.pt, last.pt, imitation.pt")):
        if (run_dir / rel).is_dir():
            lines.append(f"  {rel}/ ({what})")
    offline = sorted((run_dir / "wandb").glob("offline-run-*"))
    if offline:
        lines.append(f"  W&B offline run: {offline[-1]}; upload with: wandb sync {offline[-1]}")
    return lines
