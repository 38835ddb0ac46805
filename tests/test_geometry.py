"""Swept closest approach and per-type minima (docs/design.md §3.5)."""

from __future__ import annotations

import math

import pytest
import torch

from ebcadrl.sim.entities import NUM_ENTITY_TYPES, EntityType
from ebcadrl.sim.geometry import min_distance_by_type, swept_surface_distance

INF = math.inf


def _brute_force(a0, a1, b0, b1, radius_sum, samples: int):
    """min over s on a uniform grid of [0, 1], in float64."""
    s = torch.linspace(0.0, 1.0, samples, dtype=torch.float64)
    rel0 = (a0 - b0).double()
    drel = ((a1 - a0) - (b1 - b0)).double()
    path = rel0.unsqueeze(-2) + s[:, None] * drel.unsqueeze(-2)  # [..., S, 2]
    return torch.linalg.vector_norm(path, dim=-1).amin(-1) - radius_sum.double()


def test_matches_brute_force_sampling_on_random_segments():
    g = torch.Generator().manual_seed(0)
    b, n, samples = 64, 7, 10_001
    a0 = torch.rand(b, 2, generator=g) * 10 - 5
    a1 = a0 + torch.randn(b, 2, generator=g) * 0.5  # ~0.6 m/s · 0.25 s plus large jumps
    b0 = torch.rand(b, n, 2, generator=g) * 10 - 5
    b1 = b0 + torch.randn(b, n, 2, generator=g) * 0.5
    # Place a third of the entities on the robot's path so that the interior minimum is exercised.
    b0[:, :3] = (
        a0[:, None]
        + (a1 - a0)[:, None] * torch.rand(b, 3, 1, generator=g)
        + torch.randn(b, 3, 2, generator=g) * 0.1
    )
    radius_sum = torch.rand(b, n, generator=g) * 0.6 + 0.3

    ours = swept_surface_distance(a0, a1, b0, b1, radius_sum)
    assert ours.shape == (b, n) and ours.dtype == torch.float32
    brute = _brute_force(a0.unsqueeze(-2), a1.unsqueeze(-2), b0, b1, radius_sum, samples)
    # The grid minimum is never below the true minimum, and exceeds it by at most |Δrel|·h/2, since the
    # distance is |Δrel|-Lipschitz in s and the true minimiser is within h/2 = 5e-5 of a sample.
    # 1e-5 m covers float32 rounding of ~10 m coordinates.
    drel = torch.linalg.vector_norm((a1 - a0).unsqueeze(-2) - (b1 - b0), dim=-1).double()
    gap = brute - ours.double()
    assert (gap >= -1e-5).all(), gap.min()
    assert (gap <= drel * 0.5 / (samples - 1) + 1e-5).all(), (gap - drel * 0.5 / (samples - 1)).max()
    # A meaningful share of pairs has its closest approach strictly inside the step.
    rel0 = (a0.unsqueeze(-2) - b0).double()
    s_star = -(rel0 * ((a1 - a0).unsqueeze(-2) - (b1 - b0))).sum(-1) / drel.square()
    assert ((s_star > 0.05) & (s_star < 0.95)).sum() > 50


def test_float64_matches_closed_form():
    # Robot crossing in front of a static disc: closest at s = 0.5, distance 0.5 − 0.2.
    out = swept_surface_distance(
        torch.tensor([-1.0, 0.0], dtype=torch.float64),
        torch.tensor([1.0, 0.0], dtype=torch.float64),
        torch.tensor([[0.0, 0.5]], dtype=torch.float64),
        torch.tensor([[0.0, 0.5]], dtype=torch.float64),
        torch.tensor([0.2], dtype=torch.float64),
    )
    assert out.dtype == torch.float64
    assert out.item() == pytest.approx(0.3, abs=1e-15)


@pytest.mark.parametrize(
    ("a0", "a1", "b0", "b1", "expected"),
    [
        # nothing moves: the start distance (zero relative motion must not produce NaN)
        ((0.0, 0.0), (0.0, 0.0), (3.0, 4.0), (3.0, 4.0), 5.0 - 0.5),
        # both move with the same velocity: relative motion zero again
        ((0.0, 0.0), (0.2, 0.1), (3.0, 4.0), (3.2, 4.1), 5.0 - 0.5),
        # moving away from a static disc: closest at the start
        ((1.0, 0.0), (2.0, 0.0), (0.0, 0.0), (0.0, 0.0), 1.0 - 0.5),
        # approaching without reaching: closest at the end
        ((3.0, 0.0), (2.0, 0.0), (0.0, 0.0), (0.0, 0.0), 2.0 - 0.5),
        # head-on, passing through each other within the step: centres coincide
        ((-1.0, 0.0), (1.0, 0.0), (1.0, 0.0), (-1.0, 0.0), -0.5),
        # entity moves across the static robot's front: closest at s = 0.5
        ((0.0, 0.0), (0.0, 0.0), (-1.0, 0.8), (1.0, 0.8), 0.8 - 0.5),
    ],
)
def test_static_and_simple_cases(a0, a1, b0, b1, expected):
    out = swept_surface_distance(
        torch.tensor(a0), torch.tensor(a1), torch.tensor([b0]), torch.tensor([b1]), torch.tensor([0.5])
    )
    assert out.shape == (1,)
    assert torch.isfinite(out).all()
    assert out.item() == pytest.approx(expected, abs=1e-6)


def test_endpoints_only_would_miss_the_crossing():
    # Both endpoint distances are 1 m, but the discs pass through each other mid-step.
    a0, a1 = torch.tensor([-0.5, 0.0]), torch.tensor([0.5, 0.0])
    b0, b1 = torch.tensor([[0.5, 0.0]]), torch.tensor([[-0.5, 0.0]])
    assert swept_surface_distance(a0, a1, b0, b1, 0.3).item() == pytest.approx(-0.3, abs=1e-7)


def test_lookahead_broadcasting_matches_per_pair_loop():
    g = torch.Generator().manual_seed(1)
    b, a, n = 3, 81, 5
    robot0 = torch.randn(b, 2, generator=g)
    robot1 = robot0[:, None] + torch.randn(b, a, 2, generator=g) * 0.2  # [B, A, 2]
    ent0 = torch.randn(b, n, 2, generator=g) * 2
    ent1 = ent0 + torch.randn(b, n, 2, generator=g) * 0.2
    rsum = torch.rand(b, n, generator=g) + 0.2

    out = swept_surface_distance(
        robot0[:, None, None, :],  # [B, 1, 1, 2]
        robot1[:, :, None, :],  # [B, A, 1, 2]
        ent0[:, None],  # [B, 1, N, 2]
        ent1[:, None],
        rsum[:, None],  # [B, 1, N]
    )
    assert out.shape == (b, a, n)
    for i in range(b):
        for k in (0, 17, 80):
            single = swept_surface_distance(robot0[i], robot1[i, k], ent0[i], ent1[i], rsum[i])
            torch.testing.assert_close(out[i, k], single, rtol=0, atol=1e-6)
    # The environment's form: robot without an entity dim, [B, 2] vs [B, N, 2].
    env_form = swept_surface_distance(robot0, robot1[:, 0], ent0, ent1, rsum)
    assert env_form.shape == (b, n)
    torch.testing.assert_close(env_form, out[:, 0], rtol=0, atol=1e-6)


def test_rejects_ambiguous_robot_shape():
    with pytest.raises(ValueError, match="a0"):
        swept_surface_distance(
            torch.zeros(2), torch.zeros(2), torch.zeros(3, 4, 5, 2), torch.zeros(3, 4, 5, 2), 0.5
        )
    with pytest.raises(ValueError, match="size 2"):
        swept_surface_distance(torch.zeros(3), torch.zeros(3), torch.zeros(4, 3), torch.zeros(4, 3), 0.5)


def test_min_distance_by_type_with_absent_entities():
    types = torch.tensor([0, 0, 1, 1, 2, 3, 3])
    distance = torch.tensor(
        [
            [0.9, 0.4, 2.0, -0.1, 0.05, 1.5, 0.7],
            [0.3, 0.6, 1.0, 1.1, 0.2, 0.8, 0.9],
        ]
    )
    present = torch.tensor(
        [
            [True, True, True, False, False, True, True],  # the closest bicycle and the only child absent
            [False, False, True, True, True, False, False],  # no adults, no obstacles
        ]
    )
    out = min_distance_by_type(distance, types, present)
    assert out.shape == (2, NUM_ENTITY_TYPES)
    expected = torch.tensor([[0.4, 2.0, INF, 0.7], [INF, 1.0, 0.2, INF]])
    torch.testing.assert_close(out, expected, rtol=0, atol=0)
    assert out[0, EntityType.CHILD] == INF


def test_min_distance_by_type_matches_loop_and_broadcasts_for_lookahead():
    g = torch.Generator().manual_seed(2)
    b, a, n = 4, 81, 11
    distance = torch.randn(b, a, n, generator=g)
    types = torch.randint(0, NUM_ENTITY_TYPES, (b, n), generator=g)
    present = torch.rand(b, n, generator=g) > 0.3
    out = min_distance_by_type(distance, types[:, None], present[:, None])
    assert out.shape == (b, a, NUM_ENTITY_TYPES)
    for i in range(b):
        for t in range(NUM_ENTITY_TYPES):
            idx = [j for j in range(n) if present[i, j] and types[i, j] == t]
            want = distance[i][:, idx].amin(-1) if idx else torch.full((a,), INF)
            torch.testing.assert_close(out[i, :, t], want, rtol=0, atol=0)


def test_min_distance_by_type_without_entities():
    out = min_distance_by_type(
        torch.zeros(3, 0), torch.zeros(0, dtype=torch.int64), torch.zeros(3, 0, dtype=torch.bool)
    )
    assert out.shape == (3, NUM_ENTITY_TYPES)
    assert torch.isinf(out).all() and (out > 0).all()
