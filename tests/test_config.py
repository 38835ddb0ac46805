"""The config groups under ``ebcadrl/conf`` against the schema (``ebcadrl.config``): every option composes
with valid types and known keys, and no group option restates the schema's defaults (the dataclasses
own them; an option file holds what makes it that option)."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf, open_dict

from ebcadrl.config import CONF_DIR, Config, register_configs, to_objects

CONF = Path(CONF_DIR)
PRESET_GROUPS = ("experiment", "recipe", "study")  # not in the defaults list: selected with "+"
OPTIONS = sorted(str(p.relative_to(CONF).with_suffix("")) for p in CONF.glob("*/**/*.yaml"))

register_configs()


def selection(option: str) -> str:
    """The override that selects ``option`` (``group/name``)."""
    group, name = option.rsplit("/", 1)
    return f"{'+' if group in PRESET_GROUPS else ''}{group}={name}"


def compositions() -> list[tuple[str, ...]]:
    """Every option in at least one composition: each preset alone, the other groups' options side by
    side (one option of each group a composition: each compose takes Hydra about half a second)."""
    by_group: dict[str, list[str]] = {}
    for option in OPTIONS:
        by_group.setdefault(option.rsplit("/", 1)[0], []).append(option)
    presets = [(selection(o),) for g in PRESET_GROUPS for o in by_group.pop(g)]
    rounds = max(len(options) for options in by_group.values())
    together = [tuple(selection(options[i]) for options in by_group.values() if i < len(options))
                for i in range(rounds)]
    return presets + together


def test_every_group_is_covered():
    groups = {option.rsplit("/", 1)[0] for option in OPTIONS}
    assert {"env", "entities", "reward", "model", "policy", "algo", "logger", "trainer", *PRESET_GROUPS,
            "hydra/launcher", "hydra/sweeper"} <= groups
    selected = {override for overrides in compositions() for override in overrides}
    assert selected == {selection(option) for option in OPTIONS}


@pytest.fixture(scope="module")
def conf_dir() -> Iterator[None]:
    """Hydra initialised on ``conf/`` once for the module (each initialisation scans the plugins)."""
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        yield


@pytest.mark.usefixtures("conf_dir")
@pytest.mark.parametrize("overrides", compositions(), ids=" ".join)
def test_every_group_option_composes_against_the_schema(overrides):
    """Composing checks each value's type against the schema and refuses unknown keys; ``to_objects``
    builds the typed dataclasses (and refuses keys a ``+`` added); Hydra's own groups (launchers,
    sweepers) are checked by their plugins' schemas. Whether a preset's run is valid as a whole
    (``validate_config``) is test_train's."""
    dcfg = compose(config_name="config", overrides=list(overrides), return_hydra_config=True)
    for override in overrides:
        group, name = override.lstrip("+").split("=")
        if group.startswith("hydra/"):
            assert OmegaConf.select(dcfg, group.replace("/", ".")) is not None
        assert name in OmegaConf.to_container(dcfg.hydra.runtime.choices).values()
    with open_dict(dcfg):
        del dcfg["hydra"]
    assert isinstance(to_objects(dcfg), Config)


def restates(stated: Any, default: Any) -> bool:
    """Whether every value ``stated`` (a plain value or a nested mapping) equals ``default``'s."""
    if isinstance(stated, Mapping):
        return isinstance(default, Mapping) and all(restates(v, default.get(k)) for k, v in stated.items())
    return stated == default


@pytest.mark.parametrize("option", [o for o in OPTIONS if not o.startswith((*PRESET_GROUPS, "hydra/"))])
def test_group_options_do_not_restate_the_schema_defaults(option):
    """A group option (the files the defaults list picks from) sets only what differs from the schema's
    defaults, entry by entry: a plain value, or a block such as ``discomfort`` or ``robot`` that differs
    somewhere (so that a type-blind reward can list every type). Presets pin their protocols and may
    repeat a default (CrowdNav's 3000 demonstrations)."""
    group = option.rsplit("/", 1)[0]
    defaults = OmegaConf.to_container(OmegaConf.structured(Config))[group]
    stated = OmegaConf.to_container(OmegaConf.load(CONF / f"{option}.yaml")) or {}
    repeats = [f"{key}: {value}" for key, value in stated.items()
               if key != "defaults" and restates(value, defaults[key])]
    assert not repeats, f"{option}.yaml restates the defaults of ebcadrl.config.Config: {repeats}"


def test_the_top_config_restates_no_default():
    stated = OmegaConf.to_container(OmegaConf.load(CONF / "config.yaml"))
    assert set(stated) == {"defaults", "hydra"}
