"""The training pipeline end to end: presets, the CLI, config errors, kill-and-resume, workers, W&B."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf.errors import ConfigKeyError, ValidationError

from ebcadrl import runtime
from ebcadrl.config import CONF_DIR, register_configs, to_objects, validate_config
from ebcadrl.evaluate import main as evaluate_main
from ebcadrl.train import run
from programs import run_program

REPO = Path(__file__).resolve().parents[1]
METHODS = ["eb_cadrl", "eb_cadrl_no_type", "sarl", "sarl_gp", "cadrl", "lstm_rl"]
# Each smoke job in seconds: 8 demonstrations, 12 RL episodes, 4 validation and test episodes.
FAST = [
    "algo.episodes=12",
    "trainer.val_every_episodes=6",
    "trainer.val_episodes=4",
    "trainer.test_episodes=4",
]

register_configs()


def compose_cfg(*overrides: str):
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        return to_objects(compose(config_name="config", overrides=list(overrides)))


def cli(*args: str, env: dict | None = None, **kwargs) -> subprocess.Popen:
    environ = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1", **(env or {})}
    return subprocess.Popen(
        [sys.executable, "-m", "ebcadrl.train", *args],
        cwd=REPO,
        env=environ,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )


def finish(proc: subprocess.Popen, timeout: float = 300) -> str:
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, out[-3000:]
    return out


@pytest.mark.parametrize("method", METHODS)
def test_every_method_preset_trains_end_to_end(method, tmp_path):
    cfg = compose_cfg(f"+experiment=[{method},smoke]", *FAST)
    assert cfg.method == method
    summary, best_val_ws = run(cfg, tmp_path)
    assert (tmp_path / "checkpoints" / "last.pt").is_file() and (
        tmp_path / "checkpoints" / "best.pt"
    ).is_file()
    metrics = json.loads((tmp_path / "eval" / "test" / "metrics.json").read_text())
    assert metrics["episodes"] == 4 and metrics["SR"] == summary["SR"]
    assert (tmp_path / "eval" / "test" / "episodes.csv").read_text().count("\n") == 5
    val_ws = [float(row["WS"]) for row in csv.DictReader((tmp_path / "metrics" / "val.csv").open())]
    assert best_val_ws == max(val_ws)  # what Hydra sweepers maximise (hydra/sweeper=optuna_ws)
    state = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert state["counters"]["episodes"] >= 12 and state["counters"]["il_done"]
    assert state["counters"]["updates"] == 4 * state["counters"]["episodes"]


def test_no_imitation_and_warmup_episodes(tmp_path):
    # il_episodes=0: no demonstrations, RL starts from the built network with an empty buffer; the
    # first warmup_episodes episodes only fill it, and every later episode gets its updates.
    cfg = compose_cfg("+experiment=smoke", *FAST, "algo.il_episodes=0", "algo.warmup_episodes=6")
    run(cfg, tmp_path)
    state = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    c = state["counters"]
    imitation = torch.load(tmp_path / "checkpoints" / "imitation.pt", weights_only=True)
    built = to_objects(cfg)
    assert c["il_done"] and imitation["episode"] == 0
    # episodes finish in batches of up to num_envs = 4: no updates until 6 had finished, then 4 each
    assert 0 < c["updates"] <= 4 * (c["episodes"] - 6) and c["updates"] % 4 == 0
    assert c["updates"] >= 4 * (c["episodes"] - 6 - built.env.num_envs + 1)
    with pytest.raises(ValueError, match="algo.warmup_episodes"):
        validate_config(compose_cfg("+experiment=smoke", "algo.warmup_episodes=-1"))
    with pytest.raises(ValueError, match="algo.timeout_labels"):
        validate_config(compose_cfg("+experiment=smoke", "algo.timeout_labels=sometimes"))


def test_resume_from_a_portable_checkpoint(tmp_path):
    # A run moved to another machine brings checkpoints/portable.pt only (no last.pt): resume=true
    # continues from it, with the weights, counters and replay labels exact and the replayed states
    # within float16's rounding.
    args = ("+experiment=smoke", *FAST, "trainer.portable_checkpoint=true")
    run(compose_cfg(*args), tmp_path)
    last, portable = tmp_path / "checkpoints" / "last.pt", tmp_path / "checkpoints" / "portable.pt"
    full = torch.load(last, weights_only=True)
    assert portable.stat().st_size < last.stat().st_size / 2
    last.unlink()
    run(compose_cfg(*args, "algo.episodes=20", "resume=true"), tmp_path)
    resumed = torch.load(last, weights_only=True)
    assert resumed["counters"]["episodes"] >= 20
    assert resumed["counters"]["updates"] > full["counters"]["updates"]
    rows = [int(r["episode"]) for r in csv.DictReader((tmp_path / "metrics" / "val.csv").open())]
    assert rows == sorted(set(rows)) and rows[0] == 0 and max(rows) >= 18  # continued, not restarted


def test_a_finished_run_kept_without_checkpoints_resumes_as_finished(tmp_path):
    # A finished run committed as weights and test only (experiments/*/collect): relaunching its
    # sweep with resume=true returns its test instead of training it again; a longer algo.episodes
    # without a checkpoint to continue from is not finished.
    args = ("+experiment=smoke", *FAST)
    summary, _ = run(compose_cfg(*args), tmp_path)
    info = json.loads((tmp_path / "eval" / "test" / "info.json").read_text())
    assert info["checkpoint"] == "best" and info["training_episodes"] >= 12 and info["episodes"] == 4
    for name in ("last.pt", "portable.pt", "imitation.pt"):
        (tmp_path / "checkpoints" / name).unlink(missing_ok=True)
    again, _ = run(compose_cfg(*args, "resume=true"), tmp_path)
    assert json.dumps(again, sort_keys=True) == json.dumps(summary, sort_keys=True)  # NaN-safe equality
    assert not (tmp_path / "checkpoints" / "last.pt").exists()
    run(compose_cfg(*args, "algo.episodes=14", "resume=true"), tmp_path / "longer")  # fresh dir: trains
    assert (tmp_path / "longer" / "checkpoints" / "last.pt").exists()


def test_lambda_labels_train_and_resume_exactly_with_episodes_in_flight(tmp_path):
    # algo.lmbda > 0: transitions wait for their episode's end. A run stopped at a checkpoint (its
    # episodes in flight saved in last.pt and in portable.pt) and resumed ends exactly where an
    # uninterrupted one does.
    args = ("+experiment=smoke", *FAST, "algo.lmbda=0.8", "trainer.portable_checkpoint=true")
    run(compose_cfg(*args, "algo.episodes=24"), tmp_path / "full")
    run(compose_cfg(*args, "algo.episodes=12"), tmp_path / "split")
    state = torch.load(tmp_path / "split" / "checkpoints" / "last.pt", weights_only=True)
    assert int(state["pending"]["length"].sum()) > 0  # episodes were in flight at the checkpoint
    portable = torch.load(tmp_path / "split" / "checkpoints" / "portable.pt", weights_only=True)
    assert "features.packed" in portable["pending"]["transitions"]
    run(compose_cfg(*args, "algo.episodes=24", "resume=true"), tmp_path / "split")
    a, b = (torch.load(tmp_path / d / "checkpoints" / "last.pt", weights_only=True)
            for d in ("full", "split"))
    assert run_progress(a) == run_progress(b)
    for key in a["value_network"]:
        assert torch.equal(a["value_network"][key], b["value_network"][key]), key
    with pytest.raises(ValueError, match="algo.lmbda"):
        validate_config(compose_cfg("+experiment=smoke", "algo.lmbda=0.5", "algo.labels=sample"))


def test_presets_set_the_paper_methods():
    eb = compose_cfg("+experiment=eb_cadrl")
    assert eb.model.entity_type and eb.reward.collision.child == -2.0 and eb.algo.episodes == 50_000
    assert eb.entities.bicycle.count == [8, 8] and eb.env.time_limit == 35.0
    gp = compose_cfg("+experiment=sarl_gp")
    assert not gp.model.entity_type and gp.reward.collision.child == -0.25 and gp.reward.proximity
    sarl = compose_cfg("+experiment=sarl")
    assert not sarl.reward.time_bonus and not sarl.reward.proximity
    swept = compose_cfg(
        "+experiment=eb_cadrl", "reward.collision.child=-4", "reward.discomfort.bicycle.distance=0.3"
    )
    assert swept.reward.collision.child == -4 and swept.reward.discomfort.bicycle.distance == 0.3


def test_cli_smoke_run_and_printed_config(tmp_path):
    start = time.perf_counter()
    out = finish(cli("+experiment=smoke", f"hydra.run.dir={tmp_path}"))
    assert time.perf_counter() - start < 120  # the issue asks for well under a minute; generous on CI
    assert "test (eb_cadrl)" in out
    assert (tmp_path / "config.yaml").is_file() and (tmp_path / ".hydra" / "overrides.yaml").is_file()
    # the config keeps what was asked (auto), info.json says what ran here and why
    assert "precision: auto" in (tmp_path / "config.yaml").read_text()
    (info,) = json.loads((tmp_path / "info.json").read_text())["launches"]
    assert info["resume"] is False and "+experiment=smoke" in info["overrides"]
    assert info["precision"]["policy.precision"]["chosen"] in ("float32", "bfloat16")
    assert info["precision"]["algo.precision"]["reason"].startswith("auto: ")
    assert info["cpu"] and info["acting"]
    assert "policy.precision: " in out and "algo.precision: " in out
    printed = finish(cli("--cfg", "job", "+experiment=eb_cadrl"))
    assert "collision:" in printed and "entity_type: true" in printed


@pytest.mark.parametrize(
    ("overrides", "error", "match"),
    [
        (["reward.colision.child=-4"], ConfigCompositionException, "colision"),
        (["env.time_step=fast"], ConfigCompositionException, "time_step"),
        (["entities.dragon.count=[1,2]"], ConfigCompositionException, "dragon"),
        (["entities.child.count=[-1,3]"], ValueError, "entities.child.count"),
        (["entities.child.count=[4,2]"], ValueError, "entities.child.count"),
        (["entities.child.count=[120,120]"], ValueError, "entities.child.count"),
        (["model.name=transformer"], ValueError, "model.name"),
        (["algo.labels=later"], ValueError, "algo.labels"),
        (["policy.human_model=psychic"], ValueError, "policy.human_model"),
        (["trainer.test_checkpoint=first"], ValueError, "trainer.test_checkpoint"),
    ],
)
def test_bad_configuration_names_the_key(overrides, error, match):
    with pytest.raises(error) as info:
        validate_config(compose_cfg("+experiment=smoke", *overrides))
    text = str(info.value) + str(getattr(info.value, "__cause__", "") or "")
    assert match in text
    if error is ConfigCompositionException:
        assert isinstance(info.value.__cause__, (ConfigKeyError, ValidationError))


def test_threads_beyond_the_usable_cores_are_warned_about(monkeypatch):
    monkeypatch.setattr(runtime, "usable_cores", lambda: 2)
    old = torch.get_num_threads()
    try:
        with pytest.warns(UserWarning, match=r"trainer.threads=3 exceeds the 2 CPU cores"):
            runtime.configure_torch(3, seed=0)
        assert torch.get_num_threads() == 3  # a warning, not a refusal: the user asked for it
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            runtime.configure_torch(2, seed=0)
        assert torch.get_num_threads() == 2
        with pytest.raises(ValueError, match="trainer.threads must be >= 1"):
            runtime.configure_torch(0, seed=0)
    finally:
        torch.set_num_threads(old)


@pytest.mark.parametrize("which", ["best", "last"])
def test_final_test_plays_the_chosen_checkpoint(tmp_path, which):
    """``trainer.test_checkpoint``: the trainer's test equals ``ebcadrl.evaluate`` of that checkpoint."""
    overrides = ["+experiment=smoke", *FAST, f"trainer.test_checkpoint={which}"]
    summary, _ = run(compose_cfg(*overrides), tmp_path)
    ckpt = tmp_path / "checkpoints" / f"{which}.pt"
    run_program(evaluate_main, f"checkpoint={ckpt}", "split=test", "episodes=4", "progress=false",
                f"out={tmp_path / 'eval_again'}", *overrides)
    evaluated = json.loads((tmp_path / "eval_again" / "eval" / "test" / "metrics.json").read_text())
    for key in ("SR", "CR", "Time", "WS", "discounted_return", "env_steps"):
        a, b = evaluated[key], summary[key]
        assert a == b or (math.isnan(a) and math.isnan(b)), key  # Time is NaN without a success


def test_init_from_a_checkpoint_of_another_model_fails_clearly(ebcadrl_reference):
    path = ebcadrl_reference / "sarl-gp_rl_model_val_state_dict.pt"  # 13 inputs; EB-CADRL takes 17
    with pytest.raises(ValueError, match=r"model.init_from.*mlp1.0.weight.*\[300, 13\]"):
        validate_config(compose_cfg("+experiment=eb_cadrl", f"model.init_from={path}"))
    ok = compose_cfg("+experiment=sarl_gp", f"model.init_from={path}")
    validate_config(ok)  # the matching model loads


def run_progress(state: dict) -> dict:
    """A checkpoint's counters less the wall time (which no two runs share)."""
    return {k: v for k, v in state["counters"].items() if k != "wall_s"}


def _last_state(run_dir: Path) -> dict:
    return torch.load(run_dir / "checkpoints" / "last.pt", weights_only=True)


def test_more_workers_than_usable_cores_are_warned_about(monkeypatch):
    """(That a run with workers exits once tested, its worker processes closed, the CLI runs of
    ``test_fault_injection.py`` with ``trainer.num_workers=2`` show: they would time out otherwise.)"""
    from ebcadrl.training import builders

    monkeypatch.setattr(builders, "usable_cores", lambda: 1)
    with pytest.warns(UserWarning, match=r"trainer.num_workers=2 exceeds the 1 CPU cores"):
        env = builders.make_train_env(compose_cfg("+experiment=smoke", "trainer.num_workers=2"),
                                      torch.device("cpu"))
    env.close()


def test_two_workers_train_end_to_end(tmp_path):
    """``trainer.num_workers=2``: the collector runs a ParallelEnv of two batched envs."""
    cfg = compose_cfg("+experiment=smoke", "trainer.num_workers=2", *FAST)
    summary, _ = run(cfg, tmp_path / "two")
    c = _last_state(tmp_path / "two")["counters"]
    # the single-env schedule: each finished episode buys its updates, and the run passes its target
    assert c["episodes"] >= 12 and c["updates"] == 4 * c["episodes"] and c["env_steps"] > 0
    assert summary["episodes"] == 4
    rows = (tmp_path / "two" / "metrics" / "train.csv").read_text().splitlines()
    assert len(rows) >= 2 and rows[0].startswith("episode,")


def eager_and_compiled_updates(trainer) -> list[tuple[torch.Tensor, list[torch.Tensor]]]:
    """Loss and parameter gradients of one replay batch through the trainer's eager loss, then its
    compiled one: ``[(loss, grads), (loss, grads)]``."""
    batch = trainer.replay.sample()
    params = trainer.optimizer.param_groups[0]["params"]
    results = []
    for loss_value in (trainer._loss_value_eager, trainer._loss_value):
        trainer.optimizer.zero_grad(set_to_none=True)
        loss = loss_value(batch.clone())
        loss.backward()
        results.append((loss.detach(), [p.grad.clone() for p in params]))
    return results


def test_compiled_updates_give_the_eager_loss_and_gradients(tmp_path):
    """``algo.compile``: the compiled loss (its forward and backward graphs) on a replay batch gives the
    eager loss and gradients, up to float32 rounding of the fused kernels, and the fused SGD step
    moves the weights as the eager one does; a resumed run keeps its own SGD kernel."""
    from ebcadrl.training.builders import build_trainer

    cfg = compose_cfg("+experiment=smoke", "algo.compile=true", "algo.precision=float32")
    trainer = build_trainer(cfg, tmp_path)
    assert trainer._loss_value is not trainer._loss_value_eager
    trainer.imitation()
    (eager, eager_grads), (compiled, compiled_grads) = eager_and_compiled_updates(trainer)
    assert torch.isclose(compiled, eager, rtol=1e-5), (compiled, eager)
    for g_compiled, g_eager in zip(compiled_grads, eager_grads, strict=True):
        torch.testing.assert_close(g_compiled, g_eager, rtol=1e-4, atol=1e-6)

    # The step is PyTorch's fused SGD: two momentum steps from the same weights and gradients land
    # where the per-tensor loop does, up to float32 rounding (weights ~1, steps lr·grad).
    assert all(group["fused"] for group in trainer.optimizer.param_groups)
    params = list(trainer.loss.parameters())
    start = [p.detach().clone() for p in params]
    landed = []
    for fused in (True, False):
        with torch.no_grad():
            for p, p0 in zip(params, start, strict=True):
                p.copy_(p0)
        group = trainer.optimizer.param_groups[0]
        sgd = torch.optim.SGD(params, lr=group["lr"], momentum=group["momentum"], fused=fused)
        for _ in range(2):
            for p, g in zip(params, compiled_grads, strict=True):
                p.grad = g.clone()
            sgd.step()
        landed.append([p.detach().clone() for p in params])
    assert any(not torch.equal(p, p0) for p, p0 in zip(landed[0], start, strict=True))
    for p_fused, p_loop in zip(*landed, strict=True):
        torch.testing.assert_close(p_fused, p_loop, rtol=1e-6, atol=1e-7)

    # A checkpoint keeps its run's kernel choice out of the resuming run's optimizer.
    trainer.save()
    eager_trainer = build_trainer(compose_cfg("+experiment=smoke"), tmp_path / "eager")
    eager_trainer.load(trainer.last_path)
    assert not any(group["fused"] for group in eager_trainer.optimizer.param_groups)


def test_compiled_bfloat16_updates_unfuse_addmm_and_stay_close_to_eager(tmp_path, monkeypatch):
    """``algo.compile`` with ``algo.precision=bfloat16`` on a CPU: the compile runs ``UnfuseAddmm`` on
    the forward and backward graphs, and the loss and gradients stay within bfloat16 rounding of eager
    autocast (8 significant bits, ~0.4% per rounding over a few layers: 1e-2 on the loss, 5e-2 on the
    norm-relative error of the whole gradient; single tensors whose gradient nearly cancels, like the
    attention biases under the softmax's shift invariance, are relatively noisier)."""
    from torch._inductor import config as inductor_config

    from ebcadrl.training import inductor_passes
    from ebcadrl.training.builders import build_trainer

    rewritten = []
    original = inductor_passes.UnfuseAddmm.__call__

    def counting(self, graph):
        before = sum(n.target is torch.ops.aten.addmm.default for n in graph.nodes)
        original(self, graph)
        rewritten.append(before - sum(n.target is torch.ops.aten.addmm.default for n in graph.nodes))

    monkeypatch.setattr(inductor_passes.UnfuseAddmm, "__call__", counting)
    cfg = compose_cfg("+experiment=smoke", "algo.compile=true", "algo.precision=bfloat16")
    trainer = build_trainer(cfg, tmp_path)
    trainer.imitation()
    with inductor_config.patch(fx_graph_cache=False):  # a cached graph would skip the passes
        (eager, eager_grads), (compiled, compiled_grads) = eager_and_compiled_updates(trainer)
    assert len(rewritten) == 2 and all(k > 0 for k in rewritten), rewritten  # forward and backward
    assert torch.isclose(compiled, eager, rtol=1e-2), (compiled, eager)
    g_compiled = torch.cat([g.flatten() for g in compiled_grads])
    g_eager = torch.cat([g.flatten() for g in eager_grads])
    error = (g_compiled - g_eager).norm() / g_eager.norm()  # 0.011 when written
    assert error <= 5e-2, error


@pytest.mark.parametrize("labels", ["store", "sample"])
def test_replay_holds_only_what_the_loss_reads(labels, tmp_path):
    """Demonstrations and RL transitions enter the replay buffer with exactly the loss's entries:
    store-time labels keep (features, present, value_target) and drop the next state; sample-time
    labels keep the next state, its reward and terminated flag, and no stored label."""
    from ebcadrl.training.builders import build_trainer

    trainer = build_trainer(compose_cfg("+experiment=smoke", f"algo.labels={labels}", "algo.episodes=4"),
                            tmp_path)
    trainer.imitation()
    after_imitation = len(trainer.replay)
    trainer.reinforcement()
    assert len(trainer.replay) > after_imitation  # RL transitions were stored too
    stored = set(trainer.replay.storage[: len(trainer.replay)].keys(include_nested=True, leaves_only=True))
    stored.discard("index")  # the buffer's own bookkeeping (TensorDictReplayBuffer writes it)
    assert stored == set(trainer.loss.in_keys)
    assert any(isinstance(k, tuple) and k[0] == "next" for k in stored) == (labels == "sample")


@pytest.mark.parametrize("labels", ["sample", "lambda"])
def test_renamed_loss_keys_flow_through_imitation_and_rl(labels, tmp_path):
    """``loss.set_keys`` renames reach every transition training lays out: demonstrations, RL
    transitions, their labels, the episodes in flight, the replay buffer and the portable checkpoint use
    the new names, and imitation and the RL updates train on them."""
    from ebcadrl.training.builders import build_trainer

    extra = (("algo.labels=sample",) if labels == "sample"
             else ("algo.lmbda=0.8", "trainer.portable_checkpoint=true"))
    trainer = build_trainer(compose_cfg("+experiment=smoke", "algo.episodes=4", *extra), tmp_path)
    trainer.loss.set_keys(features=("obs", "rows"), present=("obs", "mask"), value="v", reward="r",
                          terminated="term", truncated="trunc", done="end", value_target="y")
    weights = lambda: [p.detach().clone() for p in trainer.value_network.parameters()]  # noqa: E731
    start = weights()
    trainer.imitation()
    imitated = weights()
    assert any(not torch.equal(a, b) for a, b in zip(start, imitated, strict=True))
    trainer.reinforcement()
    assert trainer.counters.updates > 0
    assert any(not torch.equal(a, b) for a, b in zip(imitated, weights(), strict=True))
    stored = set(trainer.replay.storage[: len(trainer.replay)].keys(include_nested=True, leaves_only=True))
    assert stored - {"index"} == set(trainer.loss.in_keys) and ("obs", "rows") in stored
    assert ("y" in stored) == (labels == "lambda") and not {"features", "value_target"} & stored
    if labels == "lambda":  # the portable checkpoint packs the renamed features, and loads back
        portable = torch.load(trainer.portable_path, weights_only=True)
        assert "obs.rows.packed" in portable["replay"]["_storage"]["_storage"]  # TorchRL's flat keys
        trainer.load(trainer.portable_path)


def test_training_acts_through_the_compiled_live_network(tmp_path):
    """``policy.compile=true`` in training: the lookahead acts and validates through a compiled network
    that wraps the trained one, so after RL updates it still scores candidates as the eager network
    with the current weights does."""
    from ebcadrl.models.compiled import CompiledValueNetwork
    from ebcadrl.training.builders import build_trainer, make_lookahead

    cfg = compose_cfg("+experiment=smoke", "policy.compile=true", "policy.precision=float32",
                      "algo.episodes=4")
    trainer = build_trainer(cfg, tmp_path)
    acting = trainer.lookahead.value_network
    assert isinstance(acting, CompiledValueNetwork) and acting.network is trainer.value_network
    trainer.imitation()
    start = [p.detach().clone() for p in trainer.value_network.parameters()]
    trainer.reinforcement()
    assert trainer.counters.updates > 0
    assert any(not torch.equal(a, p) for a, p in zip(start, trainer.value_network.parameters(), strict=True))
    obs = trainer.val_env.reset()
    eager = make_lookahead(cfg, trainer.value_network, trainer.val_env)
    with torch.no_grad():
        compiled_value = trainer.lookahead.candidate_values(obs)[2]
        eager_value = eager.candidate_values(obs)[2]
    torch.testing.assert_close(compiled_value, eager_value, rtol=1e-5, atol=1e-5)


@pytest.mark.usefixtures("amx_kernel")
def test_training_acts_and_validates_through_a_frozen_amx_snapshot_of_the_current_weights(tmp_path):
    """``policy.compile=true`` in bfloat16 where the AMX kernel runs: acting, validation (and the test,
    and the video) play a frozen snapshot through the kernel, retaken after every round of updates and
    at each evaluation: after the weights change, it values candidates bit for bit as a freshly built
    snapshot of the new weights. ``policy.kernel=inductor`` acts through the compiled live network."""
    from ebcadrl.models.compiled import CompiledValueNetwork, FrozenValueNetwork
    from ebcadrl.training.builders import build_trainer, make_lookahead

    cfg = compose_cfg("+experiment=smoke", "policy.compile=true", "policy.precision=bfloat16",
                      "algo.episodes=6")
    trainer = build_trainer(cfg, tmp_path / "amx")
    snapshot = trainer.lookahead.value_network
    assert isinstance(snapshot, FrozenValueNetwork) and snapshot.kernel == "amx"
    obs = trainer.val_env.reset()

    def next_values(policy):
        with torch.no_grad():
            return policy.candidate_values(obs)[1]

    def fresh():
        copy = FrozenValueNetwork(trainer.value_network, "bfloat16", kernel="amx")
        return next_values(make_lookahead(cfg, copy, trainer.val_env))

    before = next_values(trainer._current_lookahead())
    trainer.imitation()  # new weights
    after = next_values(trainer._current_lookahead())
    assert not torch.equal(before, after) and torch.equal(after, fresh())
    assert trainer.validate()["episodes"] == cfg.trainer.val_episodes
    # whenever the collector acts, the snapshot holds the weights of the last update
    frozen_at, acted_at = [0], []  # validate() just refroze it, before any update
    refreeze, forward = snapshot.refreeze, trainer.lookahead.forward
    snapshot.refreeze = lambda net: (refreeze(net), frozen_at.__setitem__(0, trainer.counters.updates))
    trainer.lookahead.forward = lambda td: (acted_at.append(trainer.counters.updates - frozen_at[0]),
                                            forward(td))[1]
    trainer.reinforcement()
    assert trainer.counters.updates > 0 and len(acted_at) > 10 and set(acted_at) == {0}
    assert torch.equal(next_values(trainer.lookahead), fresh())

    inductor = compose_cfg("+experiment=smoke", "policy.compile=true", "policy.precision=bfloat16",
                           "policy.kernel=inductor")
    live = build_trainer(inductor, tmp_path / "inductor")
    assert isinstance(live.lookahead.value_network, CompiledValueNetwork)
    assert live._current_lookahead() is live.lookahead


def test_csv_rows_with_new_columns_rewrite_the_header(tmp_path):
    from ebcadrl.training.trainer import Trainer

    path = tmp_path / "val.csv"
    Trainer._append_csv(path, {"episode": 0, "SR": 0.5})
    Trainer._append_csv(path, {"episode": 1, "wall_s": 3.0, "SR": 0.6})  # a newer version resumed it
    Trainer._append_csv(path, {"episode": 2, "SR": 0.7})
    rows = list(csv.DictReader(path.open()))
    assert [r["episode"] for r in rows] == ["0", "1", "2"]
    assert [r["SR"] for r in rows] == ["0.5", "0.6", "0.7"]
    assert [r["wall_s"] for r in rows] == ["", "3.0", ""]
