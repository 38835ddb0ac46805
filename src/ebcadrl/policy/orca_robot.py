"""The ORCA-driven robot: the imitation-learning demonstrator and the non-learned baseline
(docs/design.md §4).

The robot is one more ORCA agent that sees every present entity (static discs included; walls as their
view discs, not yet as polygons), heads for its goal at ``v_pref`` and keeps a safety space of 0.15 m.
It emits a continuous velocity, so it drives a ``CrowdNavEnv`` built with ``action_mode="velocity"``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from ebcadrl.policy.lookahead import OBSERVATION_KEYS
from ebcadrl.sim.entities import EntityType
from ebcadrl.sim.env import ORCA_RADIUS_PAD, OrcaConfig, orca_step
from ebcadrl.sim.orca import preferred_velocity


class OrcaRobotPolicy(TensorDictModuleBase):
    """Writes ``action`` (``[B, 2]`` m/s): the robot's ORCA velocity for the current observation."""

    # What the lookahead reads, less the oracle preview and the clock: ORCA needs the current state only.
    in_keys = [k for k in OBSERVATION_KEYS if isinstance(k, tuple) and not k[1].startswith("next_")]
    out_keys = ["action"]

    def __init__(self, orca: OrcaConfig, *, time_step: float, safety_space: float = 0.15) -> None:
        super().__init__()
        self.orca = orca
        self.time_step = float(time_step)
        self.safety_space = float(safety_space)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        """Solve ORCA with the robot as agent 0 followed by the entities; keep the robot's answer."""
        o, dt = self.orca, self.time_step
        robot_pos = td["robot", "position"].unsqueeze(-2)
        robot_vel = td["robot", "velocity"].unsqueeze(-2)
        v_pref = td["robot", "v_pref"].unsqueeze(-1)
        pref = preferred_velocity(robot_pos, td["robot", "goal"].unsqueeze(-2), v_pref, dt)
        ent_vel = td["entities", "velocity"]
        ent_speed = torch.linalg.vector_norm(ent_vel, dim=-1)
        # Entities are static for the robot when they never move (obstacles, wall discs): type 3.
        static = td["entities", "type"] == EntityType.OBSTACLE
        position = torch.cat([robot_pos, td["entities", "position"]], dim=-2)
        velocity = torch.cat([robot_vel, ent_vel], dim=-2)
        # The entities' own preferred velocities are unknown to the robot: their current velocity stands in.
        pref_all = torch.cat([pref, ent_vel], dim=-2)
        radius = torch.cat(
            [
                td["robot", "radius"].unsqueeze(-1) + ORCA_RADIUS_PAD + self.safety_space,
                td["entities", "radius"] + ORCA_RADIUS_PAD,
            ],
            dim=-1,
        )
        max_speed = torch.cat([v_pref, torch.where(static, torch.zeros_like(ent_speed), ent_speed)], dim=-1)
        present = torch.cat([torch.ones_like(static[..., :1]), td["entities", "present"]], dim=-1)
        static_all = torch.cat([torch.zeros_like(static[..., :1]), static], dim=-1)
        with torch.no_grad():
            new_velocity = orca_step(
                o,
                position,
                velocity,
                pref_all,
                radius,
                max_speed,
                static=static_all,
                present=present,
                time_step=dt,
            )
        td.set("action", new_velocity[..., 0, :])
        return td
