"""``OneStepLookahead``: act by argmax_a R(s, a) + γ^(Δt·v_pref)·V(s'_a) over all candidate actions.

For ``B`` envs and ``A`` actions it builds the ``B×A`` next joint states at once (the robot moved by
each action, the entities moved by the env's oracle preview or at constant velocity), scores them with
the environment's own reward function (``ebcadrl.sim.transition``) and evaluates all of them with one
batched call of the value network.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import Tensor, nn

from ebcadrl.models.features import robot_centric_features
from ebcadrl.sim.reward import Outcome, RewardFunction
from ebcadrl.sim.transition import score_observation_moves

OBSERVATION_KEYS = [
    ("robot", "position"),
    ("robot", "velocity"),
    ("robot", "goal"),
    ("robot", "radius"),
    ("robot", "v_pref"),
    ("entities", "position"),
    ("entities", "velocity"),
    ("entities", "radius"),
    ("entities", "type"),
    ("entities", "present"),
    ("entities", "next_position"),
    ("entities", "next_velocity"),
    "time",
    "d_max",
]


@dataclass
class PolicyConfig:
    """Acting: the crowd model inside the lookahead and the value network's precision.

    human_model: ``oracle`` uses the env's exact preview of the entities' next step;
    ``constant_velocity`` extrapolates their current velocities (what a real robot could do).
    precision: ``float32`` or ``bfloat16`` (autocast of the value network while acting).
    bootstrap_terminal: add γ̄·V(s') also for candidates that end the episode (the paper and the
    authors' release do); ``false`` scores successes and collisions by their reward alone.
    compile: act through a compiled value network in ``precision``, with compiled candidate features:
    in evaluation a copy whose weights are frozen (``models.compiled.FrozenValueNetwork``), in training
    the live network (``models.compiled.CompiledValueNetwork``), which sees every update.
    """

    human_model: str = "oracle"
    precision: str = "float32"
    bootstrap_terminal: bool = True
    compile: bool = False


def validate_policy(cfg: PolicyConfig, prefix: str = "policy") -> None:
    """Raise ``ValueError`` naming the key for unknown settings."""
    if cfg.human_model not in ("oracle", "constant_velocity"):
        raise ValueError(
            f"{prefix}.human_model must be 'oracle' or 'constant_velocity', got {cfg.human_model!r}"
        )
    if cfg.precision not in ("float32", "bfloat16"):
        raise ValueError(f"{prefix}.precision must be 'float32' or 'bfloat16', got {cfg.precision!r}")


class OneStepLookahead(TensorDictModuleBase):
    """Greedy one-step lookahead policy over a fixed action set.

    Reads the env observation (``OBSERVATION_KEYS``) and writes ``action`` (``[B]`` int64, the first
    argmax) and ``lookahead_value`` (``[B]``, the chosen candidate's R + γ̄·V). ``discount`` is
    γ^(Δt·v_pref), the per-step discount of the paper. ``compile_features``: build the candidates'
    features through ``torch.compile`` (one compilation per batch size; the last float bit may differ).
    """

    in_keys = OBSERVATION_KEYS
    out_keys = ["action", "lookahead_value"]

    def __init__(
        self,
        value_network: nn.Module,
        reward_fn: RewardFunction,
        actions: Tensor,
        *,
        time_step: float,
        discount: float,
        human_model: Literal["oracle", "constant_velocity"] = "oracle",
        precision: Literal["float32", "bfloat16"] = "float32",
        bootstrap_terminal: bool = True,
        compile_features: bool = False,
    ) -> None:
        super().__init__()
        validate_policy(PolicyConfig(human_model, precision, bootstrap_terminal))
        self.value_network = value_network
        self.reward_fn = reward_fn
        self.register_buffer("actions", actions.to(torch.float32))  # [A, 2] m/s
        self.time_step = float(time_step)
        self.discount = float(discount)
        self.human_model = human_model
        self.precision = precision
        self.bootstrap_terminal = bootstrap_terminal
        # Twenty-odd elementwise ops on [B, A, N] become one kernel (a new B compiles in seconds).
        self._features = (torch.compile(robot_centric_features, dynamic=False) if compile_features
                          else robot_centric_features)

    def candidate_values(self, td: TensorDictBase) -> tuple[Tensor, Tensor, Tensor]:
        """Reward, next-state value and total value of every candidate: three ``[B, A]`` tensors."""
        robot_position = td["robot", "position"]
        entity_position = td["entities", "position"]
        if self.human_model == "oracle":
            next_position, next_velocity = td["entities", "next_position"], td["entities", "next_velocity"]
        else:
            next_velocity = td["entities", "velocity"]
            next_position = entity_position + next_velocity * self.time_step
        batch = robot_position.shape[:-1]
        A = self.actions.shape[0]
        velocity = self.actions.expand(*batch, A, 2)
        move = score_observation_moves(
            self.reward_fn, td, velocity, time_step=self.time_step, entity_next_position=next_position
        )
        N = entity_position.shape[-2]
        per_action = (*batch, A, N)
        entity_type = td["entities", "type"] if getattr(self.value_network, "entity_type", True) else None
        features = self._features(
            move.robot_position,
            velocity,
            td["robot", "goal"].unsqueeze(-2).expand(*batch, A, 2),
            td["robot", "radius"].unsqueeze(-1).expand(*batch, A),
            td["robot", "v_pref"].unsqueeze(-1).expand(*batch, A),
            next_position.unsqueeze(-3).expand(*per_action, 2),
            next_velocity.unsqueeze(-3).expand(*per_action, 2),
            td["entities", "radius"].unsqueeze(-2).expand(per_action),
            None if entity_type is None else entity_type.unsqueeze(-2).expand(per_action),
        )
        present = td["entities", "present"].unsqueeze(-2).expand(per_action)
        with torch.autocast(
            device_type=features.device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16"
        ):
            next_value = self.value_network(features, present).squeeze(-1).float()
        reward = move.outcome.reward
        bootstrap = next_value
        if not self.bootstrap_terminal:
            # Terminal candidates (success, collision) have no future; a timeout still bootstraps,
            # as in the TD labels.
            outcome = move.outcome.outcome
            ended = (outcome == Outcome.SUCCESS) | (outcome == Outcome.COLLISION)
            bootstrap = torch.where(ended, torch.zeros_like(next_value), next_value)
        return reward, next_value, reward + self.discount * bootstrap

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """Write ``action`` and ``lookahead_value`` into ``td`` (batch ``[B]``)."""
        with torch.inference_mode():
            _, _, value = self.candidate_values(td)
            action = value.argmax(dim=-1)  # ties go to the first (lowest) index
            best = value.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        # Cloned outside inference mode so that downstream code (replay, losses) gets normal tensors.
        td.set("action", action.clone())
        td.set("lookahead_value", best.clone())
        return td
