"""CPU/CUDA parity of the pieces the training loop runs on the device (skipped without a GPU)."""

from __future__ import annotations

import pytest
import torch

from ebcadrl.models import SARL
from ebcadrl.policy.lookahead import OneStepLookahead
from ebcadrl.sim.entities import EntitiesConfig
from ebcadrl.sim.env import CrowdNavEnv, EnvConfig
from ebcadrl.sim.orca import orca_velocities, preferred_velocity
from ebcadrl.sim.orca_bench import default_scene
from ebcadrl.sim.reward import RewardConfig

pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device on this machine"),
]


def crowd_trajectory(device: str, steps: int = 20) -> torch.Tensor:
    """Positions ``[steps, B, N, 2]`` of the default 27-entity crowd moved by ORCA on ``device``."""
    scene = {k: v.to(device) for k, v in default_scene(16, seed=3).items()}
    position, velocity = scene["position"], torch.zeros_like(scene["position"])
    static = scene["static"]
    out = []
    for _ in range(steps):
        pref = preferred_velocity(position, scene["goal"], scene["v_pref"], 0.25)
        pref = torch.where(static.unsqueeze(-1), torch.zeros_like(pref), pref)
        speed = torch.where(static, torch.zeros_like(scene["v_pref"]), scene["v_pref"])
        velocity = orca_velocities(position, velocity, pref, scene["radius"] + 0.01, speed, time_step=0.25,
                                   neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, static=static)
        position = position + velocity * 0.25
        out.append(position.cpu())
    return torch.stack(out)


def test_orca_trajectories_match_cpu():
    """20 free steps of the default crowd: CUDA within 1e-4 m of CPU (the issue's tolerance)."""
    assert (crowd_trajectory("cpu") - crowd_trajectory("cuda")).abs().max() <= 1e-4


def test_lookahead_actions_match_cpu():
    """Same actions on CUDA and CPU wherever the CPU's top two values differ by more than 1e-5."""
    torch.manual_seed(0)
    network = SARL(17)
    env = CrowdNavEnv(EnvConfig(), EntitiesConfig(), RewardConfig(), num_envs=32)
    td = env.reset()
    for _ in range(5):
        td["action"] = torch.randint(0, 81, (32,))
        td = env.step(td)["next"]

    def policy(device: str) -> OneStepLookahead:
        return OneStepLookahead(network.to(device), env.reward_fn.to(device), env.actions.to(device),
                                time_step=0.25, discount=0.9 ** 0.15)

    _, _, cpu_values = policy("cpu").candidate_values(td)
    cuda_td = policy("cuda")(td.clone().to("cuda"))
    top2 = cpu_values.topk(2, dim=-1).values
    clear = (top2[:, 0] - top2[:, 1]) > 1e-5
    cpu_action = cpu_values.argmax(-1)
    assert torch.equal(cuda_td["action"].cpu()[clear], cpu_action[clear])


def test_env_runs_on_cuda_end_to_end():
    env = CrowdNavEnv(EnvConfig(), EntitiesConfig(), RewardConfig(), num_envs=64, device="cuda")
    rollout = env.rollout(50, break_when_any_done=False)
    assert rollout.device.type == "cuda" and rollout["next", "reward"].isfinite().all()
