"""Runs grouped by world, method and swept parameters (the runs of a group are its seeds), with their
test episodes pooled; runs of two worlds are never pooled."""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ebcadrl.metric_labels import METHOD_ORDER, method_label
from ebcadrl.metrics import danger_distance_values, summarize
from ebcadrl.report.runs import Run
from ebcadrl.report.worlds import NAMED, World

# Config keys that never make two runs different experiments.
IGNORED_KEYS = ("seed", "resume", "logger.", "trainer.device", "trainer.threads", "trainer.num_workers",
                "trainer.progress", "trainer.eval_num_envs", "model.init_from", "hydra.", "experiment")


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys → leaf values (lists become tuples, so values compare and hash)."""
    out: dict[str, Any] = {}
    for k, v in config.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{key}."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def _ignored(key: str) -> bool:
    return any(key == k or (k.endswith(".") and key.startswith(k)) for k in IGNORED_KEYS)


def _override_items(overrides: Sequence[str], world: World) -> dict[str, str]:
    """Override key → value, less the ignored keys and the choices that select the run's world."""
    items = {}
    for o in overrides:
        key, sep, value = o.lstrip("+~").partition("=")
        if sep and not _ignored(key) and f"{key}={value}" not in world.choices:
            items[key] = value
    return items


def swept_parameters(runs: Sequence[Run]) -> dict[Path, dict[str, Any]]:
    """Per run, the parameters its method's runs in its world were swept over (key → value), seeds
    excluded.

    Keys come from ``.hydra/overrides.yaml`` when every such run has one, else from the configs that
    differ; values are the resolved config values where the key is a config leaf."""
    out: dict[Path, dict[str, Any]] = {r.path: {} for r in runs}
    partitions: dict[tuple[str, World], list[Run]] = {}
    for r in runs:
        partitions.setdefault((r.method, r.world), []).append(r)
    for group in partitions.values():
        flat = [flatten(r.config) for r in group]
        if all(r.overrides is not None for r in group):
            items = [_override_items(r.overrides or [], r.world) for r in group]
            keys = sorted(set().union(*items))
            values = [{k: f.get(k, i.get(k)) for k in keys} for f, i in zip(flat, items, strict=True)]
        else:
            keys = sorted(k for k in set().union(*flat) if not _ignored(k))
            values = [{k: f.get(k) for k in keys} for f in flat]
        varying = [k for k in keys if len({repr(v[k]) for v in values}) > 1]
        for r, v in zip(group, values, strict=True):
            out[r.path] = {k: v[k] for k in varying}
    return out


@dataclass
class Group:
    """The runs (seeds) of one method in one world at one setting of the swept parameters.

    show_world: whether labels name the world (the report has runs of several worlds).
    pooled: summary of all seeds' test episodes together (intervals included), None without test data.
    per_seed: each run's test summary. danger: pooled test danger distances per type name (m)."""

    method: str
    world: World
    params: dict[str, Any]
    runs: list[Run]
    show_world: bool = False
    pooled: dict[str, float] | None = None
    per_seed: list[dict[str, float]] = field(default_factory=list)
    danger: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return self.describe()

    def describe(self, without: Iterable[str] = ()) -> str:
        """The method's name, then in brackets the world (with ``show_world``) and the parameters other
        than ``without``: "EB-CADRL (release world, reward.collision.child=-4.0)"."""
        skip = set(without)
        parts = [self.world.name] if self.show_world else []
        parts += [f"{k}={show_value(v)}" for k, v in self.params.items() if k not in skip]
        return f"{method_label(self.method)} ({', '.join(parts)})" if parts else method_label(self.method)

    @property
    def episodes(self) -> int:
        return int(self.pooled["episodes"]) if self.pooled else 0

    def seed_stats(self, key: str) -> tuple[float, float, int]:
        """Mean and sample s.d. of ``key`` across seeds, and the number of seeds with a value."""
        vals = np.array([s[key] for s in self.per_seed if key in s and math.isfinite(s[key])], dtype=float)
        if vals.size == 0:
            return math.nan, math.nan, 0
        return float(vals.mean()), float(vals.std(ddof=1)) if vals.size > 1 else math.nan, int(vals.size)


def show_value(v: Any) -> str:
    """A parameter value as labels show it: a list as ``[a,b]``."""
    return "[" + ",".join(map(str, v)) + "]" if isinstance(v, tuple) else str(v)


def _ws_weights(config: Mapping[str, Any]) -> dict[str, float] | None:
    ws = config.get("trainer", {}).get("ws")
    return {k: float(v) for k, v in ws.items()} if isinstance(ws, Mapping) else None


def pool(group: Group) -> Group:
    """Fill in ``pooled``, ``per_seed`` and ``danger`` from the group's runs."""
    runs = [r for r in group.runs if r.test is not None or r.records is not None]
    weights = _ws_weights(group.runs[0].config)
    group.per_seed = [r.test if r.test is not None else summarize(r.records or [], weights) for r in runs]
    if not runs:
        return group
    if all(r.records is not None for r in runs):
        records = [rec for r in runs for rec in (r.records or [])]
        group.pooled = group.per_seed[0] if len(runs) == 1 else summarize(records, weights)
        group.danger = danger_distance_values(records)
    elif len(runs) == 1:
        group.pooled = group.per_seed[0]
    else:  # metrics.json only: the mean over seeds; pooled intervals unknown
        keys = set().union(*group.per_seed)
        with warnings.catch_warnings():  # a metric undefined in every seed stays NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            group.pooled = {k: (float(np.nanmean([s.get(k, math.nan) for s in group.per_seed]))
                                if not k.endswith(("_lo", "_hi")) else math.nan) for k in keys}
        group.pooled["episodes"] = float(sum(s.get("episodes", 0) for s in group.per_seed))
    return group


def _order(method: str) -> tuple[int, str]:
    return (METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER), method)


def _sort_value(v: Any) -> tuple[int, Any]:
    return (0, v) if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, str(v))


def _world_order(world: World) -> tuple[int, str]:
    return (NAMED.index(world) if world in NAMED else len(NAMED), world.name)


def make_groups(runs: Sequence[Run]) -> list[Group]:
    """Runs grouped by world, method and swept parameters: the paper's world first, then the release
    world, then any other, each in the paper's method order."""
    params = swept_parameters(runs)
    several = len({r.world for r in runs}) > 1
    groups: dict[tuple, Group] = {}
    for r in runs:
        key = (r.world, r.method, tuple((k, repr(v)) for k, v in sorted(params[r.path].items())))
        groups.setdefault(key, Group(r.method, r.world, params[r.path], [], several)).runs.append(r)
    ordered = sorted(groups.values(), key=lambda g: (_world_order(g.world), _order(g.method),
                                                     [_sort_value(v) for _, v in sorted(g.params.items())]))
    return [pool(g) for g in ordered]


def worlds(groups: Sequence[Group]) -> list[World]:
    """The worlds of the groups, in their order."""
    return list(dict.fromkeys(g.world for g in groups))


def sweep_keys(groups: Sequence[Group]) -> list[str]:
    """Every swept parameter of any method, in first-seen order."""
    return list(dict.fromkeys(k for g in groups for k in g.params))
