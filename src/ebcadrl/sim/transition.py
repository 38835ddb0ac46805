"""One robot move scored against the crowd's known next step.

This is the single code path that turns "robot at p0 takes velocity a while the entities go from their
current to their next state" into distances, reward and outcome. The environment calls it with one
candidate per env (``A = 1``), the one-step lookahead with all 81 candidates (``A = 81``).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from torch import Tensor

from ebcadrl.sim.entities import EntityType
from ebcadrl.sim.geometry import min_distance_by_type, swept_rectangle_distance, swept_surface_distance
from ebcadrl.sim.reward import RewardFunction, RewardOutcome
from ebcadrl.sim.wall_grid import wall_grid_hit


class MoveResult(NamedTuple):
    """Result of candidate robot moves; every field has leading dims ``[..., A]``."""

    robot_position: Tensor  # [..., A, 2] m, after the step
    d_by_type: Tensor  # [..., A, 4] m, swept surface distance per entity type (+inf: type absent)
    goal_distance: Tensor  # [..., A] m, after the step
    outcome: RewardOutcome  # reward, outcome, collided_type, closest_type, discomfort: [..., A]


def score_robot_moves(
    reward_fn: RewardFunction,
    *,
    robot_position: Tensor,
    robot_velocity: Tensor,
    robot_goal: Tensor,
    robot_radius: Tensor,
    entity_position: Tensor,
    entity_next_position: Tensor,
    entity_radius: Tensor,
    entity_type: Tensor,
    present: Tensor,
    time: Tensor,
    d_max: Tensor,
    time_step: float,
    wall_center: Tensor | None = None,
    wall_half_size: Tensor | None = None,
    wall_view: Tensor | None = None,
    wall_grid: Tensor | None = None,
) -> MoveResult:
    """Score ``A`` candidate velocities per env.

    Shapes: ``robot_position``/``robot_goal`` ``[..., 2]``; ``robot_velocity`` ``[..., A, 2]`` (m/s);
    ``robot_radius``, ``time`` (s, at the start of the step), ``d_max`` ``[...]``; entity tensors
    ``[..., N, 2]`` / ``[..., N]``. The entities' next positions are shared by all ``A`` candidates,
    which is exact because the entities never see the robot's choice within the step.
    Walls (optional): rectangles ``wall_center ± wall_half_size`` ``[..., W, 2]`` (m), distances by
    ``swept_rectangle_distance`` counted as type OBSTACLE; ``wall_view`` ``[N]`` or ``[..., N]`` bool
    marks the entity slots that are only the walls' view discs, left out of the distances.
    ``wall_grid`` ``[..., 2]`` (the grid's size and cell, m; one value for the whole batch) replaces
    the swept test by the release's grid test at the post-step position (``wall_grid_hit``): distance
    0 on a hit, +inf otherwise.
    """
    next_robot = robot_position.unsqueeze(-2) + robot_velocity * time_step  # [..., A, 2]
    distance = swept_surface_distance(
        robot_position.unsqueeze(-2).unsqueeze(-2),  # [..., 1, 1, 2]
        next_robot.unsqueeze(-2),  # [..., A, 1, 2]
        entity_position.unsqueeze(-3),  # [..., 1, N, 2]
        entity_next_position.unsqueeze(-3),
        (robot_radius.unsqueeze(-1) + entity_radius).unsqueeze(-2),  # [..., 1, N]
    )  # [..., A, N]
    if wall_view is not None:
        present = present & ~wall_view
    d_by_type = min_distance_by_type(distance, entity_type.unsqueeze(-2), present.unsqueeze(-2))
    if wall_center is not None and wall_center.shape[-2] > 0 and wall_grid is not None:
        size_m, resolution = (float(v) for v in wall_grid.reshape(-1, 2)[0])  # one host read per call
        hit = wall_grid_hit(next_robot, robot_radius.unsqueeze(-1), wall_center.unsqueeze(-3),
                            wall_half_size.unsqueeze(-3), size_m=size_m, resolution=resolution)  # [..., A]
        to_walls = torch.where(hit, 0.0, torch.inf)
    elif wall_center is not None and wall_center.shape[-2] > 0:
        to_walls = swept_rectangle_distance(
            robot_position.unsqueeze(-2).unsqueeze(-2),  # [..., 1, 1, 2]
            next_robot.unsqueeze(-2),  # [..., A, 1, 2]
            wall_center.unsqueeze(-3),  # [..., 1, W, 2]
            wall_half_size.unsqueeze(-3),
            robot_radius.unsqueeze(-1).unsqueeze(-1),  # [..., 1, 1]
        ).amin(-1)  # [..., A]
    if wall_center is not None and wall_center.shape[-2] > 0:
        o = int(EntityType.OBSTACLE)
        d_by_type = torch.cat(
            [d_by_type[..., :o], torch.minimum(d_by_type[..., o : o + 1], to_walls.unsqueeze(-1)),
             d_by_type[..., o + 1 :]], dim=-1)
    goal_distance = torch.linalg.vector_norm(next_robot - robot_goal.unsqueeze(-2), dim=-1)
    shape = goal_distance.shape
    outcome = reward_fn(
        d_by_type,
        goal_distance,
        (time + time_step).unsqueeze(-1).expand(shape),
        d_max.unsqueeze(-1).expand(shape),
        robot_radius.unsqueeze(-1).expand(shape),
    )
    return MoveResult(next_robot, d_by_type, goal_distance, outcome)


def observation_walls(obs: TensorDictBase) -> dict[str, Tensor]:
    """``score_robot_moves``' wall keywords from an observation (batch ``[...]``): ``wall_center``,
    ``wall_half_size`` ``[..., W, 2]``, ``wall_view`` ``[..., N]`` and, with the grid test,
    ``wall_grid`` ``[..., 2]``; empty without walls."""
    if "walls" not in obs.keys():
        return {}
    walls = obs["walls"]
    out = {"wall_center": walls["center"], "wall_half_size": walls["half_size"],
           "wall_view": obs["entities", "wall_view"]}
    if "grid" in walls.keys():
        out["wall_grid"] = walls["grid"]
    return out
