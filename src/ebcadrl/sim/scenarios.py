"""Batched scene sampling: square and circle crossing, obstacles, walls, split seeds (docs/design.md §3.2).

A scene is the robot's start and goal plus, for every entity slot (``slot_layout``), whether it is
present, its start, goal, radius and preferred speed. Scene ``k`` is a pure function of
``(seed, k)``: every random number comes from the counter RNG (``ebcadrl.sim.rng``) keyed on
``(seed, scene_id, slot, purpose, round, candidate)``, and all floating-point work is elementwise
(no reductions whose order depends on the batch), so a scene is bit-identical whatever batch it is
sampled in. Sampling always runs on the CPU and the result is moved to the requested device, which
makes the scenes identical on every device too (CPU and CUDA transcendentals may differ in the last
bit, and one bit can flip an accept/reject decision).

Placement is rejection sampling, vectorised over scenes: Python loops only over slots and attempt
rounds. The first round draws ``CANDIDATES_PER_ROUND`` candidates per scene, later rounds
``RETRY_CANDIDATES_PER_ROUND`` for the scenes still unplaced; each scene keeps its first valid
candidate. Order: obstacle discs, then wall rectangles, against the robot's start and goal; then, slot
by slot, each moving entity's (start, goal) pair, accepted when the start clears the robot's start, the
obstacle discs and the starts placed so far by r + r_other + spawn_margin and the wall rectangles by
r + spawn_margin, and the goal likewise clears the robot's goal, the discs, the walls and the goals.
(The walls' view discs take no part: the rectangles stand for them.) A slot that cannot be placed in
``scenario.max_attempts`` rounds raises ``ValueError``; an overlapping scene is never returned.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import torch
from tensordict import TensorDict
from torch import Tensor

from ebcadrl.sim import rng
from ebcadrl.sim.entities import (
    MOVING_TYPES,
    TYPE_NAMES,
    EntitiesConfig,
    EntityType,
    RobotConfig,
    validate_entities,
)

SCENARIO_KINDS = ("square_crossing", "circle_crossing")
# Candidates per scene in the first attempt round and in each later round (only the few scenes still
# unplaced take part in those, so they can afford more). Part of the scene definition.
CANDIDATES_PER_ROUND = 16
RETRY_CANDIDATES_PER_ROUND = 64
# Fixed offsets added to a base seed per split; far apart so that base seeds below 2**40 never collide.
SPLIT_OFFSETS = {"train": 0, "val": 1 << 40, "test": 2 << 40}


WALL_ORIENTATIONS = ("random", "horizontal", "vertical")
WALL_PLACEMENTS = ("uniform", "lattice")
WALL_COLLISIONS = ("swept", "grid")
SPAWN_APART = ("all", "same_type")


@dataclass
class WallConfig:
    """Walls: ``count`` axis-aligned rectangles of ``length`` × ``width`` metres per scene, placed
    uniformly inside the square clear of the robot's start and goal.

    ``orientation``: ``horizontal`` (the long side along x), ``vertical``, or ``random`` (each wall
    either, with probability 1/2). ``seen_by_crowd``: the crowd avoids the rectangles as RVO2 polygon
    obstacles (``false``: it walks through them, as in the authors' release). The robot collides with
    the rectangles themselves; the policy sees each wall as a chain of static obstacle discs (entity
    slots of type OBSTACLE that nothing collides with): radius ``view_radius`` (default ``width / 2``)
    at ``view_offsets`` metres along the long axis from the centre (default: evenly spaced, see
    :func:`wall_disc_offsets`).

    The authors' release (docs/design.md §11), each a key whose default is ours: ``placement:
    lattice`` puts the centres on the occupancy grid's cell centres (``grid_resolution`` m cells of a
    ``grid_size_m`` square map centred at 0: [−4.5, 4.4] for 9 m, 0.1 m), rejected only where the
    rectangle grown by ``robot.radius + spawn_margin`` on every side (a box, not a distance) holds the
    robot's start or goal (``uniform``: anywhere in the square, by Euclidean distance).
    ``robot_collision: grid`` replaces the exact swept robot–rectangle test by the release's grid test
    at the post-step position (:mod:`ebcadrl.sim.wall_grid`).
    """

    count: int = 0
    length: float = 3.0
    width: float = 1.0
    orientation: str = "random"
    seen_by_crowd: bool = True
    view_radius: float | None = None
    view_offsets: list[float] | None = None
    placement: str = "uniform"
    robot_collision: str = "swept"
    grid_size_m: float = 9.0
    grid_resolution: float = 0.1


@dataclass
class ScenarioConfig:
    """Where entities start and go. ``kind``: ``square_crossing`` or ``circle_crossing``; lengths in
    metres (the square, centred at the origin, also bounds obstacles and walls in circle crossing);
    ``spawn_margin``: extra clearance between spawned discs; ``max_attempts``: rounds of candidates
    per slot before the scene is declared too crowded. ``spawn_apart``: ``all`` (a moving entity's
    start clears the robot's start, every disc and wall placed before it, its goal likewise the goals)
    or ``same_type`` (the authors' release: its start clears only the robot's start and the starts of
    its own type; goals and walls are not checked)."""

    kind: str = "square_crossing"
    square_width: float = 11.0
    circle_radius: float = 4.0
    spawn_margin: float = 0.1
    walls: WallConfig = field(default_factory=WallConfig)
    max_attempts: int = 200
    spawn_apart: str = "all"


class _Purpose(IntEnum):
    """RNG key field telling apart the draws of one slot."""

    COUNT = 0
    RADIUS = 1
    V_PREF = 2
    ROBOT_SIDE = 3
    ROBOT_START = 4
    ROBOT_GOAL = 5
    OBSTACLE_X = 6
    OBSTACLE_Y = 7
    WALL_X = 8
    WALL_Y = 9
    WALL_ANGLE = 10
    START_T = 11
    GOAL_T = 12
    CIRCLE_ANGLE = 13
    NOISE_X = 14
    NOISE_Y = 15


# Sides of the square: 0 bottom (y = -h), 1 right (x = h), 2 top (y = h), 3 left (x = -h); the opposite
# of side s is (s + 2) % 4. _SIDE_SIGN[s] * h is the fixed coordinate of side s.
_SIDE_SIGN = torch.tensor([-1.0, 1.0, 1.0, -1.0])


def split_seed(base_seed: int, split: str) -> int:
    """The scene seed of ``split`` (``train``, ``val`` or ``test``): ``base_seed`` plus a fixed offset."""
    if split not in SPLIT_OFFSETS:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(SPLIT_OFFSETS)}")
    return int(base_seed) + SPLIT_OFFSETS[split]


def wall_disc_count(walls: WallConfig) -> int:
    """Discs per wall in the policy's view: ``len(view_offsets)`` if given, else
    ``ceil((length - width) / (width / 2)) + 1`` (5 for 3 m × 1 m)."""
    if walls.view_offsets is not None:
        return len(walls.view_offsets)
    ratio = (float(walls.length) - float(walls.width)) / (float(walls.width) / 2)
    # The tolerance keeps e.g. (2.2 - 0.2) / 0.1 = 20.000000000000004 from counting 22 discs.
    return math.ceil(ratio - 1e-9) + 1


def wall_disc_offsets(walls: WallConfig) -> list[float]:
    """Centres of a wall's view discs along its long axis, metres from the wall's centre:
    ``view_offsets`` if given, else evenly spaced from ``-(length - width) / 2`` to
    ``+(length - width) / 2`` (a single 0 when length = width)."""
    if walls.view_offsets is not None:
        return [float(x) for x in walls.view_offsets]
    n = wall_disc_count(walls)
    half = (float(walls.length) - float(walls.width)) / 2
    if n == 1:
        return [0.0]
    return [-half + 2 * half * i / (n - 1) for i in range(n)]


def wall_disc_radius(walls: WallConfig) -> float:
    """Radius of a wall's view discs, m: ``view_radius``, default ``width / 2``."""
    return float(walls.width) / 2 if walls.view_radius is None else float(walls.view_radius)


def wall_view_slots(entities: EntitiesConfig, scenario: ScenarioConfig) -> Tensor:
    """``[N]`` bool: the entity slots that are walls' view discs (the last ``count × discs`` slots)."""
    types, _ = slot_layout(entities, scenario)
    view = torch.zeros(types.numel(), dtype=torch.bool)
    n = int(scenario.walls.count) * wall_disc_count(scenario.walls) if int(scenario.walls.count) else 0
    if n:
        view[-n:] = True
    return view


def slot_layout(entities: EntitiesConfig, scenario: ScenarioConfig) -> tuple[Tensor, Tensor]:
    """Entity slots: ``(type [N] int64, static [N] bool)`` on the CPU.

    Slots are the maximum count of adults, then bicycles, children and obstacles, then
    ``walls.count × wall_disc_count`` wall view discs (type OBSTACLE). Obstacle and wall slots are static.
    """
    types: list[int] = []
    for t, tc in entities.by_type().items():
        types += [int(t)] * int(tc.count[1])
    if int(scenario.walls.count) > 0:
        types += [int(EntityType.OBSTACLE)] * (int(scenario.walls.count) * wall_disc_count(scenario.walls))
    type_t = torch.tensor(types, dtype=torch.int64)
    return type_t, type_t == int(EntityType.OBSTACLE)


def _point(value, key: str) -> tuple[float, float]:
    v = [float(x) for x in value]
    if len(v) != 2 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{key} must be two finite numbers [x, y], got {list(value)}")
    return v[0], v[1]


def validate_scenario(scenario: ScenarioConfig, entities: EntitiesConfig, robot: RobotConfig) -> None:
    """Raise ``ValueError`` naming the key (``scenario.*``, ``robot.*``, ``entities.*``) for impossible
    settings; also runs :func:`validate_entities`."""
    if scenario.kind not in SCENARIO_KINDS:
        raise ValueError(f"scenario.kind must be one of {list(SCENARIO_KINDS)}, got {scenario.kind!r}")
    width = float(scenario.square_width)
    for key, value in (("square_width", width), ("circle_radius", float(scenario.circle_radius))):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"scenario.{key} must be positive, got {value}")
    margin = float(scenario.spawn_margin)
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"scenario.spawn_margin must be non-negative, got {margin}")
    if int(scenario.max_attempts) < 1:
        raise ValueError(f"scenario.max_attempts must be at least 1, got {scenario.max_attempts}")
    if scenario.spawn_apart not in SPAWN_APART:
        raise ValueError(f"scenario.spawn_apart must be one of {list(SPAWN_APART)}, "
                         f"got {scenario.spawn_apart!r}")
    _validate_walls(scenario.walls, width)

    r_robot = float(robot.radius)
    if not (math.isfinite(r_robot) and r_robot > 0):
        raise ValueError(f"robot.radius must be positive, got {robot.radius}")
    if not (math.isfinite(float(robot.v_pref)) and float(robot.v_pref) > 0):
        raise ValueError(f"robot.v_pref must be positive, got {robot.v_pref}")
    if not robot.random_start_goal:
        start, goal = _point(robot.start, "robot.start"), _point(robot.goal, "robot.goal")
        for key, p in (("robot.start", start), ("robot.goal", goal)):
            if max(abs(p[0]), abs(p[1])) > width / 2:
                raise ValueError(
                    f"{key} {list(p)} lies outside the scenario.square_width={width} square centred at 0"
                )
        if start == goal:
            raise ValueError(f"robot.goal must differ from robot.start, both are {list(start)}")

    validate_entities(entities)
    obstacle = entities.obstacle
    if obstacle.count[1] > 0 and 2 * float(obstacle.radius[1]) > width:
        raise ValueError(
            f"entities.obstacle.radius {list(obstacle.radius)}: a disc this large does not fit in "
            f"scenario.square_width={width}"
        )
    _check_room(scenario, entities, r_robot)


def _validate_walls(walls: WallConfig, width: float) -> None:
    """Raise ``ValueError`` naming the ``scenario.walls.*`` key of an impossible wall setting."""
    if int(walls.count) != walls.count or walls.count < 0:
        raise ValueError(f"scenario.walls.count must be a non-negative integer, got {walls.count}")
    for key in ("length", "width"):
        value = float(getattr(walls, key))
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"scenario.walls.{key} must be positive, got {value}")
    if float(walls.width) > float(walls.length):
        raise ValueError(
            f"scenario.walls.width ({walls.width}) must not exceed scenario.walls.length ({walls.length})"
        )
    if walls.count > 0 and float(walls.length) > width:
        raise ValueError(
            f"scenario.walls.length ({walls.length}) must fit in scenario.square_width ({width})"
        )
    if walls.orientation not in WALL_ORIENTATIONS:
        raise ValueError(
            f"scenario.walls.orientation must be one of {list(WALL_ORIENTATIONS)}, got {walls.orientation!r}"
        )
    if walls.view_radius is not None and not (math.isfinite(float(walls.view_radius))
                                              and float(walls.view_radius) > 0):
        raise ValueError(f"scenario.walls.view_radius must be positive, got {walls.view_radius}")
    if walls.view_offsets is not None and not all(math.isfinite(float(x)) for x in walls.view_offsets):
        raise ValueError(f"scenario.walls.view_offsets must be finite, got {list(walls.view_offsets)}")
    for key, allowed in (("placement", WALL_PLACEMENTS), ("robot_collision", WALL_COLLISIONS)):
        if getattr(walls, key) not in allowed:
            raise ValueError(f"scenario.walls.{key} must be one of {list(allowed)}, "
                             f"got {getattr(walls, key)!r}")
    for key in ("grid_size_m", "grid_resolution"):
        value = float(getattr(walls, key))
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"scenario.walls.{key} must be positive, got {value}")
    if float(walls.grid_resolution) > float(walls.grid_size_m):
        raise ValueError(f"scenario.walls.grid_resolution ({walls.grid_resolution}) must not exceed "
                         f"scenario.walls.grid_size_m ({walls.grid_size_m})")


def _check_room(scenario: ScenarioConfig, entities: EntitiesConfig, r_robot: float) -> None:
    """Necessary conditions for the largest counts to fit, with every disc at its smallest radius."""
    width, margin = float(scenario.square_width), float(scenario.spawn_margin)
    by_type = entities.by_type()
    counts = ", ".join(f"entities.{TYPE_NAMES[t]}.count={list(tc.count)}" for t, tc in by_type.items())
    if scenario.kind == "square_crossing":
        # Starts lie on the perimeter; neighbours along it are at least r_i + r_j + margin apart, so
        # going once round the loop needs sum(2 r_i + margin) <= 4 width.
        need = sum(
            int(by_type[t].count[1]) * (2 * float(by_type[t].radius[0]) + margin) for t in MOVING_TYPES
        )
        if need > 4 * width:
            raise ValueError(
                f"entities are too crowded for the square: the starts of the largest counts ({counts}) need "
                f"{need:.2f} m of the {4 * width:.2f} m perimeter of scenario.square_width={width} even at "
                "the smallest radii"
            )
    area = math.pi * r_robot**2 + sum(
        int(tc.count[1]) * math.pi * float(tc.radius[0]) ** 2 for tc in by_type.values()
    )
    area += int(scenario.walls.count) * float(scenario.walls.length) * float(scenario.walls.width)
    if area > width**2:
        raise ValueError(
            f"entities are too crowded: the largest counts ({counts}) plus the robot and walls cover "
            f"{area:.2f} m² even at the smallest radii, more than the {width**2:.2f} m² of "
            f"scenario.square_width={width}"
        )


def sample_scenes(
    scene_ids: Tensor,
    *,
    seed: int,
    entities: EntitiesConfig,
    robot: RobotConfig,
    scenario: ScenarioConfig,
    device: torch.device | str | None = None,
) -> TensorDict:
    """Sample the scenes ``scene_ids`` ([B] int64) of the split with scene seed ``seed``.

    Returns a TensorDict with batch size [B] on ``device`` (default: ``scene_ids``' device); positions
    in metres, speeds in m/s, float32 unless noted:
    ``robot_position [B,2]`` (its start), ``robot_goal [B,2]``, ``robot_radius [B]``, ``robot_v_pref [B]``,
    ``position [B,N,2]`` (starts), ``goal [B,N,2]``, ``radius [B,N]``, ``v_pref [B,N]``,
    ``type [B,N]`` int64, ``present [B,N]`` bool, ``static [B,N]`` bool, ``scene_id [B]`` int64, and
    with ``scenario.walls.count`` W > 0 the walls' rectangles ``wall_center [B,W,2]`` and
    ``wall_half_size [B,W,2]`` (half extents along x and y). Static discs (obstacles and the walls' view
    discs) have ``goal == position`` and ``v_pref == 0``. Absent slots have ``present`` False,
    position = goal = (0, 0), the type's minimum radius and ``v_pref`` 0.
    """
    validate_scenario(scenario, entities, robot)
    if scene_ids.dim() != 1 or scene_ids.dtype.is_floating_point or scene_ids.dtype == torch.bool:
        raise ValueError(
            f"scene_ids must be a 1-d integer tensor, got {scene_ids.dtype} {list(scene_ids.shape)}"
        )
    out_device = scene_ids.device if device is None else torch.device(device)
    sid = scene_ids.detach().to("cpu", torch.int64)
    scenes = _SceneSampler(int(seed), sid, entities, robot, scenario).sample()
    return scenes.to(out_device)


Rows = Tensor | None  # indices into the batch, or None for the whole batch
Candidates = dict[str, Tensor]


def _take(x: Tensor, rows: Rows) -> Tensor:
    return x if rows is None else x[rows]


class _SceneSampler:
    """One call of :func:`sample_scenes`, on the CPU. Coordinates are kept as separate x and y planes
    (contiguous, so the pairwise distance checks run at full speed) and stacked at the end."""

    def __init__(
        self, seed: int, sid: Tensor, entities: EntitiesConfig, robot: RobotConfig, scenario: ScenarioConfig
    ) -> None:
        self.seed, self.sid, self.B = seed, sid, sid.numel()
        self.robot, self.scenario = robot, scenario
        self.cand = torch.arange(CANDIDATES_PER_ROUND)
        self.cand_retry = torch.arange(RETRY_CANDIDATES_PER_ROUND)
        self.h = float(scenario.square_width) / 2
        self.margin = float(scenario.spawn_margin)
        self.r_robot = float(robot.radius)
        self.types, self.static = slot_layout(entities, scenario)
        self.N = self.types.numel()
        self.configs = entities.by_type()
        # Slot ranges: type t occupies [first[t], first[t] + max count); walls follow the obstacles.
        self.first, start = {}, 0
        for t, tc in self.configs.items():
            self.first[t] = start
            start += int(tc.count[1])
        self.M = self.first[EntityType.OBSTACLE]  # moving slots are [0, M), static ones [M, N)
        self.wall_first = start
        self.n_disc = wall_disc_count(scenario.walls) if int(scenario.walls.count) > 0 else 0
        self.wall_offsets = torch.tensor(wall_disc_offsets(scenario.walls), dtype=torch.float32)
        self._pre: dict[_Purpose, tuple[dict[int, int], Tensor]] = {}

    # ----------------------------------------------------------------------------------------- random
    def _key(self, purpose: _Purpose, slots: int | Tensor, rows: Rows, attempt: int) -> Tensor:
        """Bits keyed (seed, scene, slot, purpose, attempt, candidate): [R, K], or [R, S, K] for S slots."""
        sid = _take(self.sid, rows)
        cand = self.cand if attempt == 0 else self.cand_retry
        if isinstance(slots, Tensor):
            return rng.random_bits(
                self.seed, sid[:, None, None], slots[None, :, None], purpose, attempt, cand
            )
        return rng.random_bits(self.seed, sid[:, None], slots, purpose, attempt, cand)

    def _pregenerate(self, purpose: _Purpose, slots: list[int]) -> None:
        """Draw round 0 of ``purpose`` for all scenes and ``slots`` at once (fewer, larger torch calls)."""
        if slots:
            bits = self._key(purpose, torch.tensor(slots), None, 0)
            self._pre[purpose] = ({s: i for i, s in enumerate(slots)}, bits)

    def _bits(self, purpose: _Purpose, slot: int, rows: Rows, attempt: int) -> Tensor:
        """[R, K] random bits of the candidates of ``slot`` in round ``attempt`` for ``rows`` (K: the
        round's candidate count)."""
        if attempt == 0 and purpose in self._pre:
            cols, bits = self._pre[purpose]
            return _take(bits[:, cols[slot]], rows)
        return self._key(purpose, slot, rows, attempt)

    def _uniform(self, purpose: _Purpose, slot: int, rows: Rows, attempt: int) -> Tensor:
        return rng.bits_to_uniform(self._bits(purpose, slot, rows, attempt))

    def _symmetric(self, purpose: _Purpose, slot: int, rows: Rows, attempt: int) -> Tensor:
        """[R, K] uniforms in [-1, 1) (2u - 1 is exact in float32)."""
        return 2 * self._uniform(purpose, slot, rows, attempt) - 1

    def _per_slot(self, purpose: _Purpose) -> Tensor:
        """[B, N] uniforms, one per scene and slot (no rejection)."""
        return rng.uniform(self.seed, self.sid[:, None], torch.arange(self.N)[None, :], purpose, 0, 0)

    @staticmethod
    def _unit(u: Tensor) -> tuple[Tensor, Tensor]:
        # Trig in float64 then rounded: vectorised and scalar float64 sin/cos differ by at most an ulp,
        # which essentially never changes the float32 result, so the batch position cannot matter.
        theta = u.to(torch.float64) * (2 * math.pi)
        return theta.cos().to(torch.float32), theta.sin().to(torch.float32)

    def _on_side(self, side: Tensor, t: Tensor) -> tuple[Tensor, Tensor]:
        """The point at parameter ``t`` (metres from the side's midpoint) on ``side``; same shapes."""
        fixed = _SIDE_SIGN[side] * self.h
        horizontal = (side & 1) == 0
        return torch.where(horizontal, t, fixed), torch.where(horizontal, fixed, t)

    # --------------------------------------------------------------------------------------- sampling
    def sample(self) -> TensorDict:
        B, N = self.B, self.N
        self.present, self.radius, self.v_pref = self._attributes()
        robot_start, robot_goal = self._robot()
        self.px, self.py = torch.zeros(B, N), torch.zeros(B, N)
        self.gx, self.gy = torch.zeros(B, N), torch.zeros(B, N)
        # Occupancy planes for rejection, one set for starts and one for goals. Columns: 0 the robot,
        # 1..N-M the static slots M..N-1, then the moving slots 0..M-1 in placement order, so that a
        # moving slot checks a prefix of the columns.
        self.occ: dict[str, tuple[Tensor, Tensor, Tensor, Tensor]] = {}
        for name, robot_point in (("start", robot_start), ("goal", robot_goal)):
            ox, oy, rad = torch.zeros(B, 1 + N), torch.zeros(B, 1 + N), torch.zeros(B, 1 + N)
            on = torch.zeros(B, 1 + N, dtype=torch.bool)
            ox[:, 0], oy[:, 0], rad[:, 0], on[:, 0] = robot_point[:, 0], robot_point[:, 1], self.r_robot, True
            self.occ[name] = (ox, oy, rad, on)

        self.wall_center = self.wall_half = None
        self._place_obstacles()
        self._place_walls()
        self._place_moving()

        present = self.present[..., None]
        position = torch.where(present, torch.stack((self.px, self.py), -1), 0.0)
        goal = torch.where(present, torch.stack((self.gx, self.gy), -1), 0.0)
        scene = TensorDict(
            {
                "robot_position": robot_start,
                "robot_goal": robot_goal,
                "robot_radius": torch.full((B,), self.r_robot),
                "robot_v_pref": torch.full((B,), float(self.robot.v_pref)),
                "position": position,
                "goal": goal,
                "radius": self.radius,
                "v_pref": self.v_pref,
                "type": self.types.expand(B, N).clone(),
                "present": self.present,
                "static": self.static.expand(B, N).clone(),
                "scene_id": self.sid.clone(),
            },
            batch_size=[B],
        )
        if self.wall_center is not None:
            scene["wall_center"], scene["wall_half_size"] = self.wall_center, self.wall_half
        return scene

    def _attributes(self) -> tuple[Tensor, Tensor, Tensor]:
        """Counts → ``present [B,N]``; ``radius [B,N]`` and ``v_pref [B,N]`` uniform per type."""
        group, index, r_lo, r_hi, v_lo, v_hi = [], [], [], [], [], []
        for t, tc in self.configs.items():
            for i in range(int(tc.count[1])):
                group.append(int(t))
                index.append(i)
                r_lo.append(float(tc.radius[0]))
                r_hi.append(float(tc.radius[1]))
                v_lo.append(float(tc.v_pref[0]))
                v_hi.append(float(tc.v_pref[1]))
        half_width = wall_disc_radius(self.scenario.walls)
        for i in range(self.N - self.wall_first):
            group.append(len(self.configs))  # the wall group: always present
            index.append(i)
            r_lo.append(half_width)
            r_hi.append(half_width)
            v_lo.append(0.0)
            v_hi.append(0.0)
        counts = [
            rng.randint(
                self.seed, self.sid, int(t), _Purpose.COUNT, 0, 0, low=int(tc.count[0]), high=int(tc.count[1])
            )
            for t, tc in self.configs.items()
        ]
        counts.append(torch.full((self.B,), self.N, dtype=torch.int64))
        counts_t = torch.stack(counts, 1)  # [B, 5]
        present = torch.tensor(index)[None, :] < counts_t[:, torch.tensor(group, dtype=torch.int64)]
        r_lo_t, r_hi_t = torch.tensor(r_lo), torch.tensor(r_hi)
        v_lo_t, v_hi_t = torch.tensor(v_lo), torch.tensor(v_hi)
        radius = r_lo_t + (r_hi_t - r_lo_t) * self._per_slot(_Purpose.RADIUS)
        v_pref = v_lo_t + (v_hi_t - v_lo_t) * self._per_slot(_Purpose.V_PREF)
        return present, torch.where(present, radius, r_lo_t), torch.where(present, v_pref, 0.0)

    def _robot(self) -> tuple[Tensor, Tensor]:
        """Robot start and goal, [B, 2] each."""
        if not self.robot.random_start_goal:
            start = torch.tensor([float(x) for x in self.robot.start]).expand(self.B, 2).clone()
            goal = torch.tensor([float(x) for x in self.robot.goal]).expand(self.B, 2).clone()
            return start, goal

        def draw(purpose: _Purpose) -> Tensor:
            return rng.random_bits(self.seed, self.sid, 0, purpose, 0, 0)

        if self.scenario.kind == "circle_crossing":
            start = torch.stack(self._unit(rng.bits_to_uniform(draw(_Purpose.ROBOT_START))), -1)
            start = start * float(self.scenario.circle_radius)
            return start, -start
        side = draw(_Purpose.ROBOT_SIDE) >> 30
        t_start = (2 * rng.bits_to_uniform(draw(_Purpose.ROBOT_START)) - 1) * self.h
        t_goal = (2 * rng.bits_to_uniform(draw(_Purpose.ROBOT_GOAL)) - 1) * self.h
        start = torch.stack(self._on_side(side, t_start), -1)
        goal = torch.stack(self._on_side((side + 2) % 4, t_goal), -1)
        return start, goal

    # ------------------------------------------------------------------------------------- placement
    def _clear(
        self, name: str, rows: Rows, x: Tensor, y: Tensor, r: Tensor, ncols: int, first: int = 0
    ) -> Tensor:
        """[R, P] whether each candidate disc at (``x``, ``y``) [R, P] of radius ``r`` [R] keeps at least
        r + r_other + margin from every occupied column in [``first``, ``ncols``) of the buffer ``name``
        (all True for an empty range)."""
        if first >= ncols:
            return torch.ones_like(x, dtype=torch.bool)
        ox, oy, rad, on = (_take(a[:, first:ncols], rows) for a in self.occ[name])
        reach = r[:, None] + rad + self.margin
        thr = torch.where(on, reach * reach, -1.0)
        dx = x[:, :, None] - ox[:, None, :]
        dy = y[:, :, None] - oy[:, None, :]
        d = dx * dx
        d += dy * dy
        d -= thr[:, None, :]  # d2 - thr >= 0 exactly when d2 >= thr (IEEE subtraction keeps the sign)
        return d.amin(-1) >= 0

    def _occupy(self, cols: int | slice, x: Tensor, y: Tensor, r: Tensor, on: Tensor, name: str) -> None:
        ox, oy, rad, occupied = self.occ[name]
        ox[:, cols], oy[:, cols], rad[:, cols], occupied[:, cols] = x, y, r, on

    def _col(self, slot: int) -> int:
        return 1 + slot - self.M if slot >= self.M else 1 + (self.N - self.M) + slot

    def _place(
        self,
        need: Tensor,
        propose: Callable[[Rows, int], Candidates],
        check: Callable[[Rows, Candidates], Tensor],
        failure: Callable[[int], str],
    ) -> Candidates:
        """Rejection sampling of one placement unit. ``need`` [B] bool: the scenes that place it;
        ``propose(rows, attempt)`` gives candidates ``{name: [R, K, ...]}`` and ``check`` their validity
        [R, K]. Returns the first valid candidate per scene, ``{name: [B, ...]}`` (arbitrary where
        ``need`` is False); raises ``ValueError(failure(scene_id))`` after ``max_attempts`` rounds."""
        K = CANDIDATES_PER_ROUND
        cand = propose(None, 0)
        valid = check(None, cand) | ~need[:, None]
        first = torch.where(valid, self.cand, K).amin(1)
        everyone = torch.arange(self.B)
        chosen = {k: v[everyone, first.clamp(max=K - 1)] for k, v in cand.items()}
        pending = (first == K).nonzero().squeeze(1)
        K = RETRY_CANDIDATES_PER_ROUND
        for attempt in range(1, int(self.scenario.max_attempts)):
            if pending.numel() == 0:
                break
            cand = propose(pending, attempt)
            first = torch.where(check(pending, cand), self.cand_retry, K).amin(1)
            found = first < K
            pick = torch.arange(pending.numel())[found], first[found]
            for k, v in cand.items():
                chosen[k][pending[found]] = v[pick]
            pending = pending[~found]
        if pending.numel():
            raise ValueError(failure(int(self.sid[pending[0]])))
        return chosen

    def _failure(self, what: str, setting: str, hint: str = "") -> Callable[[int], str]:
        attempts = int(self.scenario.max_attempts)

        def message(scene: int) -> str:
            return (
                f"could not place {what} in scene {scene} after scenario.max_attempts={attempts} rounds of "
                f"candidates ({CANDIDATES_PER_ROUND}, then {RETRY_CANDIDATES_PER_ROUND} each): {setting} is "
                f"too crowded{hint}"
            )

        return message

    def _area(self) -> str:
        s = self.scenario
        where = f"scenario.square_width={float(s.square_width)}"
        if s.kind == "circle_crossing":
            where = f"scenario.circle_radius={float(s.circle_radius)} (circle_crossing), {where}"
        return f"{where} with scenario.spawn_margin={self.margin}"

    def _static_clear(self, rows: Rows, x: Tensor, y: Tensor, r: Tensor) -> Tensor:
        """Static discs keep clear of the robot's start and goal (column 0 of both buffers)."""
        return self._clear("start", rows, x, y, r, 1) & self._clear("goal", rows, x, y, r, 1)

    def _set_static(self, cols: int | slice, slots: int | slice, x: Tensor, y: Tensor, r: Tensor, on: Tensor):
        self.px[:, slots], self.py[:, slots] = x, y
        self.gx[:, slots], self.gy[:, slots] = x, y
        self._occupy(cols, x, y, r, on, "start")
        self._occupy(cols, x, y, r, on, "goal")

    def _place_obstacles(self) -> None:
        tc = self.configs[EntityType.OBSTACLE]
        slots = list(range(self.M, self.wall_first))
        self._pregenerate(_Purpose.OBSTACLE_X, slots)
        self._pregenerate(_Purpose.OBSTACLE_Y, slots)
        for i, slot in enumerate(slots):
            need = self.present[:, slot]
            if not bool(need.any()):
                continue
            r = self.radius[:, slot]

            def propose(rows: Rows, attempt: int, slot: int = slot, r: Tensor = r) -> Candidates:
                room = (self.h - _take(r, rows))[:, None]
                return {
                    "x": self._symmetric(_Purpose.OBSTACLE_X, slot, rows, attempt) * room,
                    "y": self._symmetric(_Purpose.OBSTACLE_Y, slot, rows, attempt) * room,
                }

            def check(rows: Rows, cand: Candidates, r: Tensor = r) -> Tensor:
                return self._static_clear(rows, cand["x"], cand["y"], _take(r, rows))

            failure = self._failure(
                f"obstacle {i}",
                f"entities.obstacle.radius={list(tc.radius)} clear of the robot's start and goal "
                f"(robot.radius={self.r_robot}) in {self._area()}",
            )
            chosen = self._place(need, propose, check, failure)
            self._set_static(self._col(slot), slot, chosen["x"], chosen["y"], r, need)

    def _place_walls(self) -> None:
        """Axis-aligned rectangles inside the square, each clear of the robot's start and goal by
        robot.radius + spawn_margin (walls may overlap each other and the obstacles); then their view
        discs, which take no part in placement (the rectangles do)."""
        walls = self.scenario.walls
        W = int(walls.count)
        if W == 0:
            return
        n = self.n_disc
        keys = [self.wall_first + w * max(n, 1) for w in range(W)]  # RNG keys, distinct with no view discs
        for purpose in (_Purpose.WALL_X, _Purpose.WALL_Y, _Purpose.WALL_ANGLE):
            self._pregenerate(purpose, keys)
        long_half, short_half = float(walls.length) / 2, float(walls.width) / 2
        robot_reach = torch.full((self.B,), self.r_robot + self.margin)
        everyone = torch.ones(self.B, dtype=torch.bool)
        lattice = walls.placement == "lattice"
        self.wall_center, self.wall_half = torch.zeros(self.B, W, 2), torch.zeros(self.B, W, 2)
        for w, key in enumerate(keys):

            def propose(rows: Rows, attempt: int, key: int = key) -> Candidates:
                u = self._uniform(_Purpose.WALL_ANGLE, key, rows, attempt)
                fixed = {"horizontal": True, "vertical": False}.get(walls.orientation)
                horizontal = u < 0.5 if fixed is None else torch.full_like(u, fixed, dtype=torch.bool)
                hx = torch.where(horizontal, long_half, short_half)
                hy = torch.where(horizontal, short_half, long_half)
                if lattice:
                    x = self._lattice(_Purpose.WALL_X, key, rows, attempt)
                    y = self._lattice(_Purpose.WALL_Y, key, rows, attempt)
                else:
                    x = self._symmetric(_Purpose.WALL_X, key, rows, attempt) * (self.h - hx)
                    y = self._symmetric(_Purpose.WALL_Y, key, rows, attempt) * (self.h - hy)
                return {"x": x, "y": y, "hx": hx, "hy": hy}

            def check(rows: Rows, cand: Candidates) -> Tensor:
                reach = _take(robot_reach, rows)[:, None]
                clear = self._rect_box_clear if lattice else self._rect_clear
                return clear("start", rows, cand, reach) & clear("goal", rows, cand, reach)

            failure = self._failure(
                f"wall {w}",
                f"scenario.walls (count={walls.count}, length={walls.length}, width={walls.width}) clear of "
                f"the robot's start and goal (robot.radius={self.r_robot}) in {self._area()}",
            )
            c = self._place(everyone, propose, check, failure)
            self.wall_center[:, w] = torch.stack((c["x"], c["y"]), -1)
            self.wall_half[:, w] = torch.stack((c["hx"], c["hy"]), -1)
            along_x = (c["hx"] >= c["hy"])[:, None]
            offsets = self.wall_offsets[None, :]
            x = c["x"][:, None] + torch.where(along_x, offsets, 0.0)
            y = c["y"][:, None] + torch.where(along_x, 0.0, offsets)
            cols = slice(self._col(key), self._col(key) + n)
            r = wall_disc_radius(walls)
            self._set_static(cols, slice(key, key + n), x, y, r, torch.zeros(self.B, n, dtype=torch.bool))

    def _rect_clear(self, name: str, rows: Rows, cand: Candidates, reach: Tensor) -> Tensor:
        """[R, K] whether the robot's point (column 0 of buffer ``name``) is at least ``reach`` [R, 1] m
        from each candidate rectangle (centre ``x``, ``y``, half sizes ``hx``, ``hy``: [R, K])."""
        ox, oy = (_take(a[:, :1], rows) for a in self.occ[name][:2])
        dx = ((ox - cand["x"]).abs() - cand["hx"]).clamp_min(0)
        dy = ((oy - cand["y"]).abs() - cand["hy"]).clamp_min(0)
        return dx * dx + dy * dy >= reach * reach

    def _rect_box_clear(self, name: str, rows: Rows, cand: Candidates, reach: Tensor) -> Tensor:
        """[R, K] whether the robot's point (column 0 of buffer ``name``) lies outside each candidate
        rectangle grown by ``reach`` [R, 1] m on every side (the release's box test; on its border
        counts as outside)."""
        ox, oy = (_take(a[:, :1], rows) for a in self.occ[name][:2])
        return ((ox - cand["x"]).abs() >= cand["hx"] + reach) | ((oy - cand["y"]).abs() >= cand["hy"] + reach)

    def _lattice(self, purpose: _Purpose, key: int, rows: Rows, attempt: int) -> Tensor:
        """[R, K] uniform cell centres of the walls' grid along one axis, m: ``i · grid_resolution``
        for an integer i in [−G/2, G/2) with G = round(grid_size_m / grid_resolution)."""
        walls = self.scenario.walls
        cells = round(float(walls.grid_size_m) / float(walls.grid_resolution))
        u = self._uniform(purpose, key, rows, attempt).to(torch.float64)
        index = (u * cells).floor().clamp(max=cells - 1) - cells // 2
        return (index * float(walls.grid_resolution)).to(torch.float32)

    def _walls_clear(self, rows: Rows, x: Tensor, y: Tensor, r: Tensor) -> Tensor:
        """[R, K] whether each candidate disc at (``x``, ``y``) [R, K] of radius ``r`` [R] keeps at least
        r + spawn_margin from every wall rectangle (all True without walls)."""
        if self.wall_center is None:
            return torch.ones_like(x, dtype=torch.bool)
        c, half = _take(self.wall_center, rows), _take(self.wall_half, rows)  # [R, W, 2]
        dx = ((x[:, :, None] - c[:, None, :, 0]).abs() - half[:, None, :, 0]).clamp_min(0)
        dy = ((y[:, :, None] - c[:, None, :, 1]).abs() - half[:, None, :, 1]).clamp_min(0)
        reach = (r + self.margin)[:, None, None]
        return (dx * dx + dy * dy >= reach * reach).all(-1)

    def _moving_failure(self, slot: int, part: str) -> Callable[[int], str]:
        t = EntityType(int(self.types[slot]))
        tc, name = self.configs[t], TYPE_NAMES[t]
        return self._failure(
            f"the {part} of {name} {slot - self.first[t]}",
            f"entities.{name}.count={list(tc.count)} with radius {list(tc.radius)} in {self._area()}"
            + self._walls_text(),
            "; lower the counts or radii" + (" or the walls" if self.wall_center is not None else "")
            + ", or enlarge the scene",
        )

    def _walls_text(self) -> str:
        w = self.scenario.walls
        if int(w.count) == 0:
            return ""
        return f" among scenario.walls (count={w.count}, length={w.length}, width={w.width})"

    def _place_moving(self) -> None:
        """Moving entities, slot by slot: a candidate is a (start, goal) pair, accepted when the start
        clears the starts and the goal clears the goals. Accepting them together matters for square
        crossing too: the goal's side is fixed by the start's, and that side can be full."""
        moving = list(range(self.M))
        square = self.scenario.kind == "square_crossing"
        purposes = (
            (_Purpose.START_T, _Purpose.GOAL_T)
            if square
            else (_Purpose.CIRCLE_ANGLE, _Purpose.NOISE_X, _Purpose.NOISE_Y)
        )
        for purpose in purposes:
            self._pregenerate(purpose, moving)
        same_type = self.scenario.spawn_apart == "same_type"
        for slot in moving:
            need = self.present[:, slot]
            if not bool(need.any()):
                continue
            r, v, ncols = self.radius[:, slot], self.v_pref[:, slot], self._col(slot)
            propose = functools.partial(self._square_pair if square else self._circle_pair, slot, v)

            def check(rows: Rows, cand: Candidates, r: Tensor = r, ncols: int = ncols,
                      slot: int = slot) -> Tensor:
                r = _take(r, rows)
                if same_type:
                    own = self._col(self.first[EntityType(int(self.types[slot]))])
                    return (self._clear("start", rows, cand["x"], cand["y"], r, 1)
                            & self._clear("start", rows, cand["x"], cand["y"], r, ncols, first=own))
                clear = self._clear("start", rows, cand["x"], cand["y"], r, ncols) & self._clear(
                    "goal", rows, cand["gx"], cand["gy"], r, ncols
                )
                if self.wall_center is None:
                    return clear
                return (clear & self._walls_clear(rows, cand["x"], cand["y"], r)
                        & self._walls_clear(rows, cand["gx"], cand["gy"], r))

            chosen = self._place(need, propose, check, self._moving_failure(slot, "start and goal"))
            self.px[:, slot], self.py[:, slot] = chosen["x"], chosen["y"]
            self.gx[:, slot], self.gy[:, slot] = chosen["gx"], chosen["gy"]
            self._occupy(ncols, chosen["x"], chosen["y"], r, need, "start")
            self._occupy(ncols, chosen["gx"], chosen["gy"], r, need, "goal")

    def _square_pair(self, slot: int, v_pref: Tensor, rows: Rows, attempt: int) -> Candidates:
        """Square crossing: start uniform on a uniform side, goal uniform on the opposite side."""
        bits = self._bits(_Purpose.START_T, slot, rows, attempt)
        side = bits & 3  # the low bits, which the uniform (top 24 bits) leaves unused
        x, y = self._on_side(side, (2 * rng.bits_to_uniform(bits) - 1) * self.h)
        gx, gy = self._on_side((side + 2) % 4, self._symmetric(_Purpose.GOAL_T, slot, rows, attempt) * self.h)
        return {"x": x, "y": y, "gx": gx, "gy": gy}

    def _circle_pair(self, slot: int, v_pref: Tensor, rows: Rows, attempt: int) -> Candidates:
        """Circle crossing: uniform angle, U(-v_pref/2, v_pref/2) noise per axis; goal = -start."""
        circle = float(self.scenario.circle_radius)
        cx, cy = self._unit(self._uniform(_Purpose.CIRCLE_ANGLE, slot, rows, attempt))
        v = _take(v_pref, rows)[:, None]
        x = cx * circle + (self._uniform(_Purpose.NOISE_X, slot, rows, attempt) - 0.5) * v
        y = cy * circle + (self._uniform(_Purpose.NOISE_Y, slot, rows, attempt) - 0.5) * v
        return {"x": x, "y": y, "gx": -x, "gy": -y}
