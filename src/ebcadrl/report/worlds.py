"""Which world a run was trained and tested in, told from its ``config.yaml``: the paper's disc scene
(``env=square_crossing entities=paper``, the defaults) or the authors' release scene with walls
(``env=release entities=release``), or another one.

The signal is the config values, not the Hydra choices (run folders keep no ``hydra.yaml``): a run is
in a named world when its ``env`` and ``entities`` agree with that world's composed presets on every key
where the two presets differ (walls, spawn rule, reward clock, success proximity, ORCA's preferred
velocity, obstacle discs). A key missing from an older run's config counts as the paper's value: such
keys were added with the paper's behaviour as their default."""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from omegaconf import OmegaConf

from ebcadrl.compose import compose_config
from ebcadrl.config import flatten


@dataclass(frozen=True)
class World:
    """name: what column labels show ("paper world"); description: what the report's World line says;
    choices: the Hydra group choices that select it (empty for a world that no preset pair makes)."""

    name: str
    description: str
    choices: tuple[str, ...] = ()


PAPER = World("paper world", "the paper's disc scene", ("env=square_crossing", "entities=paper"))
RELEASE = World("release world", "the release scene (the authors' released code's world, with walls)",
                ("env=release", "entities=release"))
NAMED = (PAPER, RELEASE)  # the report's order: the paper's world first


@functools.cache
def world_values() -> dict[World, dict[str, Any]]:
    """Per named world, its value of every ``env.``/``entities.`` key on which the named worlds differ."""
    flat = {}
    for world in NAMED:
        composed = OmegaConf.to_container(compose_config(list(world.choices)))
        assert isinstance(composed, dict)
        flat[world] = flatten({k: composed[k] for k in ("env", "entities")})
    keys = sorted(k for k in set().union(*flat.values()) if len({repr(f.get(k)) for f in flat.values()}) > 1)
    return {w: {k: f.get(k) for k in keys} for w, f in flat.items()}


def run_world(config: Mapping[str, Any]) -> World:
    """The world of a run's config (a ``config.yaml`` as a dict). A config matching no named world is
    named after the nearest one and its differing values ("release world with entities.obstacle.count=
    [3, 3]"), so that two different worlds never share a name."""
    values = world_values()
    flat = flatten({k: config.get(k) or {} for k in ("env", "entities")})
    own = {k: flat.get(k, values[PAPER][k]) for k in values[PAPER]}
    diffs = {w: {k: v for k, v in own.items() if v != ref[k]} for w, ref in values.items()}
    nearest = min(NAMED, key=lambda w: len(diffs[w]))  # ties: the paper's world (NAMED's order)
    if not diffs[nearest]:
        return nearest
    changed = ", ".join(f"{k}={v}" for k, v in diffs[nearest].items())
    return World(f"{nearest.name} with {changed}", f"{nearest.description}, but with {changed}")


def world_line(worlds: Sequence[World]) -> str:
    """The line saying which world the tables' runs are in ("World: the paper's disc scene (`env=…`).")
    or, for several, each world's name and that their runs are never pooled."""
    def text(w: World) -> str:
        return w.description + (f" (`{' '.join(w.choices)}`)" if w.choices else "")

    if len(worlds) == 1:
        return f"World: {text(worlds[0])}."
    named = "; ".join(f"{w.name} — {text(w)}" for w in worlds)
    return f"Worlds: {named}. Each column is the runs of one world (its label names it), never pooled."
