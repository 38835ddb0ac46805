"""``python -m ebcadrl.bench``: every section runs in quick mode and writes well-formed records.

No speed is asserted: these tests only check that the measurements run and report what they claim.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from ebcadrl import runtime
from ebcadrl.bench import sim as bench_sim
from ebcadrl.bench.budget import alarm, budgeted, section_deadline
from ebcadrl.bench.cli import build_parser, main, options_from_args
from ebcadrl.bench.lookahead import bench_lookahead, lookahead_variants
from ebcadrl.bench.roof import sarl_backward_shapes, sarl_flops, sarl_layer_shapes, sarl_update_flops
from ebcadrl.bench.train import QUICK_UPDATES_PER_EPISODE, schedule_epsilons, train_config, whole_run_record
from ebcadrl.config import Config
from ebcadrl.models import SARL
from ebcadrl.models.kernels.sarl_amx import amx_unavailable
from ebcadrl.runtime import bfloat16_unsupported, cpu_model

FIELDS = ("name", "batch", "value", "unit", "device", "precision")
UNITS = {
    "orca_agent_steps_per_s": "agent-steps/s",
    "env_steps_per_s": "env-steps/s",
    "env_steps_autoreset_per_s": "env-steps/s",
    "lookahead_decisions_per_s": "decisions/s",
    "lookahead_gflops": "GFLOP/s",
    "matmul_roof_gflops": "GFLOP/s",
    "updates_per_s": "updates/s",
    "update_gflops": "GFLOP/s",
    "update_matmul_roof_gflops": "GFLOP/s",
    "train_env_steps_per_s": "env-steps/s",
    "train_run_env_steps_per_s": "env-steps/s",
    "eval_env_steps_per_s": "env-steps/s",
}


def check_records(records: list[dict], names: set[str], batches: set[int] | None = None) -> None:
    """Every record has the common fields, a known unit and a positive finite value; ``names`` (and
    ``batches``, when given) are exactly the ones reported."""
    assert records, "no records written"
    for r in records:
        assert all(k in r for k in FIELDS), r
        assert r["unit"] == UNITS[r["name"]], r
        assert r["device"] == "cpu" and r["precision"] in ("float32", "bfloat16"), r
        assert math.isfinite(r["value"]) and r["value"] > 0, r
    assert {r["name"] for r in records} == names
    if batches is not None:
        assert {r["batch"] for r in records} == batches


def run_main(tmp_path: Path, *argv: str) -> list[dict]:
    """``main(argv + --json)`` in this process (global RNG state preserved); returns the records."""
    out = tmp_path / "bench.json"
    with torch.random.fork_rng():
        assert main([*argv, "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_sim_quick_as_module(tmp_path):
    out = tmp_path / "sim.json"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled"}
    proc = subprocess.run(
        [sys.executable, "-m", "ebcadrl.bench", "sim", "--quick", "--batches", "1,4", "--json", str(out)],
        capture_output=True, text=True, timeout=180, env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert "orca_agent_steps_per_s" in proc.stdout and "RVO2 (same run)" in proc.stdout
    # a header naming the sections, the CPU and the threads; the records' file at the end
    assert proc.stdout.startswith(f"ebcadrl.bench sim: {cpu_model()}, 1 thread; records to {out}\n")
    records = json.loads(out.read_text())
    assert proc.stdout.splitlines()[-1] == f"wrote {out} ({len(records)} records)"
    # RVO2 itself, timed in the same run (pyrvo comes with the bench extra that `make setup` installs)
    (rvo2,) = [r for r in records if r["name"] == "rvo2_agent_steps_per_s"]
    assert "missing" not in rvo2 and math.isfinite(rvo2["value"]) and rvo2["value"] > 0
    records = [r for r in records if r is not rvo2]
    check_records(records, {"orca_agent_steps_per_s", "env_steps_per_s", "env_steps_autoreset_per_s"}, {1, 4})
    orca = [r for r in records if r["name"] == "orca_agent_steps_per_s"]
    assert all(r["rvo2"] == rvo2["value"] and r["vs_rvo2"] == pytest.approx(r["value"] / rvo2["value"])
               for r in orca)
    # the C step and eager torch, each at both batch sizes, named in the table
    assert sorted((r["kernel"], r["batch"]) for r in orca) == [("c", 1), ("c", 4), ("torch", 1), ("torch", 4)]
    assert "the C step" in proc.stdout
    assert all(r["vs_b1"] > 0 for r in records)  # every row has its B = 1 figure beside it


def test_sim_without_pyrvo_says_so_and_reports_no_ratio(tmp_path, monkeypatch):
    monkeypatch.setattr(bench_sim, "rvo2_unavailable", lambda: "pyrvo is not installed")
    records = run_main(tmp_path, "sim", "--quick", "--batches", "1")
    (rvo2,) = [r for r in records if r["name"] == "rvo2_agent_steps_per_s"]
    assert rvo2["missing"] == "pyrvo is not installed" and math.isnan(rvo2["value"])
    orca = [r for r in records if r["name"] == "orca_agent_steps_per_s"]
    assert orca and all(math.isnan(r["vs_rvo2"]) for r in orca)
    assert all(r["entities"] == 27 for r in records if r["name"].startswith("env_steps"))


def test_lookahead_quick(tmp_path):
    records = run_main(tmp_path, "lookahead", "--quick", "--batches", "1")
    check_records(records, {"lookahead_decisions_per_s", "lookahead_gflops", "matmul_roof_gflops"}, {1})
    native = bfloat16_unsupported(torch.device("cpu")) is None  # emulated bfloat16 is skipped
    assert {(r["name"], r["precision"]) for r in records} == {
        (name, p) for name in ("lookahead_decisions_per_s", "lookahead_gflops", "matmul_roof_gflops")
        for p in (("float32", "bfloat16") if native else ("float32",))
    }
    for r in records:
        if r["name"] == "lookahead_gflops":
            assert r["flops_per_decision"] == pytest.approx(81 * (10_390_200 + 21_600))
            # one repeat: the median of the rounds' fractions is the ratio of the two medians
            assert r["roof_fraction"] == pytest.approx(r["value"] / r["roof_gflops"])
            assert r["network_gflops"] > 0
        if r["name"] == "lookahead_decisions_per_s":
            assert 0 < r["network_share"] <= 1


def test_lookahead_variants_add_the_kernels_with_compile():
    """Eager float32 and bfloat16; ``--compile`` adds both through Inductor, and the AMX kernel in
    bfloat16 on a CPU where it can run (never on CUDA)."""
    eager = [("float32", False, "eager"), ("bfloat16", False, "eager")]
    inductor = [("float32", True, "inductor"), ("bfloat16", True, "inductor")]
    amx = [("bfloat16", True, "amx")] if amx_unavailable() is None else []
    if bfloat16_unsupported(torch.device("cpu")) is None:
        assert lookahead_variants(False, torch.device("cpu")) == eager
        assert lookahead_variants(True, torch.device("cpu")) == eager + inductor + amx
    if bfloat16_unsupported(torch.device("cuda")) is None:
        assert lookahead_variants(True, torch.device("cuda")) == eager + inductor


def test_lookahead_skips_bfloat16_where_it_is_emulated(monkeypatch):
    """On a CPU without AMX or AVX512-BF16 (an AMD Zen 3: AVX2 only) bfloat16 is emulated, many times
    slower than float32, so the section measures float32 only and says why."""
    monkeypatch.setattr(runtime, "cpu_flags", lambda: frozenset({"avx2", "fma"}))
    assert lookahead_variants(True, torch.device("cpu")) == [("float32", False, "eager"),
                                                             ("float32", True, "inductor")]
    opts = options_from_args(build_parser().parse_args(["train", "--quick"]))
    assert opts.precision == opts.update_precision == "float32"  # --precision auto


@pytest.mark.usefixtures("amx_kernel")
def test_lookahead_through_the_amx_kernel():
    """The AMX variant's records name their kernel and carry the roof fraction like the others."""
    opts = options_from_args(build_parser().parse_args(["lookahead", "--quick", "--repeats", "1"]))
    records = bench_lookahead(4, "bfloat16", opts, compiled=True, kernel="amx")
    names = ["lookahead_decisions_per_s", "lookahead_gflops", "matmul_roof_gflops"]
    assert [r["name"] for r in records] == names
    assert all(r["kernel"] == "amx" and r["compiled"] and r["precision"] == "bfloat16" for r in records)
    assert records[0]["value"] > 0 and 0 < records[0]["network_share"] <= 1
    assert records[1]["roof_fraction"] == pytest.approx(records[1]["value"] / records[1]["roof_gflops"])


def test_train_config_follows_the_schedule_unless_epsilon_is_given():
    default = options_from_args(build_parser().parse_args(["train"]))
    cfg = train_config(default, num_envs=4)
    assert (cfg.algo.eps_start, cfg.algo.eps_end) == (0.5, 0.05)  # the paper's schedule
    late = options_from_args(build_parser().parse_args(["train", "--epsilon", "0.05"]))
    fixed = train_config(late, num_envs=4)
    assert (fixed.algo.eps_start, fixed.algo.eps_end) == (0.05, 0.05)
    assert not (cfg.algo.compile or cfg.policy.compile)
    compiled = train_config(options_from_args(build_parser().parse_args(["train", "--compile"])), num_envs=4)
    assert compiled.algo.compile and compiled.policy.compile  # --compile: the updates and the acting
    assert cfg.algo.updates_per_episode == Config().algo.updates_per_episode == 100  # the paper's
    quick = train_config(options_from_args(build_parser().parse_args(["train", "--quick"])), num_envs=2)
    assert quick.algo.updates_per_episode == QUICK_UPDATES_PER_EPISODE


def test_train_quick_along_the_schedule(tmp_path):
    """``train --quick --schedule 2``: the updates against their roof, then loops at ε 0.5 and 0.05 (the
    decay's ends; each point is a whole training loop, so the inner points' integration is tested on
    synthetic records below), then the whole run's rate: total steps over total acting + updating seconds
    of the paper's 50,000 episodes."""
    records = run_main(tmp_path, "train", "--quick", "--schedule", "2")
    check_records(records, {"updates_per_s", "update_gflops", "update_matmul_roof_gflops",
                            "train_env_steps_per_s", "train_run_env_steps_per_s"})
    updates, gflops, roof = (next(r for r in records if r["name"] == name)
                             for name in ("updates_per_s", "update_gflops", "update_matmul_roof_gflops"))
    assert updates["batch"] == 100 and updates["labels"] == "store" and updates["replay_size"] == 2000
    # the achieved rate is the update's FLOPs at the measured rate; its roof share sits beside it
    assert gflops["value"] == pytest.approx(gflops["flops_per_update"] * updates["value"] / 1e9)
    assert gflops["roof_gflops"] == roof["value"] and 0 < gflops["roof_fraction"]
    assert gflops["flops_per_update"] == sarl_update_flops(SARL(17), 100, gflops["entities"])[1]
    loops = [r for r in records if r["name"] == "train_env_steps_per_s"]
    assert [r["epsilon"] for r in loops] == pytest.approx([0.5, 0.05])  # the loop's own exploration rate
    for loop in loops:
        assert loop["acting_s"] > 0 and loop["updating_s"] > 0 and loop["episodes"] >= 1
        assert loop["updates_per_episode"] == QUICK_UPDATES_PER_EPISODE
        assert loop["updates"] == loop["episodes"] * loop["updates_per_episode"]
        assert loop["value"] == pytest.approx(loop["env_steps"] / (loop["acting_s"] + loop["updating_s"]))
        assert loop["steps_per_episode"] == pytest.approx(loop["env_steps"] / loop["episodes"])
        # the records carry the precision --precision auto chose here
        auto = "float32" if bfloat16_unsupported(torch.device("cpu")) else "bfloat16"
        assert loop["weights"] == "random" and loop["precision"] == loop["update_precision"] == auto
    run = next(r for r in records if r["name"] == "train_run_env_steps_per_s")
    assert run["epsilons"] == pytest.approx([0.5, 0.05]) and run["episodes"] == 50_000
    assert run["updates_per_episode"] == QUICK_UPDATES_PER_EPISODE
    hours = run["run_hours"]
    assert run["value"] == pytest.approx(sum_steps(loops) / (hours * 3600))


def sum_steps(loops: list[dict]) -> float:
    """Total env steps of 50,000 episodes: the trapezoid over the 25,000-episode decay, then ε_end."""
    per = [r["env_steps"] / r["episodes"] for r in loops]
    return 25_000 * (per[0] / 2 + sum(per[1:-1]) + per[-1] / 2) / (len(per) - 1) + 25_000 * per[-1]


def test_whole_run_record_integrates_steps_and_seconds_over_the_schedule():
    """Two points: 100 steps in 2 s per episode at ε_start, 50 steps in 1 s at ε_end. Over the
    25,000-episode decay an episode averages 75 steps in 1.5 s, after it 50 steps in 1 s: 3.125e6
    steps in 62,500 s, 50 env-steps/s, not the 66.7 of the ε_start point alone."""
    opts = options_from_args(build_parser().parse_args(["train"]))
    assert schedule_epsilons(Config(), 2) == pytest.approx([0.5, 0.05])
    assert schedule_epsilons(Config(), 5) == pytest.approx([0.5, 0.3875, 0.275, 0.1625, 0.05])
    common = dict(batch=16, precision="bfloat16", update_precision="bfloat16", compiled=True,
                  compiled_acting=True, weights="w.pt", updates_per_episode=100)
    loops = [dict(epsilon=0.5, env_steps=1000, episodes=10, acting_s=4.0, updating_s=16.0, **common),
             dict(epsilon=0.05, env_steps=500, episodes=10, acting_s=2.0, updating_s=8.0, **common)]
    run = whole_run_record(loops, Config(), opts)
    assert run["value"] == pytest.approx(50.0)
    assert run["run_hours"] == pytest.approx(62_500 / 3600)
    assert sum_steps(loops) == pytest.approx(3.125e6)
    # An inner point counts twice the ends' weight: 80 steps in 2 s at ε 0.275 (the middle) make the
    # decay's episodes average (100/2 + 80 + 50/2) / 2 = 77.5 steps in (2/2 + 2 + 1/2) / 2 = 1.75 s,
    # so 3,187,500 steps in 68,750 s: 46.36 env-steps/s, where the two ends alone give 50.
    middle = dict(epsilon=0.275, env_steps=800, episodes=10, acting_s=4.0, updating_s=16.0, **common)
    run = whole_run_record([loops[0], middle, loops[1]], Config(), opts)
    assert run["value"] == pytest.approx(3_187_500 / 68_750)
    assert run["run_hours"] == pytest.approx(68_750 / 3600)
    assert sum_steps([loops[0], middle, loops[1]]) == pytest.approx(3_187_500)


def test_schedule_needs_two_points_and_no_fixed_epsilon(capsys):
    for argv in (["train", "--schedule", "1"], ["train", "--schedule", "3", "--epsilon", "0.1"]):
        with pytest.raises(SystemExit) as err:
            main(argv)
        assert err.value.code == 2
        assert "--schedule must be >= 2 and without --epsilon" in capsys.readouterr().err


def test_epsilon_outside_0_1_is_a_clear_error(capsys):
    with pytest.raises(SystemExit) as err:
        main(["train", "--epsilon", "1.5"])
    assert err.value.code == 2
    assert "--epsilon must be in [0, 1]" in capsys.readouterr().err


@pytest.mark.slow  # ~15 s of bfloat16 updates on the paper-size network: opt-in, to keep the suite short
def test_train_from_trained_weights_in_bfloat16(tmp_path, ebcadrl_reference):
    """``--weights`` starts the loop from the authors' network (no imitation fit), ``--update-precision``
    sets the updates' autocast; both are recorded."""
    weights = str(ebcadrl_reference / "eb-cadrl_rl_model_val_state_dict.pt")
    records = run_main(tmp_path, "train", "--quick", "--update-precision", "bfloat16", "--weights", weights)
    updates = next(r for r in records if r["name"] == "updates_per_s")
    loop = next(r for r in records if r["name"] == "train_env_steps_per_s")
    assert updates["precision"] == loop["update_precision"] == "bfloat16" and loop["precision"] == "float32"
    assert loop["weights"] == weights and loop["episodes"] >= 1
    assert loop["steps_per_episode"] > 0 and loop["warmup_episodes"] >= 2


def test_append_keeps_earlier_records(tmp_path):
    out = tmp_path / "bench.json"
    out.write_text(json.dumps([{"name": "earlier"}]))
    with torch.random.fork_rng():
        assert main(["eval", "--quick", "--json", str(out), "--append"]) == 0
    records = json.loads(out.read_text())
    assert records[0] == {"name": "earlier"}
    check_records(records[1:], {"eval_env_steps_per_s"}, {2})


def test_eval_quick(tmp_path):
    records = run_main(tmp_path, "eval", "--quick")
    check_records(records, {"eval_env_steps_per_s"}, {2})
    assert records[0]["episodes"] == 2 and records[0]["env_steps"] >= 2


def test_flop_count_of_the_paper_network():
    net = SARL(17)
    # Per entity row: φ_g 17·300 + 300·200, ψ_α 200·200 (g_i half) + 200·200 + 200·1, ψ_h's first layer
    # 200·200; per joint state: ψ_α's g_m half 200·200, ψ_h's last layer 200·100 (after the weighted
    # sum) and f_v 106·300 + 300·200 + 200·200 + 200·1. Two FLOPs each.
    per_row = 2 * (17 * 300 + 300 * 200 + 3 * 200 * 200 + 200)
    per_state = 2 * (200 * 200 + 200 * 100 + 106 * 300 + 300 * 200 + 200 * 200 + 200)
    matmul, total = sarl_flops(net, states=81, entities=27)
    assert matmul == 81 * (27 * per_row + per_state) == 81 * 10_390_200
    assert total - matmul == 81 * 2 * 27 * (200 + 200)  # masked mean of g, weighted sum of ψ_h's hidden
    # Chunking changes how the rows are grouped, never how many there are.
    chunked = sarl_layer_shapes(net, states=1000, entities=27)
    assert sum(2 * r * i * o for r, i, o in chunked) == 1000 * 10_390_200


def test_update_flops_add_the_backward_products():
    net = SARL(17)
    forward, forward_total = sarl_flops(net, states=100, entities=27)
    backward = sarl_backward_shapes(net, states=100, entities=27)
    # every Linear has its weight's gradient; every one but φ_g's first layer (on the features, which
    # need no gradient) also its input's: 2·forward less that layer's product
    first = 2 * 100 * 27 * 17 * 300
    assert sum(2 * r * i * o for r, i, o in backward) == 2 * forward - first
    assert (300, 2700, 17) in backward and (2700, 300, 17) not in backward  # φ_g's first layer: weight only
    matmul, total = sarl_update_flops(net, states=100, entities=27)
    assert matmul == 3 * forward - first
    assert total - matmul == 3 * (forward_total - forward)  # the pooling products and their gradients
    # labels at sample time add the target network's forward pass on the next states
    with_target, _ = sarl_update_flops(net, states=100, entities=27, target_states=100)
    assert with_target - matmul == forward


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error on a machine without CUDA")
def test_cuda_without_cuda_is_a_clear_error(capsys):
    with pytest.raises(SystemExit) as err:
        main(["sim", "--device", "cuda"])
    assert err.value.code == 2
    assert "CUDA is not available" in capsys.readouterr().err


def test_allocator_thresholds_apply_on_glibc(monkeypatch):
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        pytest.skip("mallopt thresholds are glibc-specific")
    assert runtime.tune_allocator() is True
    monkeypatch.setenv("EBCADRL_NO_MALLOPT", "1")
    assert runtime.tune_allocator() is False


# ---------------------------------------------------------------------------------------- --budget
def test_sections_share_the_time_left_in_order():
    now = time.perf_counter()
    end = section_deadline(["train", "eval"], now + 130.0)  # train's 0.5 of the 0.65 still to come
    assert end - now == pytest.approx(100.0, abs=0.5)
    assert section_deadline(["eval"], now + 30.0) - now == pytest.approx(30.0, abs=0.5)
    assert section_deadline(["sim"], None) is None


def _spin(seconds: float) -> str:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        time.sleep(0.005)
    return "finished"


class _Outer(Exception):
    pass


class _Inner(Exception):
    pass


def test_alarms_nest_and_the_sooner_one_fires():
    with pytest.raises(_Inner), alarm(30.0, _Outer), alarm(0.05, _Inner):
        _spin(10.0)
    with pytest.raises(_Outer), alarm(0.05, _Outer), alarm(30.0, _Inner):
        _spin(10.0)
    # the outer alarm is re-armed when the inner one ends: it still fires, in time
    t0 = time.perf_counter()
    with pytest.raises(_Outer), alarm(0.3, _Outer):
        with alarm(0.05, _Inner):
            assert _spin(0.01) == "finished"
        _spin(10.0)
    assert time.perf_counter() - t0 < 5.0


def test_a_spent_budget_skips_or_stops_a_measurement_and_says_so(capsys):
    opts = options_from_args(build_parser().parse_args(["sim", "--quick"]))
    assert budgeted(opts, "sim", "without budget", lambda: _spin(0.0)) == "finished"
    spent = replace(opts, deadline=time.perf_counter() - 1.0)
    called = []
    assert budgeted(spent, "sim", "orca B=16", lambda: called.append(1)) is None and not called
    running = replace(opts, deadline=time.perf_counter() + 0.05)
    assert budgeted(running, "sim", "env.step B=1", lambda: _spin(10.0)) is None
    err = capsys.readouterr().err
    assert "skipped orca B=16: this section's share of --budget is spent" in err
    assert "stopped env.step B=1: this section's share of --budget ran out during it" in err


def test_bench_all_defaults_to_a_budget_and_a_tiny_one_skips_every_section(tmp_path, capsys):
    parse = build_parser().parse_args
    assert options_from_args(parse(["all"])).budget_s == 570.0
    assert options_from_args(parse(["all", "--quick"])).budget_s == 50.0
    assert options_from_args(parse(["sim"])).budget_s is None
    assert run_main(tmp_path, "all", "--quick", "--budget", "1e-9") == []
    err = capsys.readouterr().err
    assert all(f"[{s}] skipped" in err for s in ("sim", "lookahead", "eval"))
    assert "[train] skipped the training loop" in err


def test_a_training_loop_stopped_by_the_budget_keeps_the_updates_measured_before_it(monkeypatch, capsys):
    """The updates are measured on the first trainer before its loop starts; a loop then stopped by
    the section's budget must not take them with it (on a slow CPU it is the loop that runs out)."""
    from ebcadrl.bench import train as bench_train
    from ebcadrl.bench.budget import BudgetSpent

    def out_of_budget(*args, **kwargs):
        raise BudgetSpent

    monkeypatch.setattr(bench_train, "bench_training_loop", out_of_budget)
    opts = replace(options_from_args(build_parser().parse_args(["train", "--quick"])),
                   deadline=time.perf_counter() + 600.0)
    with torch.random.fork_rng():
        records = bench_train.run_train(opts)
    check_records(records, {"updates_per_s", "update_gflops", "update_matmul_roof_gflops"})
    assert "stopped the training loop B=" in capsys.readouterr().err
