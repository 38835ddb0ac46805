"""Swept closest approach between discs, and of a moving disc to static axis-aligned rectangles (walls),
and per-type minimum distances (docs/design.md §3.5).

Broadcasting convention for ``swept_surface_distance``: the entity arguments ``b0``/``b1`` are
``[..., N, 2]``. The robot arguments ``a0``/``a1`` either

* have one dim fewer than ``b0`` (no entity dim): ``[..., 2]``; an entity dim of size 1 is inserted at
  ``-2``. Environment step: robot ``[B, 2]`` vs entities ``[B, N, 2]`` → ``[B, N]``; or
* have as many dims as ``b0`` (an explicit entity dim, usually of size 1). Lookahead: robot
  ``[B, A, 1, 2]`` vs entities ``[B, 1, N, 2]`` → ``[B, A, N]``.

After that the two broadcast under the usual right-aligned rules.
"""

from __future__ import annotations

import torch

from ebcadrl.sim.entities import NUM_ENTITY_TYPES


def _with_entity_dim(a: torch.Tensor, b: torch.Tensor, name: str) -> torch.Tensor:
    if a.shape[-1:] != (2,) or b.shape[-1:] != (2,):
        raise ValueError(
            f"{name}: positions must end in a dim of size 2, got {tuple(a.shape)}, {tuple(b.shape)}"
        )
    if a.dim() == b.dim() - 1:
        return a.unsqueeze(-2)
    if a.dim() == b.dim():
        return a
    raise ValueError(
        f"{name}: robot positions {tuple(a.shape)} must have as many dims as the entity positions "
        f"{tuple(b.shape)} (explicit entity dim) or one fewer"
    )


def swept_surface_distance(
    a0: torch.Tensor,
    a1: torch.Tensor,
    b0: torch.Tensor,
    b1: torch.Tensor,
    radius_sum: torch.Tensor | float,
) -> torch.Tensor:
    """Minimum surface distance (m) of discs moving linearly from ``a0→a1`` and ``b0→b1`` in one step.

    Returns ``min_{s∈[0,1]} |(a0 − b0) + s·((a1 − a0) − (b1 − b0))| − radius_sum``; ≤ 0 means overlap
    at some instant of the step.

    Shapes (m): ``a0``, ``a1`` ``[..., 2]`` or ``[..., 1, 2]`` (see the module docstring), ``b0``, ``b1``
    ``[..., N, 2]``, ``radius_sum`` ``[..., N]`` (or a float) → ``[..., N]`` in the broadcast shape.
    Zero relative motion gives the start distance (no division by zero). Keeps the input dtype.
    """
    a0 = _with_entity_dim(a0, b0, "a0")
    a1 = _with_entity_dim(a1, b1, "a1")
    rel0 = a0 - b0  # [..., N, 2]
    drel = (a1 - a0) - (b1 - b0)
    speed2 = (drel * drel).sum(-1)
    moving = speed2 > 0
    # s* = argmin over the whole line of |rel0 + s·drel|, clamped to the step; 0 when there is no motion.
    s = -(rel0 * drel).sum(-1) / torch.where(moving, speed2, torch.ones_like(speed2))
    s = torch.where(moving, s.clamp(0.0, 1.0), torch.zeros_like(s))
    closest = rel0 + s.unsqueeze(-1) * drel
    return torch.linalg.vector_norm(closest, dim=-1) - radius_sum


def min_distance_by_type(
    distance: torch.Tensor,
    entity_type: torch.Tensor,
    present: torch.Tensor,
) -> torch.Tensor:
    """Per-type minimum of ``distance`` over present entities; ``+inf`` where a type has none.

    Shapes: ``distance`` ``[..., N]`` (m), ``entity_type`` int64 ``[..., N]`` or ``[N]`` (``EntityType``
    ids), ``present`` bool ``[..., N]``; all three broadcast together (lookahead: distance ``[B, A, N]``
    with type/present ``[B, 1, N]``). Returns ``[..., NUM_ENTITY_TYPES]`` in the broadcast batch shape,
    column ``t`` being type ``t``.
    """
    distance, entity_type, present = torch.broadcast_tensors(distance, entity_type, present)
    batch = distance.shape[:-1]
    if distance.shape[-1] == 0:
        return distance.new_full((*batch, NUM_ENTITY_TYPES), float("inf"))
    inf = distance.new_tensor(float("inf"))
    per_type = [
        torch.where(present & (entity_type == t), distance, inf).amin(dim=-1) for t in range(NUM_ENTITY_TYPES)
    ]
    return torch.stack(per_type, dim=-1)


def _point_segment_distance(p: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Distance (m) from points ``p`` to segments ``a→b`` (broadcasting ``[..., 2]`` → ``[...]``)."""
    ab = b - a
    length2 = (ab * ab).sum(-1)
    t = ((p - a) * ab).sum(-1) / torch.where(length2 > 0, length2, torch.ones_like(length2))
    t = torch.where(length2 > 0, t.clamp(0.0, 1.0), torch.zeros_like(t))
    return torch.linalg.vector_norm(a + t.unsqueeze(-1) * ab - p, dim=-1)


def _segment_crosses_rectangle(
    a: torch.Tensor, b: torch.Tensor, center: torch.Tensor, half: torch.Tensor
) -> torch.Tensor:
    """Whether segments ``a→b`` meet the closed axis-aligned rectangles (``center`` ± ``half``): the
    slab test (Liang–Barsky), broadcasting ``[..., 2]`` → ``[...]`` bool."""
    d = b - a
    lo, hi = center - half - a, center + half - a
    still = d == 0
    safe = torch.where(still, torch.ones_like(d), d)
    t1, t2 = lo / safe, hi / safe
    inf = torch.full_like(d, float("inf"))
    # A still axis is inside its slab for every t or for none.
    inside = (lo <= 0) & (hi >= 0)
    enter = torch.where(still, torch.where(inside, -inf, inf), torch.minimum(t1, t2))
    leave = torch.where(still, torch.where(inside, inf, -inf), torch.maximum(t1, t2))
    t_in = enter.amax(-1).clamp_min(0.0)
    t_out = leave.amin(-1).clamp_max(1.0)
    return t_in <= t_out


def swept_rectangle_distance(
    a0: torch.Tensor,
    a1: torch.Tensor,
    center: torch.Tensor,
    half_size: torch.Tensor,
    radius: torch.Tensor | float,
) -> torch.Tensor:
    """Least surface distance (m) between a disc whose centre moves along ``a0→a1`` in one step and
    static axis-aligned rectangles (``center`` ± ``half_size``).

    0 − ``radius`` when the segment meets a rectangle, otherwise the least distance between the
    segment and the rectangle's four edges (attained at a segment end or a corner) minus ``radius``;
    ≤ 0 means overlap at some instant of the step. Shapes broadcast (m): ``a0``, ``a1`` ``[..., 2]``,
    ``center``, ``half_size`` ``[..., 2]``, ``radius`` ``[...]`` or a float → ``[...]``; the caller
    inserts the wall dim (env: robot ``[B, 1, 2]`` vs walls ``[B, W, 2]`` → ``[B, W]``).
    """
    corner = torch.tensor([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]], dtype=center.dtype,
                          device=center.device)
    corners = center.unsqueeze(-2) + corner * half_size.unsqueeze(-2)  # [..., 4, 2]
    to_corners = _point_segment_distance(corners, a0.unsqueeze(-2), a1.unsqueeze(-2)).amin(-1)

    def to_box(p: torch.Tensor) -> torch.Tensor:
        return torch.linalg.vector_norm(((p - center).abs() - half_size).clamp_min(0.0), dim=-1)

    distance = torch.minimum(torch.minimum(to_box(a0), to_box(a1)), to_corners)
    distance = torch.where(_segment_crosses_rectangle(a0, a1, center, half_size),
                           torch.zeros_like(distance), distance)
    return distance - radius
