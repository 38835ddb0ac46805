"""Loading value-network weights: the authors' released SARL checkpoints, and our own.

The release (CrowdNav's SARL, reused by EB-CADRL) stores each of ``mlp1``, ``mlp2``, ``attention`` and
``mlp3`` as an ``nn.Sequential`` with ReLUs between the Linear layers, so its Linear layers sit at the
even indices (``mlp1.0``, ``mlp1.2``, …). Our ``SARL`` keeps only the Linear layers (``mlp1.0``,
``mlp1.1``, …): release index 2k is our index k. Everything loads with ``weights_only=True``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping

import torch
from torch import nn

from ebcadrl.models.sarl import SARL

RELEASE_MODULES = ("mlp1", "mlp2", "attention", "mlp3")
_RELEASE_KEY = re.compile(rf"^({'|'.join(RELEASE_MODULES)})\.(\d+)\.(weight|bias)$")
# Where a training checkpoint may keep the value network's state_dict, in order of preference.
NESTED_KEYS = ("value_network", "model", "state_dict", "model_state_dict")

StateDict = Mapping[str, torch.Tensor]


def _load(path_or_state_dict: str | os.PathLike | StateDict) -> tuple[Mapping, str]:
    """The loaded object and a label for error messages."""
    if isinstance(path_or_state_dict, Mapping):
        return path_or_state_dict, "state_dict"
    path = os.fspath(path_or_state_dict)
    if not os.path.isfile(path):
        raise ValueError(f"checkpoint not found: {path}")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # pickle errors come in many types; name the file in all of them
        raise ValueError(f"cannot load checkpoint {path} with weights_only=True: {err}") from err
    if not isinstance(obj, Mapping):
        raise ValueError(f"checkpoint {path} holds a {type(obj).__name__}, not a dict of tensors")
    return obj, f"checkpoint {path}"


def _is_state_dict(obj: object) -> bool:
    return (
        isinstance(obj, Mapping)
        and len(obj) > 0
        and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in obj.items())
    )


def _shape(t: torch.Tensor | torch.Size) -> list[int]:
    return list(t.shape if isinstance(t, torch.Tensor) else t)


def _check_and_load(model: nn.Module, state: StateDict, source: str, rename: Mapping[str, str]) -> None:
    """Load ``state`` (keys in the source's naming) into ``model``; ``rename`` maps our key → source
    key. Raise ``ValueError`` naming every missing or unexpected key and the first shape mismatch."""
    own = model.state_dict()
    wanted = {rename.get(k, k): k for k in own}  # source key → our key
    missing = [s for s in wanted if s not in state]
    unexpected = [s for s in state if s not in wanted]
    name = type(model).__name__
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(
                "missing keys " + ", ".join(f"{k} (expected {_shape(own[wanted[k]])})" for k in missing)
            )
        if unexpected:
            parts.append("unexpected keys " + ", ".join(f"{k} {_shape(state[k])}" for k in unexpected))
        raise ValueError(f"{source} does not fit {name}: " + "; ".join(parts))
    for src, ours in wanted.items():
        expected, actual = own[ours].shape, state[src].shape
        if expected != actual:
            hint = ""
            first_layer = len(actual) == 2 and actual[0] == expected[0]
            if first_layer and getattr(model, "input_dim", None) == expected[-1]:
                hint = (
                    f" (the model has input_dim={model.input_dim}; the checkpoint was trained with "
                    f"input_dim={actual[-1]}: 17 = with the entity-type one-hot, 13 = without)"
                )
            raise ValueError(
                f"{source}: key {src} has shape {_shape(actual)} but {name} expects {_shape(expected)}{hint}"
            )
    model.load_state_dict({ours: state[src] for src, ours in wanted.items()})


def release_key_map(model: SARL) -> dict[str, str]:
    """Our SARL state_dict key → the release's key (``mlp1.1.weight`` → ``mlp1.2.weight``)."""
    mapping = {}
    for key in model.state_dict():
        module, index, param = key.split(".")
        mapping[key] = f"{module}.{2 * int(index)}.{param}"
    return mapping


def load_release_checkpoint(model: SARL, path_or_state_dict: str | os.PathLike | StateDict) -> SARL:
    """Load the authors' SARL / EB-CADRL ``state_dict`` (a path or the dict itself) into ``model``.

    Raises ``ValueError`` naming the offending key with its expected and actual shapes, or listing
    missing/unexpected keys. Returns ``model``.
    """
    if not isinstance(model, SARL):
        raise ValueError(
            f"release checkpoints are SARL networks; cannot load one into {type(model).__name__}"
        )
    state, source = _load(path_or_state_dict)
    if not _is_state_dict(state):
        raise ValueError(f"{source} is not a flat dict of tensors (a release state_dict)")
    _check_and_load(model, state, f"release {source}", release_key_map(model))
    return model


def load_value_network_weights(
    model: nn.Module, path_or_state_dict: str | os.PathLike | StateDict
) -> nn.Module:
    """Initialise ``model`` from a checkpoint (``model.init_from``), detecting its format:

    - our own ``state_dict``, flat or nested under one of ``NESTED_KEYS`` (a training checkpoint);
    - the authors' release format (SARL models only).

    Raises ``ValueError`` naming the offending keys and shapes when the checkpoint is for another
    model or another input size. Returns ``model``.
    """
    obj, source = _load(path_or_state_dict)
    state: Mapping = obj
    if not _is_state_dict(obj):
        nested = [k for k in NESTED_KEYS if _is_state_dict(obj.get(k))]
        if not nested:
            raise ValueError(
                f"{source} holds no value-network state_dict: expected a dict of tensors or one under a "
                f"key among {list(NESTED_KEYS)}; top-level keys are {sorted(map(str, obj))[:20]}"
            )
        state, source = obj[nested[0]], f"{source} [{nested[0]!r}]"
    if isinstance(model, SARL) and is_release_state_dict(state):
        _check_and_load(model, state, f"release {source}", release_key_map(model))
    else:
        _check_and_load(model, state, source, {})
    return model


def is_release_state_dict(state: StateDict) -> bool:
    """Whether ``state`` is in the release's naming: only ``mlp1|mlp2|attention|mlp3`` Linear keys, all
    at even indices. Ours always has odd indices too (``mlp3`` has at least two Linear layers)."""
    matches = [_RELEASE_KEY.match(k) for k in state]
    return all(matches) and all(int(m.group(2)) % 2 == 0 for m in matches)
