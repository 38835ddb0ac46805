"""Training configs composed apart from a program's own: from ``conf/`` with Hydra overrides
(``compose_config``), or a training run's ``config.yaml`` with overrides applied (``load_run_config``),
both checked against the schema."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from ebcadrl.config import (
    CONF_DIR,
    Config,
    check_known_keys,
    check_presets,
    read_recorded_config,
    register_configs,
)

_MISSING = object()


def compose_config(overrides: Sequence[str]) -> DictConfig:
    """The config of ``conf/config.yaml`` with Hydra ``overrides`` (full grammar, schema-checked).

    Inside a running ``@hydra.main`` program (``ebcadrl.evaluate``), whose configs are ``conf/``'s too,
    it composes with that program's Hydra, which may not be initialized twice."""
    register_configs()
    check_presets(overrides, CONF_DIR)
    try:
        if GlobalHydra.instance().is_initialized():
            return compose(config_name="config", overrides=list(overrides))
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
        dcfg = read_recorded_config(path)
    except Exception as err:  # OmegaConf raises several error types; name the file in all of them
        raise ValueError(f"run={run_dir}: config.yaml does not fit the config schema: {err}") from err
    dcfg = apply_overrides(dcfg, overrides)
    check_known_keys(dcfg)  # a '+key=…' the schema lacks
    return OmegaConf.merge(schema, dcfg)  # re-check the overridden values' types
