"""``python -m ebcadrl.evaluate``: policy sources, output files, options, argument errors, and the Hydra
app's ``--help``, ``--cfg job`` and ``-m``."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
import yaml
from omegaconf import OmegaConf

import ebcadrl.evaluate as evaluate_module
from ebcadrl.config import Config, to_objects
from ebcadrl.evaluate import (
    EvaluateConfig,
    evaluate_source,
    log_results,
    main,
    output_dir,
    run_eval_tag,
    write_results,
)
from ebcadrl.metrics import CSV_COLUMNS, read_episodes_csv
from ebcadrl.training.builders import make_value_network, resolve_precisions
from ebcadrl.training.policy_sources import config_overrides, resolve_source
from programs import refusal as program_refusal
from programs import run_program

# A scene of one entity per type, short episodes, a small SARL: every evaluation here takes < 1 s.
TINY = {"entities.adult.count": [1, 1], "entities.bicycle.count": [1, 1], "entities.child.count": [1, 1],
        "entities.obstacle.count": [1, 1], "env.time_limit": 6.0, "reward.t_pref": 3.0,
        "model.mlp1": [16, 16], "model.mlp2": [16, 8], "model.attention": [16, 16], "model.mlp3": [16, 16],
        "trainer.eval_num_envs": 4, "logger.backend": "none"}
TINY_OVERRIDES = [f"{k}={v}".replace(" ", "") for k, v in TINY.items()
                  if not k.startswith(("model.", "logger."))]  # the scenario part, as command-line overrides


def make_tiny_run(run_dir: Path, method: str = "eb_cadrl", *, seed: int = 0, **overrides) -> Path:
    """A run folder as the trainer leaves it: ``config.yaml`` and ``checkpoints/best.pt`` (random weights)."""
    dcfg = OmegaConf.structured(Config)
    for key, value in {**TINY, **overrides}.items():
        OmegaConf.update(dcfg, key, value)
    dcfg.method, dcfg.seed = method, seed
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(dcfg, run_dir / "config.yaml")
    torch.manual_seed(seed)
    net = make_value_network(to_objects(dcfg), torch.device("cpu"))
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    torch.save({"method": method, "value_network": net.state_dict(), "episode": 24},
               run_dir / "checkpoints" / "best.pt")
    return run_dir


@pytest.fixture
def tiny_run(tmp_path) -> Path:
    return make_tiny_run(tmp_path / "run")


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def evaluate(*argv: str) -> None:
    """``ebcadrl-evaluate`` with the command line ``argv``, in this process."""
    run_program(main, *argv)


def refusal(*argv: str) -> str:
    """The one line that ``ebcadrl-evaluate`` refuses ``argv`` with."""
    return program_refusal(main, *argv, prefix="ebcadrl.evaluate: ")


def hydra_refusal(capsys, *argv: str) -> str:
    """The first line of Hydra's refusal of ``argv``, before the program runs (exit status 1)."""
    with pytest.raises(SystemExit) as refused:
        evaluate(*argv)
    assert refused.value.code == 1
    return capsys.readouterr().err.splitlines()[0]


def test_run_source_writes_episodes_and_metrics(tiny_run, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    evaluate(f"run={tiny_run}", "episodes=5", "batch=2", "progress=false")
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no outputs/<date> or .hydra of Hydra's
    out = tiny_run / "eval" / "test-episodes=5"  # eval/test is the training's own test
    assert [p.name for p in (tiny_run / "eval").iterdir()] == [out.name]
    columns, rows = read_rows(out / "episodes.csv")
    assert columns == CSV_COLUMNS and len(rows) == 5
    assert [int(r["scene_id"]) for r in rows] == [0, 1, 2, 3, 4]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["episodes"] == 5
    for key in ("SR", "CR", "CR_adult", "CR_bicycle", "CR_child", "CR_obstacle", "Time", "DD_adult",
                "DD_child", "danger_time", "WS", "discounted_return"):
        assert key in metrics and f"{key}_lo" in metrics and f"{key}_hi" in metrics
    assert metrics["env_steps"] > 0 and metrics["env_steps_per_s"] > 0 and metrics["wall_s"] > 0
    info = json.loads((out / "info.json").read_text())
    assert info["source"] == "run" and info["weights"].endswith("best.pt") and info["training_episode"] == 24
    assert info["acting"] == f"{info['precision']['chosen']}, eager"  # policy.precision: auto, resolved here
    printed = capsys.readouterr().out
    for label in ("SR", "CR(A)", "CR(O)", "Time", "DD(C)", "Danger time", "WS", "env steps/s"):
        assert label in printed
    # The scenes, and so the episodes of a deterministic policy, do not depend on the batch size.
    source = resolve_source({"run": str(tiny_run)}, [])
    resolve_precisions(source.cfg, torch.device("cpu"))
    again = evaluate_source(source, split="test", episodes=5, batch=5, device=torch.device("cpu"),
                            progress=False)
    assert [(r.scene_id, r.outcome, r.steps) for r in again.records] == \
        [(r.scene_id, r.outcome, r.steps) for r in read_episodes_csv(out / "episodes.csv")]


def test_evaluation_never_overwrites_the_trainings_own_test(tmp_path):
    """A run's eval/test is its training's test: an evaluation goes to a folder named after its episodes,
    a named checkpoint and its config overrides, even one with the training's own episodes."""
    run = make_tiny_run(tmp_path / "run", **{"trainer.test_episodes": 3})
    own = run / "eval" / "test"
    own.mkdir(parents=True)
    written = {name: f'{{"{name}": 1}}' for name in ("metrics.json", "episodes.csv", "info.json")}
    for name, text in written.items():
        (own / name).write_text(text)
    ckpts = run / "checkpoints"
    torch.save(torch.load(ckpts / "best.pt", weights_only=True), ckpts / "last.pt")
    evaluate(f"run={run}", "progress=false", "episodes=3", "checkpoint=last", "entities.child.count=[2,2]")
    (folder,) = [p for p in (run / "eval").iterdir() if p != own]
    assert folder.name == "test-episodes=3,checkpoint=last,entities.child.count=_2,2_"
    info = json.loads((folder / "info.json").read_text())
    assert (info["episodes"], info["overrides"]) == (3, ["entities.child.count=[2,2]"])
    assert {name: (own / name).read_text() for name in written} == written
    for (episodes, checkpoint, overrides), folder in [
            ((2, None, []), "test-episodes=2"), ((3, None, []), "test-episodes=3"),
            ((3, "best", ["env.time_limit=5.0"]), "test-episodes=3,checkpoint=best,env.time_limit=5.0")]:
        assert run_eval_tag("test", episodes, checkpoint, overrides) == folder


def test_a_config_key_the_schema_lacks_is_refused(tiny_run):
    with pytest.raises(ValueError, match="episodez: not a config key"):
        resolve_source({"policy": "orca"}, ["+episodez=5"])
    with pytest.raises(ValueError, match="algo.episodez: not a config key"):
        resolve_source({"run": str(tiny_run)}, ["+algo.episodez=5"])
    with pytest.raises(ValueError, match="presets cadrl, sarl each set the method"):
        resolve_source({"policy": "orca"}, ["+experiment=[cadrl,sarl]"])


def test_a_misspelt_key_is_refused_by_name_and_nothing_written(tiny_run, capsys, tmp_path, monkeypatch):
    """Hydra refuses a key that is not there before the program runs, naming it in its first line, as
    in ``ebcadrl.train`` (an added ``+key`` the schema lacks: ``test_a_config_key_the_schema_lacks…``)."""
    monkeypatch.chdir(tmp_path)
    assert hydra_refusal(capsys, f"run={tiny_run}", "splt=val") == "Could not override 'splt'."
    assert [p.name for p in tmp_path.iterdir()] == ["run"] and not (tiny_run / "eval").exists()


def test_help_lists_the_keys_and_cfg_job_prints_the_evaluated_config(capsys):
    with pytest.raises(SystemExit) as done:
        evaluate("--help")
    assert done.value.code == 0
    printed = capsys.readouterr().out
    assert printed.startswith("ebcadrl.evaluate: the paper's Table-1 metrics of one policy")
    assert "policy: lookahead, orca" in printed and "experiment: cadrl," in printed
    keys = {line.split(":")[0] for line in printed.splitlines() if not line.startswith(" ")}
    assert {"run", "checkpoint", "release", "split", "episodes", "batch", "device", "out", "name", "log",
            "progress", "entities", "env"} <= keys
    evaluate("--cfg", "job", "policy=orca", "split=val", "episodes=7", "+experiment=sarl_gp",
             "entities.child.count=[3,3]", "env=circle_crossing")
    printed = yaml.safe_load(capsys.readouterr().out)
    assert (printed["split"], printed["episodes"], printed["method"]) == ("val", 7, "sarl_gp")
    assert printed["entities"]["child"]["count"] == [3, 3]
    assert printed["env"]["scenario"]["kind"] == "circle_crossing"


def test_a_multirun_evaluates_each_job_and_records_the_failed_ones(tmp_path, monkeypatch):
    """One job a split, each writing its results (here the ORCA robot's, under ``out``); a refused job is
    recorded, the others run, and the sweep ends non-zero."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "orca"
    with pytest.raises(SystemExit, match="ebcadrl.evaluate: 1 sweep job.s. failed"):
        evaluate("-m", "policy=orca", "split=val,test,train", "episodes=2", "progress=false", f"out={out}",
                 *TINY_OVERRIDES)
    assert OmegaConf.load(out / "config.yaml").method == "orca"
    assert sorted(p.name for p in (out / "eval").iterdir()) == ["test", "val"]
    for split in ("val", "test"):
        info = json.loads((out / "eval" / split / "info.json").read_text())
        assert (info["source"], info["split"], info["episodes"]) == ("orca", split, 2)
        _, rows = read_rows(out / "eval" / split / "episodes.csv")
        assert len(rows) == 2 and all(r["outcome"] in ("success", "collision", "timeout") for r in rows)
    # Hydra's record of the sweep and the failure; no job dirs
    assert sorted(p.name for p in tmp_path.iterdir()) == ["multirun", "orca"]
    (sweep,) = (tmp_path / "multirun" / "evaluate").iterdir()
    assert sorted(p.name for p in sweep.iterdir()) == ["failed_jobs", "multirun.yaml"]
    (failed,) = (sweep / "failed_jobs").iterdir()
    assert failed.read_text().startswith("#2 ") and "split=train: expected val or test" in failed.read_text()


def test_checkpoint_choice(tiny_run):
    with pytest.raises(ValueError, match="checkpoints/last.pt"):
        resolve_source({"run": str(tiny_run), "checkpoint": "last"}, [])
    (tiny_run / "checkpoints" / "best.pt").rename(tiny_run / "checkpoints" / "last.pt")
    source = resolve_source({"run": str(tiny_run)}, [])  # best.pt missing: falls back to last.pt
    assert source.weights.name == "last.pt"


def test_checkpoint_source_checks_the_method(tiny_run):
    ckpt = tiny_run / "checkpoints" / "best.pt"
    model = [f"{k}=[{','.join(map(str, v))}]" for k, v in TINY.items() if k.startswith("model.")]
    with pytest.raises(ValueError, match=r"\+experiment=eb_cadrl"):
        resolve_source({"checkpoint": str(ckpt)}, ["+experiment=sarl_gp", *model])
    source = resolve_source({"checkpoint": str(ckpt)}, ["+experiment=eb_cadrl", *model])
    assert source.kind == "checkpoint" and source.cfg.method == "eb_cadrl"
    net = source.value_network(torch.device("cpu"))
    saved = torch.load(ckpt, weights_only=True)["value_network"]
    assert all(torch.equal(net.state_dict()[k], v) for k, v in saved.items())


def test_release_checkpoint_source(ebcadrl_reference, tmp_path):
    eb = ebcadrl_reference / "eb-cadrl_rl_model_val_state_dict.pt"
    source = resolve_source({"release": str(eb)}, TINY_OVERRIDES)
    assert source.cfg.model.entity_type and source.cfg.reward.collision.child == -2.0  # EB-CADRL reward
    net = source.value_network(torch.device("cpu"))
    release = torch.load(eb, weights_only=True)
    assert torch.equal(net.state_dict()["mlp1.0.weight"], release["mlp1.0.weight"])
    assert torch.equal(net.state_dict()["mlp3.3.weight"], release["mlp3.6.weight"])
    result = evaluate_source(source, split="test", episodes=2, batch=2, device=torch.device("cpu"),
                             progress=False)
    assert len(result.records) == 2
    output_dir(source, "test", TINY_OVERRIDES, str(tmp_path / "rel"), 2)
    assert OmegaConf.load(tmp_path / "rel" / "config.yaml").method == "release_eb_cadrl"
    gp = resolve_source({"release": str(ebcadrl_reference / "sarl-gp_rl_model_val_state_dict.pt")}, [])
    assert not gp.cfg.model.entity_type and gp.cfg.method == "release_sarl_gp"
    assert gp.cfg.reward.collision.child == -0.25  # SARL-GP's uniform collision penalty


@pytest.mark.usefixtures("amx_kernel")
def test_release_network_through_the_amx_kernel(ebcadrl_reference, tmp_path, capsys):
    """``policy.compile=true`` in bfloat16 takes the AMX kernel (``policy.kernel=auto``) and says so
    in ``info.json`` and the summary; ``policy.kernel=inductor`` keeps the frozen graph (not run)."""
    eb = ebcadrl_reference / "eb-cadrl_rl_model_val_state_dict.pt"
    out = tmp_path / "amx"
    evaluate(f"release={eb}", "episodes=2", "progress=false", f"out={out}", "policy.precision=bfloat16",
             "policy.compile=true", *TINY_OVERRIDES)
    assert len(read_rows(out / "eval" / "test" / "episodes.csv")[1]) == 2
    info = json.loads((out / "eval" / "test" / "info.json").read_text())
    assert info["acting"] == "bfloat16, frozen, amx kernel"
    assert "value network bfloat16, frozen, amx kernel" in capsys.readouterr().out
    source = resolve_source({"release": str(eb)}, ["policy.precision=bfloat16", "policy.compile=true",
                                                   "policy.kernel=inductor"])
    assert source.value_network(torch.device("cpu")).kernel == "inductor"


def test_log_true_writes_to_the_runs_logger(tmp_path):
    """What ``log=true`` adds (``test_wandb`` runs the command with W&B)."""
    run = make_tiny_run(tmp_path / "run", **{"logger.backend": "csv"})
    source = resolve_source({"run": str(run)}, [])
    result = evaluate_source(source, split="test", episodes=2, batch=2, device=torch.device("cpu"),
                             progress=False)
    write_results(result, output_dir(source, "test", [], None, 2), {})
    log_results(source, result, run)
    # a 2-episode evaluation is not the run's test: it logs under its own folder's name
    assert not list(run.glob("csv/*/scalars/test/SR.csv"))
    logged = list(run.glob("csv/*/scalars/test-episodes_2/SR.csv"))
    assert len(logged) == 1 and logged[0].read_text().startswith("24,")  # at the checkpoint's episode


def test_a_bad_argument_is_refused_in_one_line_naming_it():
    assert refusal("policy=orca", "episodes=0") == "ebcadrl.evaluate: episodes=0: must be >= 1"


def test_an_unusable_out_is_refused_before_playing_and_a_failed_write_loses_no_result(
        tmp_path, capsys, monkeypatch):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert refusal("policy=orca", "episodes=2", f"out={a_file / 'x'}") == (
        f"ebcadrl.evaluate: out={a_file / 'x'}: {a_file} is a file, not a folder; choose another folder "
        "with out=<folder>")
    assert "— test, 2 episodes" not in capsys.readouterr().out  # refused before anything was played

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "out" / "episodes.csv"))

    monkeypatch.setattr(evaluate_module, "write_results", disk_full)
    message = refusal("policy=orca", "episodes=2", "progress=false", f"out={tmp_path / 'out'}")
    assert message == (f"ebcadrl.evaluate: could not write {tmp_path / 'out' / 'episodes.csv'} (No space "
                       "left on device); the results are printed above")
    printed = capsys.readouterr().out
    assert printed.startswith("orca [ORCA robot] — test, 2 episodes: method orca; square_crossing")  # header
    assert "  SR " in printed and "env steps/s" in printed  # the results, printed before the write


@pytest.mark.parametrize(("options", "message"), [
    ({}, "name exactly one policy source"),
    ({"policy": "orca", "release": "x.pt"}, "name exactly one policy source"),
    ({"release": "/nonexistent.pt"}, "release=/nonexistent.pt: no such file"),
])
def test_exactly_one_policy_source(options, message):
    with pytest.raises(ValueError, match=message):
        resolve_source(options, [])


@pytest.mark.parametrize(("argv", "first_line"), [
    (["policy=sarl"], "In 'config': Could not find 'policy/sarl'"),
    (["policy=orca", "verbose"], "Error parsing override 'verbose'"),
])
def test_what_hydra_refuses_is_named(capsys, argv, first_line):
    assert hydra_refusal(capsys, *argv) == first_line


def test_run_overrides_are_checked(tiny_run):
    with pytest.raises(ValueError, match="already fixes its method"):
        resolve_source({"run": str(tiny_run)}, ["+experiment=sarl"])
    with pytest.raises(ValueError, match="not a directory"):
        resolve_source({"run": str(tiny_run / "missing")}, [])


def test_the_evaluated_configs_overrides_are_the_others():
    argv = ["run=a", "x.y=1", "+experiment=b", "~z", "policy=orca", "policy.precision=float32", "split=val",
            "batch=3", "seed=4"]
    assert config_overrides(argv, EvaluateConfig) == ["x.y=1", "+experiment=b", "~z",
                                                      "policy.precision=float32", "seed=4"]
