"""Portable checkpoints: ``last.pt`` with its replay buffer packed small enough to commit and move.

A run that must continue on another machine (a preemptible node, the next session of a laptop) needs
its replay buffer, which is the bulk of ``last.pt``: the paper's 100,000 joint states of 27 entities
× 17 features are 184 MB in float32. Most of those columns repeat or follow from others (the robot's
six in every entity row, ``d_i`` and ``r + r_i``, the one-hot type), so a packed buffer keeps, per
joint state, the robot's columns once and per entity ``px, py, vx, vy, r_i`` in float16 plus the type
as one byte: about 35 MB for the paper's buffer. float16, not bfloat16: the features are metres and
m/s below 65,504, where float16's 11-bit significand rounds a 10-m distance to 4 mm and bfloat16's
8 bits to 3 cm. The labels (``value_target``) and every other entry stay exact.

What a continued run loses: the replayed states are rounded to float16 (relative error ≤ 2^-11) and
``d_i`` is recomputed as ``hypot(px_i, py_i)``; the weights, optimizer, target network, counters, RNG
and simulator are exact.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from tensordict.utils import NestedKey, unravel_key

from ebcadrl.models.features import ENTITY_FEATURES, ROBOT_FEATURES

PACKED = "packed"
_ENTITY = slice(ROBOT_FEATURES, ROBOT_FEATURES + 5)  # px, py, vx, vy, r_i; then d_i and r + r_i follow
_RADIUS = 3  # the robot's radius among its columns


def pack_features(features: torch.Tensor) -> dict[str, torch.Tensor]:
    """``features [M, N, 13 | 17]`` (``models.features`` layout) → a dict of float16 robot columns
    ``[M, 6]``, float16 entity columns ``[M, N, 5]`` and, for 17 columns, the type ``[M, N]`` int8
    (−1 where the one-hot is all zero)."""
    if features.dim() != 3 or features.shape[-1] not in (ENTITY_FEATURES, ENTITY_FEATURES + 4):
        raise ValueError(f"pack_features: expected [M, N, 13 | 17] features, got {tuple(features.shape)}")
    packed = {
        "robot": features[:, 0, :ROBOT_FEATURES].to(torch.float16),
        "entity": features[..., _ENTITY].to(torch.float16),
    }
    if features.shape[-1] > ENTITY_FEATURES:
        onehot = features[..., ENTITY_FEATURES:]
        packed["type"] = torch.where(onehot.amax(-1) > 0, onehot.argmax(-1), -1).to(torch.int8)
    return packed


def unpack_features(packed: dict[str, torch.Tensor]) -> torch.Tensor:
    """The float32 ``[M, N, 13 | 17]`` features of ``pack_features``' output."""
    robot, entity = packed["robot"].float(), packed["entity"].float()
    m, n = entity.shape[:2]
    distance = torch.linalg.vector_norm(entity[..., :2], dim=-1, keepdim=True)
    radius_sum = robot[:, None, _RADIUS : _RADIUS + 1] + entity[..., 4:5]
    parts = [robot[:, None, :].expand(m, n, ROBOT_FEATURES), entity, distance, radius_sum]
    if "type" in packed:
        types = torch.arange(4, device=entity.device)
        parts.append((packed["type"].long()[..., None] == types).float())
    return torch.cat(parts, dim=-1)


def _storage(state: dict[str, Any]) -> dict[str, Any]:
    """The replay storage's tensors inside a checkpoint's ``replay`` state (TorchRL's layout)."""
    return state["replay"]["_storage"]["_storage"]


def _with_storage(state: dict[str, Any], storage: Any) -> dict[str, Any]:
    """A shallow copy of ``state`` whose replay storage tensors are ``storage``."""
    replay = dict(state["replay"])
    replay["_storage"] = {**replay["_storage"], "_storage": storage}
    return {**state, "replay": replay}


def _convert(tensors: Any, keys: tuple[str, ...], pack: bool) -> Any:
    """A copy of the mapping ``tensors`` (its type and attributes kept: an OrderedDict's _metadata is
    what TensorDict needs to load it) with each of ``keys`` packed, or unpacked back; ``tensors`` itself
    where there is nothing to convert."""
    out = tensors
    for key in keys:
        if pack and key in out:
            out = copy.copy(out) if out is tensors else out
            out[f"{key}.{PACKED}"] = pack_features(out.pop(key))
        elif not pack and f"{key}.{PACKED}" in out:
            out = copy.copy(out) if out is tensors else out
            out[key] = unpack_features(out.pop(f"{key}.{PACKED}"))
    return out


def _convert_checkpoint(state: dict[str, Any], features: NestedKey, pack: bool) -> dict[str, Any]:
    """``state`` with the features at ``features`` (the loss's key) packed or unpacked, in the replay
    storage and in the episodes in flight (``training.pending``, the next state's too). Both hold their
    tensors under flat keys, nested keys joined by ``.``."""
    key = unravel_key(features)
    flat = key if isinstance(key, str) else ".".join(key)
    storage = _convert(_storage(state), (flat,), pack)
    out = state if storage is _storage(state) else _with_storage(state, storage)
    if "transitions" in state.get("pending", {}):
        held = _convert(state["pending"]["transitions"], (flat, f"next.{flat}"), pack)
        if held is not state["pending"]["transitions"]:
            out = {**out, "pending": {**state["pending"], "transitions": held}}
    return out


def pack_checkpoint(state: dict[str, Any], features: NestedKey) -> dict[str, Any]:
    """A copy of a ``Trainer.save`` state whose replay (and in-flight) features, at the key
    ``features`` (``VLearningLoss.tensor_keys.features``), are packed."""
    return _convert_checkpoint(state, features, pack=True)


def unpack_checkpoint(state: dict[str, Any], features: NestedKey) -> dict[str, Any]:
    """``state`` with packed features (at the key ``features``) expanded back to float32; the same
    object if nothing is packed."""
    return _convert_checkpoint(state, features, pack=False) if "replay" in state else state
