"""The reward functions: EB-CADRL (paper §3.1), SARL (CrowdNav) and SARL-GP, one batched code path.

The same ``RewardFunction`` serves the environment (batch ``[B]``) and the one-step lookahead
(``[B, A]``); see docs/design.md §3.5 for the branch table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

import torch

from ebcadrl.sim.entities import TYPE_NAMES

REWARD_CLOCKS = ("end", "start")


class Outcome(IntEnum):
    """What a step ended in. COLLISION and SUCCESS terminate, TIMEOUT truncates."""

    RUNNING = 0
    SUCCESS = 1
    COLLISION = 2
    TIMEOUT = 3

    @property
    def label(self) -> str:
        """The name episode records, their CSVs and the drawn frames use: ``success``, ``collision``,
        ``timeout`` or ``running``."""
        return self.name.lower()


@dataclass
class CollisionPenalty:
    """R_coll per entity type (reward added on collision; ≤ 0)."""

    adult: float = -1.0
    bicycle: float = -1.5
    child: float = -2.0
    obstacle: float = -0.5


@dataclass
class Discomfort:
    """Discomfort branch of one type: ``(d − distance)·penalty·Δt`` when ``d < distance`` (m, 1/s).

    ``distance = 0`` switches the branch off for that type (``d ≤ 0`` is already a collision)."""

    distance: float = 0.0
    penalty: float = 0.0


@dataclass
class DiscomfortByType:
    """d_disc and p_disc per entity type (paper's reward setup; none for obstacles)."""

    adult: Discomfort = field(default_factory=lambda: Discomfort(0.1, 0.5))
    bicycle: Discomfort = field(default_factory=lambda: Discomfort(0.2, 1.0))
    child: Discomfort = field(default_factory=lambda: Discomfort(0.2, 1.0))
    obstacle: Discomfort = field(default_factory=lambda: Discomfort(0.0, 0.0))


@dataclass
class RewardConfig:
    """Reward settings; the defaults are EB-CADRL's.

    success: reward on reaching the goal, plus R_time when ``time_bonus``. t_pref: seconds (< t_max).
    proximity: add R_prox = 1 − d_g/d_max on collision and use it as the timeout reward; without it
    the timeout reward is ``timeout`` and collisions get R_coll alone.
    """

    collision: CollisionPenalty = field(default_factory=CollisionPenalty)
    discomfort: DiscomfortByType = field(default_factory=DiscomfortByType)
    success: float = 1.0
    time_bonus: bool = True
    t_pref: float = 10.0
    proximity: bool = True
    timeout: float = 0.0


def _finite(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{key} must be finite, got {value}")
    return float(value)


def validate_reward(cfg: RewardConfig, prefix: str = "reward") -> None:
    """Raise ``ValueError`` naming the key (e.g. ``reward.discomfort.child.distance``) for bad settings."""
    for name in TYPE_NAMES:
        key = f"{prefix}.collision.{name}"
        if _finite(getattr(cfg.collision, name), key) > 0:
            raise ValueError(f"{key} is a penalty and must be <= 0, got {getattr(cfg.collision, name)}")
        disc = getattr(cfg.discomfort, name)
        for attr in ("distance", "penalty"):
            key = f"{prefix}.discomfort.{name}.{attr}"
            if _finite(getattr(disc, attr), key) < 0:
                raise ValueError(f"{key} must be >= 0, got {getattr(disc, attr)}")
    _finite(cfg.success, f"{prefix}.success")
    _finite(cfg.timeout, f"{prefix}.timeout")
    if _finite(cfg.t_pref, f"{prefix}.t_pref") <= 0:
        raise ValueError(f"{prefix}.t_pref must be > 0 s, got {cfg.t_pref}")
    for attr in ("time_bonus", "proximity"):
        if not isinstance(getattr(cfg, attr), bool):
            raise ValueError(f"{prefix}.{attr} must be a bool, got {getattr(cfg, attr)!r}")


class RewardOutcome(NamedTuple):
    """Per-step reward and events, all in the broadcast batch shape ``[...]``.

    reward float32; outcome int64 (``Outcome``); collided_type int64 (the argmin type on collision,
    −1 otherwise); closest_type int64 (argmin type of d_by_type, −1 when no entity is present);
    discomfort bool (the discomfort branch fired).
    """

    reward: torch.Tensor
    outcome: torch.Tensor
    collided_type: torch.Tensor
    closest_type: torch.Tensor
    discomfort: torch.Tensor


class RewardFunction:
    """Batched reward, first matching branch wins (docs/design.md §3.5):

    1. t ≥ t_max and not at goal → R_prox (or ``timeout`` without proximity); TIMEOUT
    2. d_min ≤ 0 → R_coll(e*) (+ R_prox); COLLISION
    3. at goal (d_g < robot radius) → success (+ R_time); SUCCESS
    4. d(e*) < d_disc(e*) → (d(e*) − d_disc(e*))·p_disc(e*)·Δt; RUNNING with discomfort
    5. otherwise 0; RUNNING

    with e* the type attaining d_min (ties to the lowest type id). ``time_step`` and ``time_limit``
    (t_max) in seconds.

    Two options of the world (``env.reward_clock``, ``env.success_proximity``; docs/design.md §11),
    whose defaults are the paper's: ``clock="start"`` evaluates the timeout test and R_time at the
    step's start time (the release's ``global_time``) instead of its end; ``success_proximity`` pays
    R_prox + R_time on success (the release's 1 − d_g/d_max + R_time) instead of ``success`` + R_time.
    """

    def __init__(
        self,
        cfg: RewardConfig,
        *,
        time_step: float,
        time_limit: float,
        device: torch.device | str | None = None,
        clock: str = "end",
        success_proximity: bool = False,
    ) -> None:
        validate_reward(cfg)
        if clock not in REWARD_CLOCKS:
            raise ValueError(f"env.reward_clock must be one of {list(REWARD_CLOCKS)}, got {clock!r}")
        self.clock, self.success_proximity = clock, bool(success_proximity)
        if not (math.isfinite(time_step) and time_step > 0):
            raise ValueError(f"env.time_step must be > 0 s, got {time_step}")
        if not (math.isfinite(time_limit) and time_limit > 0):
            raise ValueError(f"env.time_limit must be > 0 s, got {time_limit}")
        if cfg.time_bonus and cfg.t_pref >= time_limit:
            raise ValueError(
                f"reward.t_pref ({cfg.t_pref} s) must be < env.time_limit ({time_limit} s) "
                "when reward.time_bonus is on"
            )
        self.cfg = cfg
        self.time_step = float(time_step)
        self.time_limit = float(time_limit)
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.collision_penalty = torch.tensor(
            [getattr(cfg.collision, n) for n in TYPE_NAMES], dtype=torch.float32, device=self.device
        )
        self.discomfort_distance = torch.tensor(
            [getattr(cfg.discomfort, n).distance for n in TYPE_NAMES], dtype=torch.float32, device=self.device
        )
        self.discomfort_penalty = torch.tensor(
            [getattr(cfg.discomfort, n).penalty for n in TYPE_NAMES], dtype=torch.float32, device=self.device
        )

    def to(self, device: torch.device | str) -> RewardFunction:
        """Move the per-type tensors to ``device`` (in place); returns self."""
        self.device = torch.device(device)
        self.collision_penalty = self.collision_penalty.to(self.device)
        self.discomfort_distance = self.discomfort_distance.to(self.device)
        self.discomfort_penalty = self.discomfort_penalty.to(self.device)
        return self

    def time_reward(self, time: torch.Tensor) -> torch.Tensor:
        """R_time(t): 1 before t_pref, linear to 0 at t_max, 0 after. ``time`` [...] s → [...]."""
        t_max, t_pref = self.time_limit, self.cfg.t_pref
        ramp = ((t_max - time) / (t_max - t_pref)).clamp(min=0.0)
        return torch.where(time < t_pref, torch.ones_like(ramp), ramp)

    def __call__(
        self,
        d_by_type: torch.Tensor,
        goal_distance: torch.Tensor | float,
        time: torch.Tensor | float,
        d_max: torch.Tensor | float,
        robot_radius: torch.Tensor | float,
    ) -> RewardOutcome:
        """Reward of one step.

        d_by_type ``[..., NUM_ENTITY_TYPES]``: swept per-type minimum surface distances (m, +inf for
        absent types) from ``min_distance_by_type``; goal_distance ``[...]``: the robot's end-of-step
        distance to its goal (m); time ``[...]``: time at the END of the step (s); d_max ``[...]``: the
        robot's start-to-goal distance (m); robot_radius ``[...]`` (m). Non-batch arguments may be
        floats or any tensor broadcasting to ``[...]``.
        """
        cfg = self.cfg
        device = d_by_type.device
        coll_pen = self.collision_penalty.to(device)
        disc_dist = self.discomfort_distance.to(device)
        disc_pen = self.discomfort_penalty.to(device)
        d_by_type = d_by_type.to(torch.float32)

        def as_t(x: torch.Tensor | float) -> torch.Tensor:
            return torch.as_tensor(x, dtype=torch.float32, device=device)

        goal_distance, time, d_max, robot_radius = map(as_t, (goal_distance, time, d_max, robot_radius))

        d_min, e_star = d_by_type.min(dim=-1)  # first minimum → lowest type id on ties
        shape = torch.broadcast_shapes(
            d_min.shape, goal_distance.shape, time.shape, d_max.shape, robot_radius.shape
        )
        d_min, e_star = d_min.expand(shape), e_star.expand(shape)

        at_goal = goal_distance < robot_radius
        if self.clock == "start":
            # the release's timeout test comes first and takes no notice of the goal
            time = time - self.time_step
            is_timeout = time >= self.time_limit
        else:
            is_timeout = (time >= self.time_limit) & ~at_goal
        is_collision = ~is_timeout & (d_min <= 0)
        is_success = ~is_timeout & ~is_collision & at_goal
        d_disc = disc_dist[e_star]
        is_discomfort = ~is_timeout & ~is_collision & ~is_success & (d_min < d_disc)

        zero = torch.zeros((), dtype=torch.float32, device=device)
        prox = 1.0 - goal_distance / d_max
        timeout_reward = prox if cfg.proximity else zero + cfg.timeout
        collision_reward = coll_pen[e_star] + (prox if cfg.proximity else zero)
        success_base = prox if self.success_proximity else zero + cfg.success
        success_reward = success_base + (self.time_reward(time) if cfg.time_bonus else zero)
        discomfort_reward = (d_min - d_disc) * disc_pen[e_star] * self.time_step

        reward = torch.where(
            is_timeout,
            timeout_reward,
            torch.where(
                is_collision,
                collision_reward,
                torch.where(is_success, success_reward, torch.where(is_discomfort, discomfort_reward, zero)),
            ),
        ).expand(shape)

        outcome = torch.full(shape, int(Outcome.RUNNING), dtype=torch.int64, device=device)
        outcome = torch.where(is_success, int(Outcome.SUCCESS), outcome)
        outcome = torch.where(is_collision, int(Outcome.COLLISION), outcome)
        outcome = torch.where(is_timeout, int(Outcome.TIMEOUT), outcome)
        minus_one = torch.full_like(e_star, -1)
        collided_type = torch.where(is_collision, e_star, minus_one)
        closest_type = torch.where(d_min < math.inf, e_star, minus_one)
        return RewardOutcome(
            reward=reward.to(torch.float32).contiguous(),
            outcome=outcome,
            collided_type=collided_type,
            closest_type=closest_type,
            discomfort=is_discomfort,
        )
