"""The run dir's contract: a run records its config once; a later command into the same dir continues
that run (``resume=true``), discards it (``overwrite=true``) or is refused, before it writes anything.

``resume=true`` compares the requested config with the recorded ``config.yaml`` key by key. Only the
keys in ``RESUME_MUTABLE`` may differ (how the run is watched and executed, not what it computes), and
``algo.episodes`` may grow (train further) but not shrink; any other change (model, reward, env,
entities, algo, seed, method, …) is refused with each key and both values. A run dir without a run
(no ``config.yaml``, checkpoint or metrics) starts a new run, with ``resume=true`` too (a relaunched
sweep finds some jobs done, some never started), and says so in the log.

Hydra writes ``<run dir>/.hydra/`` before the task function runs, so a refused command would already
have replaced the run's record there. ``conf/config.yaml`` therefore sets ``hydra.output_subdir: null``
and ``record_run`` writes the same three files (``config.yaml``, ``hydra.yaml``, ``overrides.yaml``)
once the contract has been checked: a refused command changes neither ``config.yaml`` nor ``.hydra/``.
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from ebcadrl.config import flatten, read_recorded_config
from ebcadrl.training.checkpoint import write_text_atomic

INFO_FILE = "info.json"  # every launch's machine and runtime choices, oldest first

log = logging.getLogger(__name__)

# The keys a resumed run may change: every other key shapes what the run computes. A key ending in "."
# covers its whole group.
RESUME_MUTABLE = (
    "resume",  # the command's own switches
    "overwrite",
    "logger.",  # how the run is watched
    "trainer.progress",
    "trainer.threads",  # where and how fast it runs
    "trainer.device",
    "trainer.portable_checkpoint",  # an extra copy of each checkpoint
    # execution only: autocast precision, compilation and kernels (a run started with
    # policy.precision=bfloat16 resumes with policy.precision=auto; config.yaml then says auto)
    "policy.precision",
    "algo.precision",
    "policy.compile",
    "policy.kernel",
    "algo.compile",
    "env.orca.compile",
    "env.orca.kernel",
)
# Keys a resumed run may raise but not lower: more RL episodes continue the same run.
RESUME_GROWING = ("algo.episodes",)
# Command switches: not part of the run, recorded as false in config.yaml.
SWITCHES = ("resume", "overwrite")
# What a training run writes into its dir; overwrite=true removes exactly these.
RUN_ARTEFACTS = ("config.yaml", INFO_FILE, "wandb_run_id.txt", ".hydra", "checkpoints", "metrics", "eval",
                 "wandb", "csv", "tensorboard")


class RunDirError(ValueError):
    """The run dir's contract refuses the command (the message says why and what to do)."""


def holds_run(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds (part of) a training run: its config, a checkpoint or metrics."""
    ckpts = run_dir / "checkpoints"
    return ((run_dir / "config.yaml").is_file() or (run_dir / "metrics").is_dir()
            or (ckpts.is_dir() and any(ckpts.iterdir())))


def as_settings(dcfg: DictConfig) -> dict[str, Any]:
    """The resolved config as dotted keys → values."""
    container = OmegaConf.to_container(dcfg, resolve=True)
    assert isinstance(container, dict)
    return flatten(container)


def recorded_config(run_dir: Path) -> DictConfig:
    """The run's ``config.yaml`` on the schema (keys added to the schema since it was written take their
    defaults); ``RunDirError`` if it is missing or does not fit."""
    path = run_dir / "config.yaml"
    if not path.is_file():
        raise RunDirError(f"{run_dir} holds a run but no config.yaml to check resume=true against: restore "
                          "it, or pass overwrite=true to discard the run")
    try:
        return read_recorded_config(path)
    except Exception as err:  # OmegaConf raises several error types; name the file in all of them
        raise RunDirError(f"{path} does not fit the config schema ({err}); pass overwrite=true to discard "
                          "the run") from None


def config_changes(recorded: DictConfig, requested: DictConfig) -> dict[str, tuple[Any, Any]]:
    """``{key: (recorded value, requested value)}`` of every key whose value differs."""
    old, new = as_settings(recorded), as_settings(requested)
    missing = object()
    changes = {}
    for key in sorted(old.keys() | new.keys()):
        a, b = old.get(key, missing), new.get(key, missing)
        if a != b:
            changes[key] = (None if a is missing else a, None if b is missing else b)
    return changes


def is_mutable(key: str) -> bool:
    """Whether ``key`` may change on resume (``RESUME_MUTABLE``)."""
    return any(key == k or (k.endswith(".") and key.startswith(k)) for k in RESUME_MUTABLE)


def refused_changes(changes: Mapping[str, tuple[Any, Any]]) -> dict[str, tuple[Any, Any]]:
    """The changes a resume may not make: any key outside ``RESUME_MUTABLE``, a shrinking
    ``RESUME_GROWING`` key."""
    refused = {}
    for key, (old, new) in changes.items():
        if key in RESUME_GROWING and isinstance(old, int) and isinstance(new, int):
            if new < old:
                refused[key] = (old, new)
        elif not is_mutable(key):
            refused[key] = (old, new)
    return refused


def check_resume(requested: DictConfig, run_dir: Path) -> dict[str, tuple[Any, Any]]:
    """Refuse (``RunDirError``) a resume whose config changes a key that shapes the run; returns the
    allowed changes."""
    changes = config_changes(recorded_config(run_dir), requested)
    refused = refused_changes(changes)
    if refused:
        listed = "; ".join(f"{key}: recorded {old!r}, requested {new!r}"
                           + (" (it may grow, not shrink)" if key in RESUME_GROWING else "")
                           for key, (old, new) in refused.items())
        raise RunDirError(
            f"resume=true: the run in {run_dir} was started with another config ({listed}); these keys shape "
            "the run and cannot change on resume (RESUME_MUTABLE in ebcadrl/training/run_dir.py lists those "
            "that may): drop the changes, or start a new run in another hydra.run.dir"
        )
    return {k: v for k, v in changes.items() if k not in SWITCHES}


def discard_run(run_dir: Path) -> None:
    """Remove what a training run wrote into ``run_dir`` (``RUN_ARTEFACTS``); other files stay."""
    for name in RUN_ARTEFACTS:
        path = run_dir / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()


def prepare_run_dir(requested: DictConfig, run_dir: Path) -> None:
    """Apply the contract (module docstring) for a command about to train into ``run_dir``: returns when
    it may go on (after discarding the old run for ``overwrite=true``), else raises ``RunDirError``
    without having written anything."""
    resume, overwrite = bool(requested.resume), bool(requested.overwrite)
    if resume and overwrite:
        raise RunDirError("resume=true and overwrite=true: pass one of them (continue the run or discard it)")
    if not holds_run(run_dir):
        if resume:
            log.info("resume=true: no previous run in %s, starting a new run there", run_dir)
        return
    if overwrite:
        log.warning("overwrite=true: discarding the run in %s and starting a new one", run_dir)
        discard_run(run_dir)
        return
    if not resume:
        raise RunDirError(f"{run_dir} already holds a run: pass resume=true to continue it, overwrite=true "
                          "to discard it, or choose another hydra.run.dir")
    allowed = check_resume(requested, run_dir)
    if allowed:
        listed = "; ".join(f"{key}: {old!r} -> {new!r}" for key, (old, new) in allowed.items())
        log.info("resume=true: continuing the run in %s with %s", run_dir, listed)
    else:
        log.info("resume=true: continuing the run in %s", run_dir)


def record_run(requested: DictConfig, run_dir: Path, hydra_cfg: DictConfig | None) -> None:
    """Write the run's ``config.yaml`` (resolved, switches false; rewritten only when a resume changed a
    ``RESUME_MUTABLE`` or growing key) and Hydra's record ``.hydra/`` of the run's first launch
    (``hydra_cfg``: ``HydraConfig.instance().cfg``; None outside Hydra): each of its files that is not
    there yet, so that a launch killed while writing it leaves the next one to complete it."""
    resolved = OmegaConf.create(OmegaConf.to_container(requested, resolve=True))
    for key in SWITCHES:
        resolved[key] = False
    text = OmegaConf.to_yaml(resolved)
    path = run_dir / "config.yaml"
    if not path.is_file() or path.read_text() != text:
        write_text_atomic(text, path)
    record = run_dir / ".hydra"
    if hydra_cfg is None:
        return
    files = {"config.yaml": requested, "hydra.yaml": hydra_cfg,
             "overrides.yaml": hydra_cfg.hydra.overrides.task}
    for name, node in files.items():  # each one missing: a launch killed while writing the record
        if not (record / name).is_file():
            write_text_atomic(OmegaConf.to_yaml(node), record / name)


def record_launch(run_dir: Path, runtime: Mapping[str, Any], *, resume: bool,
                  overrides: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Append this launch (UTC start, ``resume``, the command's ``overrides`` and ``runtime``: CPU,
    device, threads, chosen precisions) to ``<run_dir>/info.json``'s ``launches``, atomically; returns
    them. A run resumed on another machine thus keeps where each part of it ran: the first launch is
    where the run started. An ``info.json`` of the older single-launch form becomes the first launch."""
    path = run_dir / INFO_FILE
    launches: list[dict[str, Any]] = []
    if path.is_file():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            log.warning("%s is not JSON: its launches are lost, recording this one", path)
            old = {}
        if isinstance(old, dict):
            launches = list(old["launches"]) if "launches" in old else [old] if old else []
    launch = {"started": datetime.now(timezone.utc).isoformat(timespec="seconds"), "resume": resume}
    if overrides is not None:
        launch["overrides"] = list(overrides)
    launches.append({**launch, **runtime})
    write_text_atomic(json.dumps({"launches": launches}, indent=2) + "\n", path)
    return launches
