"""The ``model`` config group: which value network, its widths, and where its weights come from."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from torch import nn

from ebcadrl.models.cadrl import CADRL
from ebcadrl.models.features import ENTITY_FEATURES, TYPED_ENTITY_FEATURES
from ebcadrl.models.lstm_rl import LSTMRL
from ebcadrl.models.release import load_value_network_weights
from ebcadrl.models.sarl import SARL

MODEL_NAMES = ("sarl", "cadrl", "lstm_rl")


@dataclass
class ModelConfig:
    """Value network (docs/design.md §4). EB-CADRL = ``sarl`` with ``entity_type: true``; SARL, SARL-GP
    and the "no type" ablation = ``sarl`` with ``entity_type: false``.

    name: ``sarl`` | ``cadrl`` | ``lstm_rl``.
    entity_type: append the 4-way entity-type one-hot to the 13 robot-centric features (17 inputs).
    mlp1, mlp2, attention, mlp3, with_global_state: SARL's φ_g, ψ_h, ψ_α hidden, f_v hidden widths.
    cadrl_hidden: CADRL's pairwise MLP hidden widths.
    lstm_hidden, lstm_mlp: LSTM-RL's LSTM state size and value-MLP hidden widths.
    init_from: optional checkpoint to initialise the weights from (ours, nested or not, or the
        authors' release format for ``sarl``).
    """

    name: str = "sarl"
    entity_type: bool = True
    mlp1: list[int] = field(default_factory=lambda: [300, 200])
    mlp2: list[int] = field(default_factory=lambda: [200, 100])
    attention: list[int] = field(default_factory=lambda: [200, 200])
    mlp3: list[int] = field(default_factory=lambda: [300, 200, 200])
    with_global_state: bool = True
    cadrl_hidden: list[int] = field(default_factory=lambda: [150, 100, 100])
    lstm_hidden: int = 50
    lstm_mlp: list[int] = field(default_factory=lambda: [150, 100, 100])
    init_from: str | None = None


_DEFAULTS = ModelConfig()


def _get(cfg: Any, key: str) -> Any:
    """``cfg.key`` for a dataclass, DictConfig or dict; the ``ModelConfig`` default when absent."""
    if isinstance(cfg, Mapping):
        return cfg.get(key, getattr(_DEFAULTS, key))
    return getattr(cfg, key, getattr(_DEFAULTS, key))


def _widths(cfg: Any, key: str, min_len: int = 1) -> list[int]:
    widths = list(_get(cfg, key))
    if len(widths) < min_len or not all(
        isinstance(w, int) and not isinstance(w, bool) and w > 0 for w in widths
    ):
        raise ValueError(f"model.{key} must be a list of at least {min_len} positive ints, got {widths}")
    return widths


def build_value_network(cfg: ModelConfig | Mapping | Any) -> nn.Module:
    """Build the value network described by ``cfg`` (a ``ModelConfig``, a DictConfig or a dict) and
    load ``cfg.init_from`` when set. The module's ``entity_type`` attribute says whether it takes the
    17 typed features (``entity_type=True`` to ``robot_centric_features``) or the 13 plain ones."""
    name = _get(cfg, "name")
    if name not in MODEL_NAMES:
        raise ValueError(f"model.name: unknown value network {name!r}; expected one of {list(MODEL_NAMES)}")
    input_dim = TYPED_ENTITY_FEATURES if bool(_get(cfg, "entity_type")) else ENTITY_FEATURES
    model: nn.Module
    if name == "sarl":
        model = SARL(
            input_dim,
            mlp1=_widths(cfg, "mlp1"),
            mlp2=_widths(cfg, "mlp2"),
            attention=_widths(cfg, "attention"),
            mlp3=_widths(cfg, "mlp3"),
            with_global_state=bool(_get(cfg, "with_global_state")),
        )
    elif name == "cadrl":
        model = CADRL(input_dim, hidden=_widths(cfg, "cadrl_hidden"))
    else:
        lstm_hidden = _get(cfg, "lstm_hidden")
        if not isinstance(lstm_hidden, int) or lstm_hidden <= 0:
            raise ValueError(f"model.lstm_hidden must be a positive int, got {lstm_hidden!r}")
        model = LSTMRL(input_dim, lstm_hidden=lstm_hidden, mlp=_widths(cfg, "lstm_mlp"))
    init_from = _get(cfg, "init_from")
    if init_from:
        try:
            load_value_network_weights(model, init_from)
        except ValueError as err:
            raise ValueError(f"model.init_from: {err}") from err
    return model
