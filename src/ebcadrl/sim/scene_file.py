"""Fixed scenes from a JSON file (``env.scenes``): a benchmark that does not depend on the sampler.

The format is that of the authors' release scenes (``data/reference/ebcadrl/scenes.json``): a top-level
``scenes`` list, each entry with ``robot`` (``start``, ``goal``, ``radius``, ``v_pref``), ``humans`` (per
human ``type`` of ``adult``/``bicycle``/``child``, ``radius``, ``v_pref``, ``start``, ``goal``; in type
order, at most the configured count of each type) and ``walls`` (``center_m``, ``size_m`` = (width along
x, height along y)). Scene id ``k`` plays file scene ``k mod len(scenes)``. The walls' view discs follow
``scenario.walls`` (their radius and offsets), as in sampled scenes. Every check fails in one line
naming ``env.scenes``.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import Tensor

from ebcadrl.sim.entities import MOVING_TYPES, TYPE_NAMES, EntitiesConfig, RobotConfig
from ebcadrl.sim.scenarios import ScenarioConfig, slot_layout, wall_disc_offsets, wall_disc_radius

__all__ = ["load_scene_file", "scenes_from_file"]

_KEY = "env.scenes"


def _error(path: str, where: str, what: str) -> ValueError:
    return ValueError(f"{_KEY}={path}: {where}: {what}")


def _pair(value, path: str, where: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise _error(path, where, f"expected two numbers [x, y], got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise _error(path, where, f"expected finite numbers, got {value!r}")
    return x, y


def _positive(value, path: str, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise _error(path, where, f"expected a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise _error(path, where, f"must be positive, got {value!r}")
    return v


def _agent(entry: dict, path: str, where: str) -> dict:
    """An agent's ``start``, ``goal`` (m), ``radius`` (m) and ``v_pref`` (m/s) from a scene-file entry."""
    return {"start": _pair(entry["start"], path, f"{where}.start"),
            "goal": _pair(entry["goal"], path, f"{where}.goal"),
            "radius": _positive(entry["radius"], path, f"{where}.radius"),
            "v_pref": _positive(entry["v_pref"], path, f"{where}.v_pref")}


@lru_cache(maxsize=8)
def load_scene_file(path: str) -> tuple[dict, ...]:
    """The scenes of the JSON file ``path``, parsed and checked (numbers as Python floats, m and m/s):
    per scene ``robot`` {start, goal, radius, v_pref}, ``humans`` [{type, radius, v_pref, start, goal}]
    and ``walls`` [{center, size}]. Raises ``ValueError`` naming ``env.scenes``."""
    try:
        raw = json.loads(Path(path).read_text())
    except OSError as err:
        raise ValueError(f"{_KEY}={path}: cannot read the file ({err.strerror})") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{_KEY}={path}: not valid JSON ({err.msg}, line {err.lineno})") from None
    scenes = raw.get("scenes") if isinstance(raw, dict) else None
    if not isinstance(scenes, list) or not scenes:
        raise ValueError(f"{_KEY}={path}: expected an object with a non-empty 'scenes' list")
    out = []
    for i, scene in enumerate(scenes):
        where = f"scenes[{i}]"
        try:
            robot, humans, walls = scene["robot"], scene["humans"], scene.get("walls", [])
        except (KeyError, TypeError):
            raise _error(path, where, "expected keys 'robot' and 'humans'") from None
        if not isinstance(humans, list) or not isinstance(walls, list):
            raise _error(path, where, "'humans' and 'walls' must be lists")
        try:
            parsed_robot = _agent(robot, path, f"{where}.robot")
            parsed_humans = []
            for j, h in enumerate(humans):
                hw = f"{where}.humans[{j}]"
                if h["type"] not in [TYPE_NAMES[t] for t in MOVING_TYPES]:
                    raise _error(path, f"{hw}.type", f"expected adult, bicycle or child, got {h['type']!r}")
                parsed_humans.append({"type": h["type"], **_agent(h, path, hw)})
            parsed_walls = []
            for j, w in enumerate(walls):
                ww = f"{where}.walls[{j}]"
                size = _pair(w["size_m"], path, f"{ww}.size_m")
                if min(size) <= 0:
                    raise _error(path, f"{ww}.size_m",
                                 f"a wall needs a positive width and height, got {list(size)}")
                parsed_walls.append({"center": _pair(w["center_m"], path, f"{ww}.center_m"), "size": size})
        except (KeyError, TypeError) as err:
            raise _error(path, where, f"missing or malformed entry {err}") from None
        _check_walls_clear(parsed_robot, parsed_walls, path, where)
        out.append({"robot": parsed_robot, "humans": parsed_humans, "walls": parsed_walls})
    return tuple(out)


def _check_walls_clear(robot: dict, walls: list[dict], path: str, where: str) -> None:
    """A wall may not cover the robot's start or goal (the robot's disc must lie outside it)."""
    r = robot["radius"]
    for j, w in enumerate(walls):
        (cx, cy), (sx, sy) = w["center"], w["size"]
        for name in ("start", "goal"):
            px, py = robot[name]
            dx, dy = max(abs(px - cx) - sx / 2, 0.0), max(abs(py - cy) - sy / 2, 0.0)
            if dx * dx + dy * dy < r * r:
                raise _error(path, f"{where}.walls[{j}]",
                             f"the wall at {list(w['center'])} of size {list(w['size'])} covers the robot's "
                             f"{name} {list(robot[name])} (robot radius {r})")


def scenes_from_file(
    path: str, scene_ids: Tensor, *, entities: EntitiesConfig, robot: RobotConfig, scenario: ScenarioConfig
) -> TensorDict:
    """``sample_scenes``' TensorDict (same keys, shapes and slot layout, on the CPU) for ``scene_ids``
    ``[B]`` from the file ``path``; the configured counts and walls set the layout, and a file scene that
    does not fit it (more humans of a type than ``entities.<type>.count[1]``, another number of walls
    than ``scenario.walls.count``) is an error naming ``env.scenes``."""
    scenes = load_scene_file(str(path))
    types, static = slot_layout(entities, scenario)
    N, W = types.numel(), int(scenario.walls.count)
    by_type = entities.by_type()
    first, start = {}, 0
    for t, tc in by_type.items():
        first[t] = start
        start += int(tc.count[1])
    offsets = wall_disc_offsets(scenario.walls) if W else []
    n_disc, r_disc = len(offsets), wall_disc_radius(scenario.walls)
    wall_first = N - W * n_disc
    name_to_type = {TYPE_NAMES[t]: t for t in MOVING_TYPES}
    B = scene_ids.numel()
    pos, goal = torch.zeros(B, N, 2, dtype=torch.float64), torch.zeros(B, N, 2, dtype=torch.float64)
    radius = torch.tensor([float(by_type[int(t)].radius[0]) for t in types], dtype=torch.float64).repeat(B, 1)
    v_pref, present = torch.zeros(B, N, dtype=torch.float64), torch.zeros(B, N, dtype=torch.bool)
    r_start, r_goal = torch.zeros(B, 2, dtype=torch.float64), torch.zeros(B, 2, dtype=torch.float64)
    r_radius, r_v = torch.zeros(B, dtype=torch.float64), torch.zeros(B, dtype=torch.float64)
    w_center, w_half = torch.zeros(B, W, 2, dtype=torch.float64), torch.zeros(B, W, 2, dtype=torch.float64)
    for b, sid in enumerate(scene_ids.tolist()):
        k = int(sid) % len(scenes)
        scene = scenes[k]
        rb = scene["robot"]
        r_start[b], r_goal[b] = torch.tensor(rb["start"]), torch.tensor(rb["goal"])
        r_radius[b], r_v[b] = rb["radius"], rb["v_pref"]
        used = {t: 0 for t in MOVING_TYPES}
        for h in scene["humans"]:
            t = name_to_type[h["type"]]
            if used[t] >= int(by_type[t].count[1]):
                raise ValueError(f"{_KEY}={path}: scenes[{k}] has more {h['type']}s than "
                                 f"entities.{h['type']}.count={list(by_type[t].count)} allows")
            i = first[t] + used[t]
            used[t] += 1
            pos[b, i], goal[b, i] = torch.tensor(h["start"]), torch.tensor(h["goal"])
            radius[b, i], v_pref[b, i], present[b, i] = h["radius"], h["v_pref"], True
        if len(scene["walls"]) != W:
            raise ValueError(f"{_KEY}={path}: scenes[{k}] has {len(scene['walls'])} walls but "
                             f"scenario.walls.count={W}")
        for w, wall in enumerate(scene["walls"]):
            (cx, cy), (sx, sy) = wall["center"], wall["size"]
            w_center[b, w], w_half[b, w] = torch.tensor([cx, cy]), torch.tensor([sx / 2, sy / 2])
            along_x = sx >= sy
            for j, off in enumerate(offsets):
                i = wall_first + w * n_disc + j
                p = torch.tensor([cx + off, cy] if along_x else [cx, cy + off])
                pos[b, i] = goal[b, i] = p
                radius[b, i], present[b, i] = r_disc, True
    scene_td = TensorDict(
        {
            "robot_position": r_start.float(),
            "robot_goal": r_goal.float(),
            "robot_radius": r_radius.float(),
            "robot_v_pref": r_v.float(),
            "position": pos.float(),
            "goal": goal.float(),
            "radius": radius.float(),
            "v_pref": v_pref.float(),
            "type": types.expand(B, N).clone(),
            "present": present,
            "static": static.expand(B, N).clone(),
            "scene_id": scene_ids.to("cpu", torch.int64).clone(),
        },
        batch_size=[B],
    )
    if W:
        scene_td["wall_center"], scene_td["wall_half_size"] = w_center.float(), w_half.float()
    return scene_td
