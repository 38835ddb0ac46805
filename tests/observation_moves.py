"""``score_robot_moves`` on an env observation: the tests' way to score a robot move from what
``CrowdNavEnv`` observes (the lookahead passes the same tensors one by one to its compiled function)."""

from __future__ import annotations

from tensordict import TensorDictBase
from torch import Tensor

from ebcadrl.sim.reward import RewardFunction
from ebcadrl.sim.transition import MoveResult, observation_walls, score_robot_moves


def score_observation_moves(
    reward_fn: RewardFunction,
    obs: TensorDictBase,
    robot_velocity: Tensor,
    *,
    time_step: float,
    entity_next_position: Tensor | None = None,
) -> MoveResult:
    """``score_robot_moves`` for an env observation ``obs`` (batch ``[...]``, ``CrowdNavEnv`` keys,
    its walls included where it has them).

    ``robot_velocity`` ``[..., A, 2]`` m/s; the entities move to ``entity_next_position`` (default:
    the observation's oracle preview ``("entities", "next_position")``).
    """
    robot, crowd = obs["robot"], obs["entities"]
    return score_robot_moves(
        reward_fn,
        robot_position=robot["position"],
        robot_velocity=robot_velocity,
        robot_goal=robot["goal"],
        robot_radius=robot["radius"],
        entity_position=crowd["position"],
        entity_next_position=crowd["next_position"] if entity_next_position is None else entity_next_position,
        entity_radius=crowd["radius"],
        entity_type=crowd["type"],
        present=crowd["present"],
        time=obs["time"],
        d_max=obs["d_max"],
        time_step=time_step,
        **observation_walls(obs),
    )
