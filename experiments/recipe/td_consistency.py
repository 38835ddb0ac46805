"""Is a value network Bellman-consistent in our simulator? TD residuals by kind of step.

Plays ``--episodes`` training scenes greedily with the network's own lookahead (the policy the RL loop
starts from at small ε), and reports, per kind of step, the mean and spread of the one-step TD residual
``δ = y − V(s)`` with ``y = r + γ̄·V(s')`` (``y = r`` at terminated steps; a timeout as ``--timeout``
says), plus the Monte-Carlo return of each episode against V(s_0). A network that is a fixed point of
the RL loop's labels has δ ≈ 0 everywhere; a systematic δ is where the loop will pull it.

    python experiments/recipe/td_consistency.py \
        --weights data/reference/ebcadrl/eb-cadrl_rl_model_val_state_dict.pt
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from ebcadrl.config import CONF_DIR, register_configs, to_objects
from ebcadrl.objectives.v_learning import VLearningLoss, discounted_returns
from ebcadrl.policy.orca_robot import OrcaRobotPolicy
from ebcadrl.sim.reward import Outcome
from ebcadrl.training.builders import discount_of, make_env, make_lookahead, make_value_network
from ebcadrl.training.episodes import run_episodes
from ebcadrl.training.transitions import transitions_from_step


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True)
    p.add_argument("--experiment", default="eb_cadrl", help="the method preset (its reward and network)")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--num-envs", type=int, default=50)
    p.add_argument("--seed", type=int, default=12345, help="training-split seed of the scenes")
    p.add_argument("--override", action="append", default=[], help="extra Hydra override")
    p.add_argument("--policy", choices=("lookahead", "orca"), default="lookahead",
                   help="who plays: the network's greedy lookahead, or the ORCA robot (the demonstrator)")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    torch.set_num_threads(1)
    register_configs()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        dcfg = compose("config", overrides=[f"+experiment={args.experiment}",
                                            f"model.init_from={args.weights}",
                                            *args.override])
    cfg = to_objects(dcfg)
    mode = "velocity" if args.policy == "orca" else "discrete"
    env = make_env(cfg, split="train", num_envs=args.num_envs, seed=args.seed, action_mode=mode)
    net = make_value_network(cfg, torch.device("cpu")).eval()
    if args.policy == "orca":
        policy = OrcaRobotPolicy(cfg.env.orca, time_step=cfg.env.time_step)
    else:
        policy = make_lookahead(cfg, net, env)
    gamma_bar = discount_of(cfg)
    steps = []

    def on_step(td, active):
        step = transitions_from_step(td, bool(cfg.model.entity_type), VLearningLoss.default_keys())
        step["outcome"] = td["next", "info", "outcome"]
        step["discomfort"] = td["next", "info", "discomfort"]
        step["done"] = td["next", "done"].squeeze(-1)
        step["active"] = active
        steps.append(step)

    run_episodes(env, policy, args.episodes, on_step, desc="play", progress=True)
    rollout = torch.stack(steps, dim=1)  # [B, T]
    returns = discounted_returns(rollout["next", "reward"].squeeze(-1), rollout["done"], gamma_bar)
    first = torch.ones_like(rollout["done"])
    first[:, 1:] = rollout["done"][:, :-1]
    data = rollout[rollout["active"]]
    g = returns[rollout["active"]]
    is_first = first[rollout["active"]]
    with torch.no_grad():
        v = torch.cat([net(c["features"], c["present"]) for c in data.split(2048)]).squeeze(-1)
        v_next = torch.cat([net(c["next", "features"], c["next", "present"]) for c in data.split(2048)])
    v_next = v_next.squeeze(-1)
    r = data["next", "reward"].squeeze(-1)
    outcome = data["outcome"]
    term = (outcome == Outcome.SUCCESS) | (outcome == Outcome.COLLISION)
    timeout = outcome == Outcome.TIMEOUT
    delta_boot = r + gamma_bar * torch.where(term, 0.0, v_next) - v
    delta_term = r + gamma_bar * torch.where(term | timeout, 0.0, v_next) - v
    running = outcome == Outcome.RUNNING
    kinds = {
        "running, r = 0": running & (r == 0),
        "running, discomfort": running & (r != 0),
        "success": outcome == Outcome.SUCCESS,
        "collision": outcome == Outcome.COLLISION,
        "timeout (bootstrapped)": timeout,
        "all": torch.ones_like(running),
    }
    out = {"gamma_bar": gamma_bar, "steps": int(r.numel()), "kinds": {}}
    print(f"{'kind':26s} {'n':>7s} {'mean V':>8s} {'mean y':>8s} {'mean δ':>8s} {'|δ|':>7s}")
    for name, m in kinds.items():
        d = delta_boot[m]
        row = {"n": int(m.sum()), "V": float(v[m].mean()), "y": float((d + v[m]).mean()),
               "delta": float(d.mean()), "abs_delta": float(d.abs().mean())}
        out["kinds"][name] = row
        print(f"{name:26s} {row['n']:7d} {row['V']:8.3f} {row['y']:8.3f} {row['delta']:8.3f} {row['abs_delta']:7.3f}")
    d = delta_term[timeout]
    out["kinds"]["timeout (terminal, y = r)"] = {"n": int(timeout.sum()), "delta": float(d.mean())}
    print(f"{'timeout (terminal, y = r)':26s} {int(timeout.sum()):7d} {'':8s} {'':8s} {float(d.mean()):8.3f}")
    mc_all = g - v
    out["monte_carlo"] = {"mean_G_minus_V": float(mc_all.mean()), "abs": float(mc_all.abs().mean())}
    print("every state: Monte-Carlo label G − V: mean {mean_G_minus_V:.3f}, |·| {abs:.3f}".format(**out["monte_carlo"]))
    mc = g[is_first] - v[is_first]
    out["start_state"] = {"mean_V": float(v[is_first].mean()), "mean_G": float(g[is_first].mean()),
                          "mean_G_minus_V": float(mc.mean()), "episodes": int(is_first.sum())}
    print("start states: mean V {mean_V:.3f}, mean return G {mean_G:.3f}, G − V {mean_G_minus_V:.3f} "
          "({episodes} episodes)".format(**out["start_state"]))
    for name in ("SUCCESS", "COLLISION", "TIMEOUT"):
        ends = int((outcome == getattr(Outcome, name)).sum())
        out[f"episodes_{name.lower()}"] = ends
    print({k: v for k, v in out.items() if k.startswith("episodes_")})
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
