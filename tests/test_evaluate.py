"""``python -m ebcadrl.evaluate``: policy sources, output files, options and argument errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from ebcadrl.arguments import split_arguments
from ebcadrl.config import Config, to_objects
from ebcadrl.evaluate import main
from ebcadrl.metrics import CSV_COLUMNS, read_episodes_csv
from ebcadrl.training.builders import make_value_network
from ebcadrl.training.policy_sources import resolve_source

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


def test_run_source_writes_episodes_and_metrics(tiny_run, capsys):
    result = main([f"run={tiny_run}", "episodes=5", "batch=2", "progress=false"])
    out = tiny_run / "eval" / "test-episodes=5"  # eval/test is the training's own test
    assert result.out_dir == out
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
    again = main([f"run={tiny_run}", "episodes=5", "batch=5", "progress=false",
                  f"out={tiny_run.parent / 'b5'}"])
    assert [(r.scene_id, r.outcome, r.steps) for r in again.records] == \
        [(r.scene_id, r.outcome, r.steps) for r in read_episodes_csv(out / "episodes.csv")]


def test_scenario_overrides_get_their_own_folder(tiny_run):
    main([f"run={tiny_run}", "split=val", "episodes=2", "progress=false", "entities.child.count=[2,2]"])
    folders = sorted(p.name for p in (tiny_run / "eval").iterdir())
    assert folders == ["val-episodes=2,entities.child.count=_2,2_"]
    _, rows = read_rows(tiny_run / "eval" / folders[0] / "episodes.csv")
    assert len(rows) == 2


def test_evaluation_never_overwrites_the_trainings_own_test(tmp_path):
    """A run's eval/test is its training's test: an evaluation goes to a folder named after its episodes,
    a named checkpoint and its overrides, even one with the training's own episodes and checkpoint."""
    run = make_tiny_run(tmp_path / "run", **{"trainer.test_episodes": 3})
    own = run / "eval" / "test"
    own.mkdir(parents=True)
    written = {name: f'{{"{name}": 1}}' for name in ("metrics.json", "episodes.csv", "info.json")}
    for name, text in written.items():
        (own / name).write_text(text)
    ckpts = run / "checkpoints"
    torch.save(torch.load(ckpts / "best.pt", weights_only=True), ckpts / "last.pt")
    for argv, folder in [(["episodes=2"], "test-episodes=2"),
                         (["episodes=3"], "test-episodes=3"),
                         (["episodes=3", "checkpoint=last"], "test-episodes=3,checkpoint=last"),
                         (["episodes=3", "env.time_limit=5.0"], "test-episodes=3,env.time_limit=5.0")]:
        result = main([f"run={run}", "progress=false", *argv])
        assert result.out_dir == run / "eval" / folder
        assert json.loads((result.out_dir / "metrics.json").read_text())["episodes"] == int(argv[0][9:])
    assert {name: (own / name).read_text() for name in written} == written


def test_a_config_key_the_schema_lacks_is_refused(tiny_run):
    with pytest.raises(ValueError, match="episodez: not a config key"):
        main(["policy=orca", "+episodez=5"])
    with pytest.raises(ValueError, match="algo.episodez: not a config key"):
        main([f"run={tiny_run}", "+algo.episodez=5"])
    with pytest.raises(ValueError, match="presets cadrl, sarl each set the method"):
        main(["policy=orca", "+experiment=[cadrl,sarl]"])


def test_checkpoint_choice(tiny_run):
    with pytest.raises(ValueError, match="checkpoints/last.pt"):
        main([f"run={tiny_run}", "checkpoint=last", "episodes=1"])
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


def test_orca_robot_source(tmp_path):
    out = tmp_path / "orca"
    result = main(["policy=orca", "episodes=3", "progress=false", f"out={out}", *TINY_OVERRIDES])
    assert OmegaConf.load(out / "config.yaml").method == "orca"
    _, rows = read_rows(out / "eval" / "test" / "episodes.csv")
    assert len(rows) == 3 and len(result.records) == 3
    assert all(r["outcome"] in ("success", "collision", "timeout") for r in rows)


def test_release_checkpoint_source(ebcadrl_reference, tmp_path):
    eb = ebcadrl_reference / "eb-cadrl_rl_model_val_state_dict.pt"
    result = main([f"release={eb}", "episodes=2", "progress=false", f"out={tmp_path / 'rel'}",
                   *TINY_OVERRIDES])
    assert len(result.records) == 2
    assert OmegaConf.load(tmp_path / "rel" / "config.yaml").method == "release_eb_cadrl"
    source = resolve_source({"release": str(eb)}, [])
    assert source.cfg.model.entity_type and source.cfg.reward.collision.child == -2.0  # EB-CADRL reward
    net = source.value_network(torch.device("cpu"))
    release = torch.load(eb, weights_only=True)
    assert torch.equal(net.state_dict()["mlp1.0.weight"], release["mlp1.0.weight"])
    assert torch.equal(net.state_dict()["mlp3.3.weight"], release["mlp3.6.weight"])
    gp = resolve_source({"release": str(ebcadrl_reference / "sarl-gp_rl_model_val_state_dict.pt")}, [])
    assert not gp.cfg.model.entity_type and gp.cfg.method == "release_sarl_gp"
    assert gp.cfg.reward.collision.child == -0.25  # SARL-GP's uniform collision penalty


@pytest.mark.usefixtures("amx_kernel")
def test_release_network_through_the_amx_kernel(ebcadrl_reference, tmp_path, capsys):
    """``policy.compile=true`` in bfloat16 takes the AMX kernel (``policy.kernel=auto``) and says so
    in ``info.json`` and the summary; ``policy.kernel=inductor`` keeps the frozen graph (not run)."""
    eb = ebcadrl_reference / "eb-cadrl_rl_model_val_state_dict.pt"
    out = tmp_path / "amx"
    result = main([f"release={eb}", "episodes=2", "progress=false", f"out={out}",
                   "policy.precision=bfloat16", "policy.compile=true", *TINY_OVERRIDES])
    assert len(result.records) == 2 and result.acting == "bfloat16, frozen, amx kernel"
    assert json.loads((out / "eval" / "test" / "info.json").read_text())["acting"] == result.acting
    assert "value network bfloat16, frozen, amx kernel" in capsys.readouterr().out
    source = resolve_source({"release": str(eb)}, ["policy.precision=bfloat16", "policy.compile=true",
                                                   "policy.kernel=inductor"])
    assert source.value_network(torch.device("cpu")).kernel == "inductor"


def test_log_true_writes_to_the_runs_logger(tmp_path):
    run = make_tiny_run(tmp_path / "run", **{"logger.backend": "csv"})
    main([f"run={run}", "episodes=2", "progress=false", "log=true"])
    # a 2-episode evaluation is not the run's test: it logs under its own folder's name
    assert not list(run.glob("csv/*/scalars/test/SR.csv"))
    logged = list(run.glob("csv/*/scalars/test-episodes_2/SR.csv"))
    assert len(logged) == 1 and logged[0].read_text().startswith("24,")  # at the checkpoint's episode


@pytest.mark.parametrize(("argv", "message"), [
    (["episodes=2"], "exactly one policy source"),
    (["policy=orca", "release=x.pt"], "exactly one policy source"),
    (["policy=sarl"], "policy=sarl"),
    (["policy=orca", "split=train"], "split=train"),
    (["policy=orca", "episodes=0"], "episodes=0"),
    (["policy=orca", "batch=two"], "batch='two'"),
    (["policy=orca", "verbose"], "argument 'verbose'"),
    (["release=/nonexistent.pt"], "release=/nonexistent.pt"),
])
def test_bad_arguments_name_the_argument(argv, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("+", r"\+")):
        main(argv)


def test_run_overrides_are_checked(tiny_run):
    with pytest.raises(ValueError, match="entities.kid.count"):
        main([f"run={tiny_run}", "entities.kid.count=[1,1]"])
    with pytest.raises(ValueError, match="already fixes its method"):
        main([f"run={tiny_run}", "+experiment=sarl"])
    with pytest.raises(ValueError, match="not a directory"):
        main([f"run={tiny_run / 'missing'}"])


def test_split_arguments():
    argv = ["run=a", "x.y=1", "+experiment=b", "~z"]
    options, overrides = split_arguments(argv, {"run": None, "split": "test"})
    assert options == {"run": "a", "split": "test"} and overrides == ["x.y=1", "+experiment=b", "~z"]
