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

from ebcadrl.models.compiled import FROZEN_KERNELS
from ebcadrl.models.features import robot_centric_features
from ebcadrl.runtime import PRECISIONS
from ebcadrl.sim.reward import Outcome, RewardFunction
from ebcadrl.sim.transition import observation_walls, score_robot_moves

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
# What a scene with walls adds (``CrowdNavEnv``'s observation with ``scenario.walls.count`` > 0).
WALL_KEYS = [("walls", "center"), ("walls", "half_size"), ("entities", "wall_view")]


@dataclass
class PolicyConfig:
    """Acting: the crowd model inside the lookahead and the value network's precision.

    human_model: ``oracle`` uses the env's exact preview of the entities' next step;
    ``constant_velocity`` extrapolates their current velocities (what a real robot could do).
    precision: ``auto``, ``float32`` or ``bfloat16`` (autocast of the value network while acting);
    ``auto`` takes bfloat16 where the device computes it natively (``runtime.choose_precision``).
    bootstrap_terminal: add γ̄·V(s') also for candidates that end the episode (the paper and the
    authors' release do); ``false`` scores successes, collisions and timeouts by their reward alone.
    compile: act through a compiled value network in ``precision``, with the candidates' moves, rewards
    and features compiled too: in evaluation a copy whose weights are frozen
    (``models.compiled.FrozenValueNetwork``), in training the live network
    (``models.compiled.CompiledValueNetwork``), which sees every update.
    kernel: how a frozen copy runs (``models.compiled.frozen_kernel``): ``auto`` takes the fused AMX
    kernel for a SARL / EB-CADRL network in bfloat16 on a CPU with AMX and Inductor elsewhere; ``amx``
    insists on the kernel (an error where it cannot run), ``inductor`` on torch.compile. With
    ``compile`` in training, the AMX kernel also plays acting, validation and test, on a snapshot of
    the weights retaken after every round of updates and before each evaluation; otherwise they run
    through the compiled live network.
    """

    human_model: str = "oracle"
    precision: str = "auto"
    bootstrap_terminal: bool = True
    compile: bool = False
    kernel: str = "auto"


def validate_policy(cfg: PolicyConfig, prefix: str = "policy") -> None:
    """Raise ``ValueError`` naming the key for unknown settings."""
    if cfg.human_model not in ("oracle", "constant_velocity"):
        raise ValueError(
            f"{prefix}.human_model must be 'oracle' or 'constant_velocity', got {cfg.human_model!r}"
        )
    if cfg.precision not in PRECISIONS:
        raise ValueError(f"{prefix}.precision must be one of {list(PRECISIONS)}, got {cfg.precision!r}")
    if cfg.kernel not in FROZEN_KERNELS:
        raise ValueError(f"{prefix}.kernel must be one of {list(FROZEN_KERNELS)}, got {cfg.kernel!r}")
    if cfg.kernel == "amx" and cfg.precision == "float32":
        raise ValueError(f"{prefix}.kernel 'amx' runs bfloat16 only: set {prefix}.precision=bfloat16 "
                         f"(got {cfg.precision!r}) or {prefix}.kernel=auto")


def candidate_inputs(
    reward_fn: RewardFunction,
    actions: Tensor,
    robot_position: Tensor,
    robot_goal: Tensor,
    robot_radius: Tensor,
    robot_v_pref: Tensor,
    entity_position: Tensor,
    entity_velocity: Tensor,
    entity_next_position: Tensor,
    entity_next_velocity: Tensor,
    entity_radius: Tensor,
    entity_type: Tensor,
    present: Tensor,
    time: Tensor,
    d_max: Tensor,
    *,
    time_step: float,
    oracle: bool,
    typed_features: bool,
    wall_center: Tensor | None = None,
    wall_half_size: Tensor | None = None,
    wall_view: Tensor | None = None,
    wall_grid: Tensor | None = None,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """What the value network and the argmax need for every candidate of ``B`` envs and ``A`` actions.

    Inputs are one observation's tensors (``OBSERVATION_KEYS``): robot ``[B, 2]`` (m) / ``[B]``,
    entities ``[B, N, 2]`` / ``[B, N]``, ``time``, ``d_max`` ``[B]``; ``actions`` ``[A, 2]`` m/s.
    ``oracle``: the entities move to the observation's preview of their next step; otherwise at their
    current velocity for ``time_step`` s. ``typed_features``: append the entity-type one-hot.
    Walls (``WALL_KEYS``, optional): ``wall_center``/``wall_half_size`` ``[B, W, 2]`` m and
    ``wall_view`` ``[B, N]``, and ``wall_grid`` ``[B, 2]`` with the release's grid test, scored as
    ``score_robot_moves`` scores them.

    Returns the candidates' reward and outcome ``[B, A]`` (the env's reward function on the move), the
    value network's input for the next joint states ``[B, A, N, F]`` and their ``present`` mask
    ``[B, A, N]`` (a broadcast view).
    """
    if not oracle:
        entity_next_velocity = entity_velocity
        entity_next_position = entity_position + entity_velocity * time_step
    batch = robot_position.shape[:-1]
    A, N = actions.shape[0], entity_position.shape[-2]
    velocity = actions.expand(*batch, A, 2)
    move = score_robot_moves(
        reward_fn,
        robot_position=robot_position,
        robot_velocity=velocity,
        robot_goal=robot_goal,
        robot_radius=robot_radius,
        entity_position=entity_position,
        entity_next_position=entity_next_position,
        entity_radius=entity_radius,
        entity_type=entity_type,
        present=present,
        time=time,
        d_max=d_max,
        time_step=time_step,
        wall_center=wall_center,
        wall_half_size=wall_half_size,
        wall_view=wall_view,
        wall_grid=wall_grid,
    )
    per_action = (*batch, A, N)
    features = robot_centric_features(
        move.robot_position,
        velocity,
        robot_goal.unsqueeze(-2).expand(*batch, A, 2),
        robot_radius.unsqueeze(-1).expand(*batch, A),
        robot_v_pref.unsqueeze(-1).expand(*batch, A),
        entity_next_position.unsqueeze(-3).expand(*per_action, 2),
        entity_next_velocity.unsqueeze(-3).expand(*per_action, 2),
        entity_radius.unsqueeze(-2).expand(per_action),
        entity_type.unsqueeze(-2).expand(per_action) if typed_features else None,
    )
    return move.outcome.reward, move.outcome.outcome, features, present.unsqueeze(-2).expand(per_action)


class OneStepLookahead(TensorDictModuleBase):
    """Greedy one-step lookahead policy over a fixed action set.

    Reads the env observation (``OBSERVATION_KEYS``) and writes ``action`` (``[B]`` int64, the first
    argmax) and ``lookahead_value`` (``[B]``, the chosen candidate's R + γ̄·V). ``discount`` is
    γ^(Δt·v_pref), the per-step discount of the paper. ``compile_candidates``: build the candidates'
    moves, rewards and features (``candidate_inputs``) through ``torch.compile`` (one compilation per
    batch size; the last float bit of a distance, reward or feature may differ from eager).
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
        compile_candidates: bool = False,
    ) -> None:
        super().__init__()
        validate_policy(PolicyConfig(human_model, precision, bootstrap_terminal))
        if precision not in ("float32", "bfloat16"):
            raise ValueError(f"OneStepLookahead runs float32 or bfloat16, got {precision!r} "
                             "(resolve 'auto' with runtime.choose_precision first)")
        self.value_network = value_network
        self.reward_fn = reward_fn
        self.register_buffer("actions", actions.to(torch.float32))  # [A, 2] m/s
        self.time_step = float(time_step)
        self.discount = float(discount)
        self.human_model = human_model
        self.precision = precision
        self.bootstrap_terminal = bootstrap_terminal
        # About a hundred elementwise ops and reductions on [B, A, N] (the swept distances, the reward,
        # the features) become a few kernels; a new B compiles in seconds.
        self._candidates = (torch.compile(candidate_inputs, dynamic=False) if compile_candidates
                            else candidate_inputs)

    def candidates(self, td: TensorDictBase) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``candidate_inputs`` of the observation ``td`` (batch ``[B]``): reward and outcome
        ``[B, A]``, the next joint states' features ``[B, A, N, F]`` and ``present`` ``[B, A, N]``."""
        return self._candidates(
            self.reward_fn,
            self.actions,
            td["robot", "position"],
            td["robot", "goal"],
            td["robot", "radius"],
            td["robot", "v_pref"],
            td["entities", "position"],
            td["entities", "velocity"],
            td["entities", "next_position"],
            td["entities", "next_velocity"],
            td["entities", "radius"],
            td["entities", "type"],
            td["entities", "present"],
            td["time"],
            td["d_max"],
            time_step=self.time_step,
            oracle=self.human_model == "oracle",
            typed_features=getattr(self.value_network, "entity_type", True),
            **observation_walls(td),
        )

    def candidate_values(self, td: TensorDictBase) -> tuple[Tensor, Tensor, Tensor]:
        """Reward, next-state value and total value of every candidate: three ``[B, A]`` tensors."""
        reward, outcome, features, present = self.candidates(td)
        with torch.autocast(
            device_type=features.device.type, dtype=torch.bfloat16, enabled=self.precision == "bfloat16"
        ):
            next_value = self.value_network(features, present).squeeze(-1).float()
        bootstrap = next_value
        if not self.bootstrap_terminal:
            # Candidates that end the episode (success, collision, timeout) have no future, as in
            # the default TD labels (algo.timeout_labels=terminal).
            ended = outcome != Outcome.RUNNING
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
