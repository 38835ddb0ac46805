"""The 81-action holonomic set (docs/design.md §3.4)."""

from __future__ import annotations

import json
import math

import pytest
import torch

from ebcadrl.sim.actions import holonomic_actions, holonomic_speed_fractions


def _speed(j: int, v_pref: float, num_speeds: int = 5) -> float:
    return (math.exp((j + 1) / num_speeds) - 1.0) / (math.e - 1.0) * v_pref


def test_layout_speeds_and_headings_match_the_formula():
    v_pref = 0.6
    acts = holonomic_actions(v_pref)
    assert acts.shape == (81, 2) and acts.dtype == torch.float32
    assert acts[0].tolist() == [0.0, 0.0]
    acts64 = acts.double()
    for k in range(16):
        heading = 2 * math.pi * k / 16
        for j in range(5):
            vx, vy = acts64[1 + 5 * k + j].tolist()
            assert math.hypot(vx, vy) == pytest.approx(_speed(j, v_pref), abs=1e-6)
            # compare directions through the unit vector (atan2 wraps at ±π)
            assert vx == pytest.approx(_speed(j, v_pref) * math.cos(heading), abs=1e-6)
            assert vy == pytest.approx(_speed(j, v_pref) * math.sin(heading), abs=1e-6)
    # the fastest speed is v_pref, and speeds increase with j
    assert holonomic_speed_fractions(5)[-1] == pytest.approx(1.0, abs=1e-15)
    fr = holonomic_speed_fractions(5)
    assert all(a < b for a, b in zip(fr, fr[1:], strict=False))


def test_matches_the_release_action_space(ebcadrl_reference):
    data = json.loads((ebcadrl_reference / "rollouts.json").read_text())
    want = torch.tensor(data["action_space"], dtype=torch.float64)
    assert want.shape == (81, 2)
    torch.testing.assert_close(holonomic_actions(0.6).double(), want, rtol=0, atol=1e-6)
    torch.testing.assert_close(holonomic_actions(0.6, dtype=torch.float64), want, rtol=0, atol=1e-12)


def test_per_env_v_pref():
    v_pref = torch.tensor([0.6, 1.0, 0.0])
    acts = holonomic_actions(v_pref)
    assert acts.shape == (3, 81, 2) and acts.dtype == torch.float32
    for i, v in enumerate(v_pref.tolist()):
        torch.testing.assert_close(acts[i], holonomic_actions(v), rtol=1e-6, atol=1e-7)
    assert (acts[2] == 0).all()
    # arbitrary leading dims
    assert holonomic_actions(torch.full((2, 4), 0.5)).shape == (2, 4, 81, 2)
    # maximum speed per env equals its v_pref
    torch.testing.assert_close(torch.linalg.vector_norm(acts, dim=-1).amax(-1), v_pref, rtol=1e-6, atol=1e-7)


def test_other_sizes():
    acts = holonomic_actions(1.0, num_speeds=3, num_headings=8, dtype=torch.float64)
    assert acts.shape == (1 + 3 * 8, 2)
    # index 1 + 3k + j: heading 2πk/8 (k = 2 → +y), speed s_j
    assert acts[1 + 3 * 2 + 2].tolist() == pytest.approx([0.0, 1.0], abs=1e-12)
    assert acts[1 + 3 * 0 + 0].tolist() == pytest.approx([_speed(0, 1.0, 3), 0.0], abs=1e-12)
    with pytest.raises(ValueError, match="num_speeds"):
        holonomic_actions(1.0, num_speeds=0)
