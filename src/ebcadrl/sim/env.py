"""``CrowdNavEnv``: a batched TorchRL environment of a robot crossing an ORCA crowd (docs/design.md §3).

One instance simulates ``B`` independent scenes at once (``batch_size=[B]``); every step runs one
batched ORCA solve for all entities of all scenes. The observation carries the *oracle preview*: the
entities' state after the next step, which the one-step lookahead uses for all its candidate actions.

With walls (``scenario.walls.count`` > 0) the crowd avoids their rectangles as RVO2 polygon obstacles
(``scenario.walls.seen_by_crowd``), the robot collides with the rectangles (type OBSTACLE), and the
policy sees each wall as a chain of view discs among the entities, which neither ORCA nor the collision
test counts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ebcadrl.sim.actions import holonomic_actions
from ebcadrl.sim.entities import NUM_ENTITY_TYPES, EntitiesConfig, RobotConfig
from ebcadrl.sim.orca import ORCA_KERNELS, orca_velocities, preferred_velocity, unit_preferred_velocity
from ebcadrl.sim.orca_obstacles import ObstacleSet
from ebcadrl.sim.reward import REWARD_CLOCKS, Outcome, RewardConfig, RewardFunction, validate_reward
from ebcadrl.sim.scenarios import (
    ScenarioConfig,
    sample_scenes,
    slot_layout,
    split_seed,
    validate_scenario,
    wall_view_slots,
)
from ebcadrl.sim.scene_file import load_scene_file, scenes_from_file
from ebcadrl.sim.transition import score_robot_moves
from ebcadrl.sim.walls import wall_obstacles

PREFERRED_VELOCITIES = ("v_pref", "unit")
ORCA_RADIUS_PAD = 0.01  # RVO2 drivers inflate every radius by 1 cm (CrowdNav's convention)
SPLITS = ("train", "val", "test")


@dataclass
class OrcaConfig:
    """ORCA parameters of the moving entities (RVO2's names; docs/design.md §3.3)."""

    neighbor_dist: float = 10.0
    max_neighbors: int = 10
    time_horizon: float = 5.0
    time_horizon_obst: float = 5.0  # s, RVO2's timeHorizonObst for walls (CrowdNav's 5)
    safety_space: float = 0.0
    static_responsibility: str = "full"
    # "v_pref": v_pref towards the goal, slowed not to overshoot it (ours); "unit": the release's
    # (g − p)/max(|g − p|, 1), which RVO2 then clips to v_pref (so no entity exceeds 1 m/s)
    preferred_velocity: str = "v_pref"
    compile: bool = False  # torch.compile the torch ORCA step (see kernel): same bits, compiled per process
    # "auto": the step as one C loop on the CPU wherever it applies (no walls; `compile` then serves the
    # torch step of walls and accelerators); "c": always (an error where it cannot run); "torch": never.
    # The same bits every way (orca_velocities' kernel).
    kernel: str = "auto"


@dataclass
class EnvConfig:
    """The simulated world: scenario, robot, crowd motion and episode limits."""

    num_envs: int = 64
    time_step: float = 0.25
    time_limit: float = 35.0
    robot_visible: bool = False
    danger_distance: float = 0.3
    scene_seed: int = 0  # seeds the fixed val/test scenes (the train stream follows the run seed)
    # The release's world (docs/design.md §11); the defaults are the paper's. proximity_scale: R_prox's
    # scale d_max in R_prox = 1 − d_g/d_max, m (null: each scene's start-to-goal distance, the paper's;
    # it is the observation's "d_max"); reward_clock: the time the timeout test and R_time read (end |
    # start of the step); success_proximity: success pays R_prox + R_time.
    proximity_scale: float | None = None
    reward_clock: str = "end"
    success_proximity: bool = False
    scenes: str | None = None  # a JSON scene file (sim/scene_file.py) played instead of sampled scenes
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    orca: OrcaConfig = field(default_factory=OrcaConfig)


def validate_env(cfg: EnvConfig, prefix: str = "env") -> None:
    """Raise ``ValueError`` naming the key for settings the simulator cannot run."""
    if cfg.num_envs < 1:
        raise ValueError(f"{prefix}.num_envs must be >= 1, got {cfg.num_envs}")
    if cfg.time_step <= 0:
        raise ValueError(f"{prefix}.time_step must be positive, got {cfg.time_step}")
    if cfg.time_limit <= cfg.time_step:
        raise ValueError(f"{prefix}.time_limit must exceed env.time_step, got {cfg.time_limit}")
    if cfg.danger_distance < 0:
        raise ValueError(f"{prefix}.danger_distance must be non-negative, got {cfg.danger_distance}")
    o = cfg.orca
    if o.neighbor_dist <= 0:
        raise ValueError(f"{prefix}.orca.neighbor_dist must be positive, got {o.neighbor_dist}")
    if o.max_neighbors < 0:
        raise ValueError(f"{prefix}.orca.max_neighbors must be >= 0, got {o.max_neighbors}")
    if o.time_horizon <= 0:
        raise ValueError(f"{prefix}.orca.time_horizon must be positive, got {o.time_horizon}")
    if o.time_horizon_obst <= 0:
        raise ValueError(f"{prefix}.orca.time_horizon_obst must be positive, got {o.time_horizon_obst}")
    if o.safety_space < 0:
        raise ValueError(f"{prefix}.orca.safety_space must be non-negative, got {o.safety_space}")
    if o.static_responsibility not in ("full", "half"):
        raise ValueError(
            f"{prefix}.orca.static_responsibility must be 'full' or 'half', got {o.static_responsibility!r}"
        )
    if o.preferred_velocity not in PREFERRED_VELOCITIES:
        raise ValueError(f"{prefix}.orca.preferred_velocity must be one of {list(PREFERRED_VELOCITIES)}, "
                         f"got {o.preferred_velocity!r}")
    if o.kernel not in ORCA_KERNELS:
        raise ValueError(f"{prefix}.orca.kernel must be one of {list(ORCA_KERNELS)}, got {o.kernel!r}")
    scale = cfg.proximity_scale
    if scale is not None and not (math.isfinite(float(scale)) and float(scale) > 0):
        raise ValueError(f"{prefix}.proximity_scale must be positive (or null), got {scale}")
    if cfg.reward_clock not in REWARD_CLOCKS:
        raise ValueError(f"{prefix}.reward_clock must be one of {list(REWARD_CLOCKS)}, "
                         f"got {cfg.reward_clock!r}")
    if cfg.scenes is not None:
        load_scene_file(str(cfg.scenes))


def orca_step(
    cfg: OrcaConfig,
    position: torch.Tensor,
    velocity: torch.Tensor,
    pref_velocity: torch.Tensor,
    radius: torch.Tensor,
    max_speed: torch.Tensor,
    *,
    static: torch.Tensor,
    present: torch.Tensor,
    time_step: float,
    compile: bool | None = None,
    obstacles: ObstacleSet | None = None,
) -> torch.Tensor:
    """``orca_velocities`` with the parameters of ``cfg``; tensors ``[..., N, 2]`` / ``[..., N]``,
    returns the new velocities ``[..., N, 2]`` (m/s). ``compile``: overrides ``cfg.compile``;
    ``obstacles``: polygon obstacles of the scenes (batch ``[...]``), avoided with
    ``cfg.time_horizon_obst``."""
    return orca_velocities(
        position,
        velocity,
        pref_velocity,
        radius,
        max_speed,
        time_step=time_step,
        neighbor_dist=cfg.neighbor_dist,
        max_neighbors=cfg.max_neighbors,
        time_horizon=cfg.time_horizon,
        static=static,
        present=present,
        static_responsibility=cfg.static_responsibility,
        obstacles=obstacles,
        time_horizon_obst=None if obstacles is None else cfg.time_horizon_obst,
        compile=cfg.compile if compile is None else compile,
        kernel=cfg.kernel,
    )


class CrowdNavEnv(EnvBase):
    """Batched crowd navigation: ``B`` scenes, each a robot and up to ``N`` typed entities.

    Actions: ``action_mode="discrete"`` takes an index into the 81 holonomic velocities (``[B]``
    int64); ``"velocity"`` takes the robot velocity itself (``[B, 2]`` m/s, for the ORCA robot).
    Scenes of split ``train`` come from the seed given to ``set_seed``; ``val``/``test`` scenes are
    fixed by ``env.scene_seed``. Each reset row takes the next scene id of its split, so scene ``k`` is
    the same on any batch size or device; ``("info", "scene_id")`` tells which scene a row plays.
    """

    def __init__(
        self,
        cfg: EnvConfig,
        entities: EntitiesConfig,
        reward: RewardConfig,
        *,
        num_envs: int | None = None,
        split: str = "train",
        action_mode: str = "discrete",
        device: torch.device | str | None = None,
        seed: int = 0,
    ) -> None:
        validate_env(cfg)
        validate_scenario(cfg.scenario, entities, cfg.robot)
        validate_reward(reward)
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if action_mode not in ("discrete", "velocity"):
            raise ValueError(f"action_mode must be 'discrete' or 'velocity', got {action_mode!r}")
        num_envs = cfg.num_envs if num_envs is None else num_envs
        device = torch.device("cpu" if device is None else device)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.cfg, self.entities_cfg, self.reward_cfg = cfg, entities, reward
        self.split, self.action_mode = split, action_mode
        self.time_step = float(cfg.time_step)
        self.reward_fn = RewardFunction(
            reward, time_step=cfg.time_step, time_limit=cfg.time_limit, device=device,
            clock=cfg.reward_clock, success_proximity=cfg.success_proximity,
        )
        types, static = slot_layout(entities, cfg.scenario)
        self.num_entities = int(types.numel())
        self.num_walls = int(cfg.scenario.walls.count)
        self._wall_view = wall_view_slots(entities, cfg.scenario).to(device)  # [N]
        w = cfg.scenario.walls
        self._wall_grid = (torch.tensor([float(w.grid_size_m), float(w.grid_resolution)], device=device)
                           if self.num_walls and w.robot_collision == "grid" else None)
        self._obstacles: ObstacleSet | None = None  # the crowd's walls, batch [B]
        self.actions = holonomic_actions(float(cfg.robot.v_pref)).to(device)  # [81, 2]
        self._scene_stream_seed = 0
        self._next_scene_id = torch.zeros((), dtype=torch.int64, device=device)
        self._make_specs()
        self._state: TensorDict | None = None
        self._resume_pending = False
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, N, T = self.batch_size[0], self.num_entities, NUM_ENTITY_TYPES
        dev = self.device

        def real(*shape: int) -> Unbounded:
            return Unbounded(shape=(B, *shape), dtype=torch.float32, device=dev)

        def integer(*shape: int) -> Unbounded:
            return Unbounded(shape=(B, *shape), dtype=torch.int64, device=dev)

        def flag(*shape: int) -> Categorical:
            return Categorical(2, shape=(B, *shape), dtype=torch.bool, device=dev)

        robot = Composite(
            position=real(2),
            velocity=real(2),
            goal=real(2),
            radius=real(),
            v_pref=real(),
            heading=real(),
            shape=(B,),
            device=dev,
        )
        crowd = Composite(
            position=real(N, 2),
            velocity=real(N, 2),
            radius=real(N),
            type=Categorical(T, shape=(B, N), dtype=torch.int64, device=dev),
            present=flag(N),
            next_position=real(N, 2),
            next_velocity=real(N, 2),
            shape=(B,),
            device=dev,
        )
        info = Composite(
            outcome=integer(),
            collided_type=integer(),
            closest_type=integer(),
            d_by_type=real(T),
            d_min=real(),
            goal_distance=real(),
            danger=flag(),
            discomfort=flag(),
            scene_id=integer(),
            shape=(B,),
            device=dev,
        )
        walls = {}
        if self.num_walls:
            crowd["wall_view"] = flag(N)
            W = self.num_walls
            walls["walls"] = Composite(center=real(W, 2), half_size=real(W, 2), shape=(B,), device=dev)
            if self._wall_grid is not None:
                walls["walls"]["grid"] = real(2)
        self.observation_spec = Composite(
            robot=robot, entities=crowd, info=info, time=real(), d_max=real(), **walls, shape=(B,), device=dev
        )
        if self.action_mode == "discrete":
            self.action_spec = Categorical(self.actions.shape[0], shape=(B,), dtype=torch.int64, device=dev)
        else:
            v = float(self.cfg.robot.v_pref)
            self.action_spec = Bounded(-v, v, shape=(B, 2), dtype=torch.float32, device=dev)
        self.reward_spec = Unbounded(shape=(B, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=flag(1), terminated=flag(1), truncated=flag(1), shape=(B,), device=dev
        )

    # ------------------------------------------------------------- seeding
    def _set_seed(self, seed: int | None) -> None:
        base = self.cfg.scene_seed if self.split != "train" else (0 if seed is None else int(seed))
        self._scene_stream_seed = split_seed(base, self.split)
        self._next_scene_id.zero_()

    @property
    def next_scene_id(self) -> int:
        """The scene id the next reset row will take (for checkpoints)."""
        return int(self._next_scene_id)

    @next_scene_id.setter
    def next_scene_id(self, value: int) -> None:
        self._next_scene_id.fill_(int(value))

    def simulator_state(self) -> dict:
        """Everything needed to continue the current episodes exactly (plain tensors, for checkpoints)."""
        if self._state is None:
            raise RuntimeError("simulator_state() before the first reset()")
        return {
            "state": self._state.clone().to_dict(),
            "next_scene_id": self._next_scene_id.clone(),
            "stream_seed": self._scene_stream_seed,
        }

    def restore_simulator_state(self, saved: dict) -> None:
        """Put back what ``simulator_state`` returned. The next full ``reset()`` (the one a collector
        makes when it starts) then returns the restored observation instead of new scenes."""
        state = TensorDict(saved["state"], batch_size=self.batch_size, device=self.device)
        if state["ent_position"].shape[-2] != self.num_entities:
            raise ValueError(
                f"saved simulator state has {state['ent_position'].shape[-2]} entity slots, this env "
                f"{self.num_entities}: the checkpoint comes from another entities/env config"
            )
        self._state = state
        self._obstacles = self._crowd_obstacles(state)
        self._next_scene_id.fill_(int(saved["next_scene_id"]))
        self._scene_stream_seed = int(saved["stream_seed"])
        self._resume_pending = True

    def saved_simulator(self) -> dict | None:
        """``simulator_state()``, or None before the first reset (what a ``ParallelEnv``'s workers
        return to the trainer's checkpoint)."""
        return None if self._state is None else self.simulator_state()

    def restore_own_simulator(self, saved: list[dict]) -> None:
        """Restore, from the simulator states of every worker of a ``ParallelEnv``, the one of this env's
        scene stream (each worker's seed gives it its own stream): the workers all get the same list."""
        mine = [state for state in saved if int(state["stream_seed"]) == self._scene_stream_seed]
        if len(mine) != 1:
            raise ValueError(f"{len(mine)} of the {len(saved)} saved worker states play this worker's scene "
                             "stream: the checkpoint comes from another seed or trainer.num_workers")
        self.restore_simulator_state(mine[0])

    # ------------------------------------------------------------- dynamics
    def _crowd_obstacles(self, s: TensorDictBase) -> ObstacleSet | None:
        """The walls of the state ``s`` (batch ``[b]``) as the crowd's polygon obstacles, or None."""
        if not self.num_walls or not self.cfg.scenario.walls.seen_by_crowd:
            return None
        return wall_obstacles(s["wall_center"], s["wall_half_size"])

    def _entity_preview(
        self, s: TensorDictBase, obstacles: ObstacleSet | None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The entities' ORCA step from the state ``s`` (batch ``[b]``, ``obstacles`` its walls):
        next positions and velocities.
        With ``orca.compile`` only a full batch is compiled: the rows of a partial reset come in every
        count, and each count would compile a graph of its own (the two give the same bits)."""
        o, dt = self.cfg.orca, self.time_step
        compile = o.compile and s.batch_size[0] == self.batch_size[0]
        position, velocity = s["ent_position"], s["ent_velocity"]
        static, present = s["ent_static"], s["ent_present"]
        if self.num_walls:
            present = present & ~self._wall_view  # view discs: the walls are obstacles, not agents
        if o.preferred_velocity == "unit":
            pref = unit_preferred_velocity(position, s["ent_goal"])
        else:
            pref = preferred_velocity(position, s["ent_goal"], s["ent_v_pref"], dt)
        pref = torch.where(static.unsqueeze(-1), torch.zeros_like(pref), pref)
        radius = s["ent_radius"] + ORCA_RADIUS_PAD + o.safety_space
        max_speed = torch.where(static, torch.zeros_like(s["ent_v_pref"]), s["ent_v_pref"])
        if self.cfg.robot_visible:
            # The robot is one more ORCA neighbour (its own ORCA answer is discarded: the policy moves it).
            robot_radius = (s["robot_radius"] + ORCA_RADIUS_PAD).unsqueeze(-1)
            position = torch.cat([position, s["robot_position"].unsqueeze(-2)], dim=-2)
            velocity = torch.cat([velocity, s["robot_velocity"].unsqueeze(-2)], dim=-2)
            pref = torch.cat([pref, s["robot_velocity"].unsqueeze(-2)], dim=-2)
            radius = torch.cat([radius, robot_radius], dim=-1)
            max_speed = torch.cat([max_speed, s["robot_v_pref"].unsqueeze(-1)], dim=-1)
            static = torch.cat([static, torch.zeros_like(static[..., :1])], dim=-1)
            present = torch.cat([present, torch.ones_like(present[..., :1])], dim=-1)
        new_velocity = orca_step(
            o, position, velocity, pref, radius, max_speed, static=static, present=present, time_step=dt,
            compile=compile, obstacles=obstacles,
        )[..., : self.num_entities, :]
        return s["ent_position"] + new_velocity * dt, new_velocity

    def _new_state(self, scene_ids: torch.Tensor) -> tuple[TensorDict, ObstacleSet | None]:
        """Simulator state at t = 0 for the given scenes (batch ``[b]``), and its crowd obstacles."""
        robot_cfg = self.cfg.robot
        if self.cfg.scenes is not None:
            scene = scenes_from_file(self.cfg.scenes, scene_ids.cpu(), entities=self.entities_cfg,
                                     robot=robot_cfg, scenario=self.cfg.scenario).to(self.device)
        else:
            scene = sample_scenes(
                scene_ids,
                seed=self._scene_stream_seed,
                entities=self.entities_cfg,
                robot=robot_cfg,
                scenario=self.cfg.scenario,
                device=self.device,
            )
        b = scene_ids.shape[0]
        zeros2 = torch.zeros(b, 2, device=self.device)
        state = TensorDict(
            {
                "robot_position": scene["robot_position"],
                "robot_velocity": zeros2,
                "robot_goal": scene["robot_goal"],
                "robot_radius": scene["robot_radius"],
                "robot_v_pref": scene["robot_v_pref"],
                "ent_position": scene["position"],
                "ent_velocity": torch.zeros_like(scene["position"]),
                "ent_goal": scene["goal"],
                "ent_radius": scene["radius"],
                "ent_v_pref": scene["v_pref"],
                "ent_type": scene["type"],
                "ent_present": scene["present"],
                "ent_static": scene["static"],
                "time": torch.zeros(b, device=self.device),
                "d_max": self._d_max(scene),
                "scene_id": scene["scene_id"],
                "outcome": torch.zeros(b, dtype=torch.int64, device=self.device),
                "collided_type": torch.full((b,), -1, dtype=torch.int64, device=self.device),
                "closest_type": torch.full((b,), -1, dtype=torch.int64, device=self.device),
                "d_by_type": torch.full((b, NUM_ENTITY_TYPES), float("inf"), device=self.device),
                "discomfort": torch.zeros(b, dtype=torch.bool, device=self.device),
            },
            batch_size=[b],
            device=self.device,
        )
        if self.num_walls:
            state["wall_center"], state["wall_half_size"] = scene["wall_center"], scene["wall_half_size"]
        obstacles = self._crowd_obstacles(state)
        state["ent_next_position"], state["ent_next_velocity"] = self._entity_preview(state, obstacles)
        return state, obstacles

    def _d_max(self, scene: TensorDict) -> torch.Tensor:
        """R_prox's scale d_max per scene ``[b]``, m: ``env.proximity_scale``, else the start-to-goal
        distance."""
        if self.cfg.proximity_scale is not None:
            return torch.full(scene.batch_size, float(self.cfg.proximity_scale), device=self.device)
        return torch.linalg.vector_norm(scene["robot_goal"] - scene["robot_position"], dim=-1)

    def _observation(self, s: TensorDict) -> TensorDict:
        """The observation TensorDict (observation spec layout) of the full state ``s``."""
        d_min = s["d_by_type"].amin(-1)
        robot = TensorDict(
            {
                "position": s["robot_position"],
                "velocity": s["robot_velocity"],
                "goal": s["robot_goal"],
                "radius": s["robot_radius"],
                "v_pref": s["robot_v_pref"],
                # Holonomic robot: the heading is reported as the direction to its goal (nothing reads
                # it; the features' θ is 0).
                "heading": torch.atan2(
                    s["robot_goal"][..., 1] - s["robot_position"][..., 1],
                    s["robot_goal"][..., 0] - s["robot_position"][..., 0],
                ),
            },
            batch_size=self.batch_size,
        )
        entities = TensorDict(
            {
                "position": s["ent_position"],
                "velocity": s["ent_velocity"],
                "radius": s["ent_radius"],
                "type": s["ent_type"],
                "present": s["ent_present"],
                "next_position": s["ent_next_position"],
                "next_velocity": s["ent_next_velocity"],
            },
            batch_size=self.batch_size,
        )
        info = TensorDict(
            {
                "outcome": s["outcome"],
                "collided_type": s["collided_type"],
                "closest_type": s["closest_type"],
                "d_by_type": s["d_by_type"],
                "d_min": d_min,
                "goal_distance": torch.linalg.vector_norm(s["robot_goal"] - s["robot_position"], dim=-1),
                "danger": d_min < self.cfg.danger_distance,
                "discomfort": s["discomfort"],
                "scene_id": s["scene_id"],
            },
            batch_size=self.batch_size,
        )
        if self.num_walls:
            entities["wall_view"] = self._wall_view.expand(self.batch_size[0], -1)
        out = TensorDict(
            {"robot": robot, "entities": entities, "info": info, "time": s["time"], "d_max": s["d_max"]},
            batch_size=self.batch_size,
            device=self.device,
        )
        if self.num_walls:
            out["walls"] = TensorDict(
                {"center": s["wall_center"], "half_size": s["wall_half_size"]}, batch_size=self.batch_size
            )
            if self._wall_grid is not None:
                out["walls", "grid"] = self._wall_grid.expand(self.batch_size[0], 2)
        return out

    def _wall_arguments(self, s: TensorDictBase) -> dict:
        """``score_robot_moves``' wall keywords for the state ``s`` (none without walls)."""
        if not self.num_walls:
            return {}
        out = {"wall_center": s["wall_center"], "wall_half_size": s["wall_half_size"],
               "wall_view": self._wall_view}
        if self._wall_grid is not None:
            out["wall_grid"] = self._wall_grid
        return out

    # ---------------------------------------------------------- EnvBase API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(B)
        if self._resume_pending and mask is None:
            rows = torch.arange(0, device=self.device)  # continue the restored episodes
        elif self._state is None or mask is None or bool(mask.all()):
            rows = torch.arange(B, device=self.device)
        else:
            rows = mask.nonzero().squeeze(-1)
        if rows.numel():
            scene_ids = self._next_scene_id + torch.arange(rows.numel(), device=self.device)
            self._next_scene_id += rows.numel()
            fresh, obstacles = self._new_state(scene_ids)
            if self._state is None or rows.numel() == B:
                self._state, self._obstacles = fresh, obstacles
            else:
                # Out of place: the previous step's returned "next" observation shares these tensors.
                state = self._state.clone()
                state[rows] = fresh
                self._state = state
                if obstacles is not None:
                    self._obstacles = self._obstacles.with_rows(rows, obstacles)
        self._resume_pending = False
        out = self._observation(self._state)
        false = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        out.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        s = self._state
        action = tensordict["action"]
        if self.action_mode == "discrete":
            velocity = self.actions[action]  # [B, 2]
        else:
            velocity = action.to(torch.float32)
        move = score_robot_moves(
            self.reward_fn,
            robot_position=s["robot_position"],
            robot_velocity=velocity.unsqueeze(-2),
            robot_goal=s["robot_goal"],
            robot_radius=s["robot_radius"],
            entity_position=s["ent_position"],
            entity_next_position=s["ent_next_position"],
            entity_radius=s["ent_radius"],
            entity_type=s["ent_type"],
            present=s["ent_present"],
            time=s["time"],
            d_max=s["d_max"],
            time_step=self.time_step,
            **self._wall_arguments(s),
        )
        out = move.outcome
        s["robot_position"] = move.robot_position.squeeze(-2)
        s["robot_velocity"] = velocity
        s["ent_position"], s["ent_velocity"] = s["ent_next_position"], s["ent_next_velocity"]
        s["time"] = s["time"] + self.time_step
        s["d_by_type"] = move.d_by_type.squeeze(-2)
        s["outcome"] = out.outcome.squeeze(-1)
        s["collided_type"] = out.collided_type.squeeze(-1)
        s["closest_type"] = out.closest_type.squeeze(-1)
        s["discomfort"] = out.discomfort.squeeze(-1)
        s["ent_next_position"], s["ent_next_velocity"] = self._entity_preview(s, self._obstacles)
        result = self._observation(s)
        outcome = s["outcome"].unsqueeze(-1)
        terminated = (outcome == Outcome.SUCCESS) | (outcome == Outcome.COLLISION)
        truncated = outcome == Outcome.TIMEOUT
        result.update(
            {
                "reward": out.reward.reshape(-1, 1).to(torch.float32),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            }
        )
        return result
