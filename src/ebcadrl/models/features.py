"""Robot-centric joint-state features (docs/design.md §4, CrowdNav's ``rotate``).

Every entity row describes the pair (robot, entity i) in a frame centred on the robot whose x-axis
points from the robot to its goal::

    [d_g, v_pref, θ, r, vx, vy,  px_i, py_i, vx_i, vy_i, r_i, d_i, r + r_i]  (+ one-hot type, 4)

The first ``ROBOT_FEATURES`` columns are the robot's own state and are identical in every row of a
joint state. θ is always 0: the robot is holonomic, so its heading carries no information.
"""

from __future__ import annotations

import math

import torch

from ebcadrl.sim.entities import NUM_ENTITY_TYPES

ROBOT_FEATURES = 6
ENTITY_FEATURES = 13
TYPED_ENTITY_FEATURES = ENTITY_FEATURES + NUM_ENTITY_TYPES
DISTANCE_FEATURE = 11  # column of d_i, the robot-entity centre distance


def robot_centric_features(
    robot_position: torch.Tensor,
    robot_velocity: torch.Tensor,
    robot_goal: torch.Tensor,
    robot_radius: torch.Tensor,
    robot_v_pref: torch.Tensor,
    entity_position: torch.Tensor,
    entity_velocity: torch.Tensor,
    entity_radius: torch.Tensor,
    entity_type: torch.Tensor | None = None,
) -> torch.Tensor:
    """Per-entity robot-centric rows, ``[..., N, 13]``, or ``[..., N, 17]`` with ``entity_type``.

    Args:
        robot_position, robot_velocity, robot_goal: ``[..., 2]`` world frame, m and m/s.
        robot_radius: ``[...]`` m. robot_v_pref: ``[...]`` m/s.
        entity_position, entity_velocity: ``[..., N, 2]`` world frame, m and m/s.
        entity_radius: ``[..., N]`` m.
        entity_type: optional ``[..., N]`` integer ``EntityType`` ids; appends their one-hot (4 columns,
            order ADULT, BICYCLE, CHILD, OBSTACLE). An id outside 0..3 gives an all-zero one-hot.

    Distances are in m, velocities in m/s, rotated into the frame whose x-axis points to the goal
    (angle ``atan2(gy - py, gx - px)``; 0 when the robot sits exactly on its goal). Absent (padded)
    entities get rows computed from whatever values they hold; mask them downstream with ``present``.
    """
    n = entity_position.shape[-2]
    to_goal = robot_goal - robot_position
    d_g = torch.linalg.vector_norm(to_goal, dim=-1)
    # cos and sin of atan2(gy - py, gx - px) as the unit vector to the goal: the same rotation without
    # the trigonometry, which a compiled lookahead would otherwise recompute for every entity row.
    on_goal = d_g == 0
    safe_d_g = torch.where(on_goal, torch.ones_like(d_g), d_g)
    cos = torch.where(on_goal, torch.ones_like(d_g), to_goal[..., 0] / safe_d_g)[..., None]  # [..., 1]
    sin = torch.where(on_goal, torch.zeros_like(d_g), to_goal[..., 1] / safe_d_g)[..., None]

    vx = robot_velocity[..., 0] * cos[..., 0] + robot_velocity[..., 1] * sin[..., 0]
    vy = robot_velocity[..., 1] * cos[..., 0] - robot_velocity[..., 0] * sin[..., 0]
    robot = torch.stack([d_g, robot_v_pref, torch.zeros_like(d_g), robot_radius, vx, vy], dim=-1)

    rel = entity_position - robot_position[..., None, :]
    px = rel[..., 0] * cos + rel[..., 1] * sin
    py = rel[..., 1] * cos - rel[..., 0] * sin
    evx = entity_velocity[..., 0] * cos + entity_velocity[..., 1] * sin
    evy = entity_velocity[..., 1] * cos - entity_velocity[..., 0] * sin
    dist = torch.linalg.vector_norm(rel, dim=-1)
    radius_sum = robot_radius[..., None] + entity_radius
    entity = torch.stack([px, py, evx, evy, entity_radius, dist, radius_sum], dim=-1)

    parts = [robot[..., None, :].expand(*robot.shape[:-1], n, ROBOT_FEATURES), entity]
    if entity_type is not None:
        # A comparison instead of F.one_hot: no host sync on CUDA (one_hot checks the max id).
        types = torch.arange(NUM_ENTITY_TYPES, device=entity_type.device)
        parts.append((entity_type[..., None] == types).to(entity.dtype))
    return torch.cat(parts, dim=-1)


def flatten_rows(
    features: torch.Tensor, present: torch.Tensor, input_dim: int, name: str
) -> tuple[torch.Tensor, torch.Tensor, torch.Size]:
    """Validate ``features [..., N, F]`` and ``present [..., N]`` and flatten them to ``[E, N, F]`` and
    ``[E, N]`` bool (E = product of the leading dims). Returns both and the leading shape. ``name``
    prefixes the error messages. N = 0 becomes one absent entity."""
    if features.dim() < 2:
        raise ValueError(f"{name}: features must be [..., N, F], got shape {tuple(features.shape)}")
    if features.shape[-1] != input_dim:
        raise ValueError(
            f"{name}: features have {features.shape[-1]} columns but the network has input_dim={input_dim} "
            f"({TYPED_ENTITY_FEATURES} = with the entity-type one-hot, {ENTITY_FEATURES} = without)"
        )
    if present.shape != features.shape[:-1]:
        raise ValueError(
            f"{name}: present has shape {tuple(present.shape)}, expected {tuple(features.shape[:-1])}"
        )
    lead, n = features.shape[:-2], features.shape[-2]
    e = math.prod(lead)
    rows, mask = features.reshape(e, n, input_dim), present.reshape(e, n).bool()
    if n == 0:  # no entity slots at all: the same as one absent entity
        rows, mask = rows.new_zeros(rows.shape[0], 1, input_dim), mask.new_zeros(mask.shape[0], 1)
    return rows, mask, lead


def state_chunks(num_states: int, chunk_rows: int, entities: int) -> list[slice]:
    """Consecutive slices of ``num_states`` joint states, each of ``max(1, chunk_rows // entities)``
    whole states (at most ``chunk_rows`` entity rows, ``entities`` slots per state) except a shorter
    last one; one slice when everything fits, none for 0 states. The value networks run large inputs
    chunk by chunk so that the ``[rows, width]`` intermediates stay in cache."""
    step = max(1, int(chunk_rows) // max(int(entities), 1))
    return [slice(i, min(i + step, num_states)) for i in range(0, num_states, step)]


def robot_state(rows: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """The robot's ``ROBOT_FEATURES`` columns ``[E, 6]`` from ``rows [E, N, F]``, read from the first
    present row (row 0 when none is present), so garbage in padded rows cannot leak in."""
    first = present.to(torch.uint8).argmax(dim=-1)  # argmax returns the first maximum
    return rows[torch.arange(rows.shape[0], device=rows.device), first, :ROBOT_FEATURES]


def zero_absent(rows: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
    """``rows [E, N, F]`` with absent entities' rows set to 0: padding (even NaN or inf) stays inert
    because every masked contribution downstream is then an exact 0 times a finite number."""
    return torch.where(present[..., None], rows, rows.new_zeros(()))
