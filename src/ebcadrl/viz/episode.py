"""One env row's states over one episode (``Episode``), recorded from a rollout or played here."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from ebcadrl.sim.entities import TYPE_NAMES
from ebcadrl.sim.env import CrowdNavEnv
from ebcadrl.sim.reward import Outcome


@dataclass
class Episode:
    """The recorded states of one env row over one episode: F = T + 1 frames (frame 0 = after reset).

    time ``[F]`` s; robot_position ``[F, 2]`` m; robot_goal ``[2]`` m; robot_radius m; entity_position
    ``[F, N, 2]`` m; entity_radius ``[N]`` m; entity_type ``[N]`` (``EntityType``); present ``[N]`` bool;
    entity_goal ``[N, 2]`` m or None (the observation does not carry goals); outcome ``success`` /
    ``collision`` / ``timeout`` / ``running``; collided_type: a type name or None; wall_center,
    wall_half_size ``[W, 2]`` m: the walls' rectangles (None without walls).
    """

    time: np.ndarray
    robot_position: np.ndarray
    robot_goal: np.ndarray
    robot_radius: float
    entity_position: np.ndarray
    entity_radius: np.ndarray
    entity_type: np.ndarray
    present: np.ndarray
    entity_goal: np.ndarray | None = None
    outcome: str = Outcome.RUNNING.label
    collided_type: str | None = None
    scene_id: int | None = None
    wall_center: np.ndarray | None = None
    wall_half_size: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.time.shape[0])

    def frame_at(self, t: float) -> int:
        """The frame index closest to time ``t`` (s), clipped to the episode."""
        return int(np.clip(np.argmin(np.abs(self.time - t)), 0, self.num_frames - 1))


def _np(x: torch.Tensor) -> np.ndarray:
    return x.detach().to("cpu", torch.float64 if x.is_floating_point() else x.dtype).numpy()


def episode_from_steps(
    steps: Sequence[TensorDictBase], *, row: int = 0, entity_goal: np.ndarray | None = None
) -> Episode:
    """An ``Episode`` from the stepped TensorDicts of a rollout (each: the observation before a step at
    the root, the step's result under ``"next"``; batch ``[B]``), for env row ``row``. The episode ends
    at the row's first ``done`` (steps after it are ignored)."""
    if not steps:
        raise ValueError("episode_from_steps: no steps")
    first = steps[0]
    obs = [first]
    for td in steps:
        obs.append(td["next"])
        if bool(td["next", "done"][row].any()):
            break
    last = obs[-1]
    ent = first["entities"]
    collided, outcome = -1, Outcome.RUNNING
    if "info" in last.keys():
        collided = int(last["info", "collided_type"][row])
        outcome = Outcome(int(last["info", "outcome"][row]))
    hit = TYPE_NAMES[collided] if outcome == Outcome.COLLISION and 0 <= collided < len(TYPE_NAMES) else None
    return Episode(
        time=np.array([float(o["time"][row]) for o in obs]),
        robot_position=np.stack([_np(o["robot", "position"][row]) for o in obs]),
        robot_goal=_np(first["robot", "goal"][row]),
        robot_radius=float(first["robot", "radius"][row]),
        entity_position=np.stack([_np(o["entities", "position"][row]) for o in obs]),
        entity_radius=_np(ent["radius"][row]),
        entity_type=_np(ent["type"][row]).astype(np.int64),
        present=_np(ent["present"][row]).astype(bool),
        entity_goal=None if entity_goal is None else np.asarray(entity_goal, dtype=np.float64),
        outcome=outcome.label,
        collided_type=hit,
        scene_id=int(first["info", "scene_id"][row]) if "info" in first.keys() else None,
        **_walls(first, row),
    )


def _walls(obs: TensorDictBase, row: int) -> dict:
    """The ``Episode`` wall fields of env row ``row`` of an observation (none without walls)."""
    if "walls" not in obs.keys():
        return {}
    return {"wall_center": _np(obs["walls", "center"][row]),
            "wall_half_size": _np(obs["walls", "half_size"][row])}


def record_episode(env: CrowdNavEnv, policy, scene_id: int, *, max_steps: int | None = None) -> Episode:
    """Play scene ``scene_id`` of ``env``'s split with the greedy ``policy`` on row 0 of ``env`` (other
    rows play the next scenes and are ignored) and record it, entity goals included."""
    if scene_id < 0:
        raise ValueError(f"seed={scene_id}: scene ids are >= 0")
    env.next_scene_id = int(scene_id)
    td = env.reset()
    goals = _np(env.simulator_state()["state"]["ent_goal"][0])  # observations carry no goals
    limit = max_steps if max_steps is not None else int(math.ceil(env.cfg.time_limit / env.time_step)) + 1
    steps = []
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        for _ in range(limit):
            td = policy(td)
            stepped, td = env.step_and_maybe_reset(td)
            steps.append(stepped.clone())
            if bool(stepped["next", "done"][0].any()):
                break
    return episode_from_steps(steps, row=0, entity_goal=goals)
