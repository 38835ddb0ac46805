"""Portable checkpoints: the packed replay buffer round-trips within float16 and a run resumes from it."""

from __future__ import annotations

import torch

from ebcadrl.models.features import robot_centric_features
from ebcadrl.training.portable import pack_checkpoint, pack_features, unpack_checkpoint, unpack_features


def random_features(m: int, n: int, typed: bool, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    u = lambda *shape, lo=-1.0, hi=1.0: lo + (hi - lo) * torch.rand(*shape, generator=g)  # noqa: E731
    types = torch.randint(0, 4, (m, n), generator=g) if typed else None
    return robot_centric_features(
        u(m, 2, lo=-6, hi=6), u(m, 2), u(m, 2, lo=-6, hi=6), u(m, lo=0.2, hi=0.4), u(m, lo=0.5, hi=1.0),
        u(m, n, 2, lo=-6, hi=6), u(m, n, 2, lo=-1.5, hi=1.5), u(m, n, lo=0.1, hi=0.7), types,
    )


def test_pack_round_trip_within_float16():
    for typed in (True, False):
        features = random_features(500, 27, typed)
        packed = pack_features(features)
        assert packed["entity"].dtype == torch.float16 and ("type" in packed) == typed
        back = unpack_features(packed)
        assert back.shape == features.shape and back.dtype == torch.float32
        # float16 keeps 11 significant bits: relative error ≤ 2^-11 per stored value, and the
        # recomputed distance and radius sum inherit it (plus float32 rounding)
        tol = 2.0**-11 * features.abs() + 1e-6
        assert (back - features).abs().le(2 * tol + 2.0**-11 * 12).all()
        if typed:
            torch.testing.assert_close(back[..., 13:], features[..., 13:], rtol=0, atol=0)


def test_packed_checkpoint_is_small_and_expands_back():
    m, n = 2000, 27
    features = random_features(m, n, typed=True)
    tensors = {"features": features, "present": torch.ones(m, n, dtype=torch.bool),
               "value_target": torch.randn(m, 1)}
    state = {"value_network": {"w": torch.randn(3)}, "replay": {"_storage": {"_storage": tensors, "_len": m}}}
    packed = pack_checkpoint(state, "features")
    assert "features" in state["replay"]["_storage"]["_storage"]  # the original is untouched
    size = lambda d: sum(t.numel() * t.element_size() for t in d.values())  # noqa: E731
    stored = packed["replay"]["_storage"]["_storage"]
    full = features.numel() * 4
    assert size(stored["features.packed"]) < full / 5.5  # 309 bytes a joint state against 1836
    back = unpack_checkpoint(packed, "features")
    expanded = back["replay"]["_storage"]["_storage"]["features"]
    torch.testing.assert_close(expanded, features, rtol=2e-3, atol=2e-3)
    assert unpack_checkpoint(state, "features") is state
