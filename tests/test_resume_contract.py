"""The run dir's contract (``training/run_dir.py``), sweeps that survive bad jobs, the divergence guard,
and the checks that refuse typos and bad values at start."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ebcadrl.compose import load_run_config
from ebcadrl.config import CONF_DIR, MAX_SEED, check_presets, register_configs, to_objects, validate_config
from ebcadrl.runtime import resolve_device
from ebcadrl.sim.scenarios import SPLIT_OFFSETS
from ebcadrl.train import main as train_main
from ebcadrl.train import run
from ebcadrl.training.run_dir import RunDirError, prepare_run_dir, record_launch, record_run
from ebcadrl.training.trainer import TrainingDiverged
from programs import refusal as program_refusal
from programs import run_program
from test_train import REPO

register_configs()

# A few seconds per job: 4 demonstrations, 4 RL episodes, 2 validation and test episodes.
TINY = [
    "+experiment=smoke", "logger=none", "algo.il_episodes=4", "algo.il_epochs=1", "algo.episodes=4",
    "trainer.val_every_episodes=4", "trainer.val_episodes=2", "trainer.test_episodes=2",
    "trainer.eval_num_envs=2", "env.num_envs=2",
]


def compose_dcfg(*overrides: str):
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        return compose(config_name="config", overrides=list(overrides))


def train_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "ebcadrl.train", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)


def refusal(capsys, *args: str) -> str:
    """The one line ``ebcadrl.train`` refuses ``args`` with, run in this process as its console script
    runs it (the exit message is what the interpreter prints last); nothing is traced back."""
    message = program_refusal(train_main, *args)
    assert "Traceback" not in capsys.readouterr().err, message
    return message


def digests(run_dir: Path) -> dict[str, str]:
    """sha1 of every file of the run (Hydra's own job log aside, which each command appends to)."""
    return {str(p.relative_to(run_dir)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(run_dir.rglob("*")) if p.is_file() and p.name != "train.log"}


# ------------------------------------------------------------------------------------ the resume contract
def test_a_refused_command_changes_nothing_in_the_run_dir(tmp_path, capsys):
    """A resume that changes what the run computes, and a rerun without resume=true, are refused with one
    line naming each changed key and both values, before anything is written: config.yaml, .hydra/,
    the checkpoints and metrics stay byte for byte."""
    run_dir = tmp_path / "run"
    run_program(train_main, *TINY, f"hydra.run.dir={run_dir}")
    assert (run_dir / ".hydra" / "overrides.yaml").is_file() and (run_dir / "config.yaml").is_file()
    before = digests(run_dir)

    error = refusal(capsys, *TINY, f"hydra.run.dir={run_dir}", "resume=true", "model.mlp1=[64,32]",
                    "reward.collision.child=-4", "algo.lr=0.5")
    assert error.startswith("ebcadrl.train: resume=true:"), error
    for part in ("model.mlp1: recorded [32, 32], requested [64, 32]",
                 "reward.collision.child: recorded -2.0, requested -4.0",
                 "algo.lr: recorded 0.001, requested 0.5"):
        assert part in error
    assert digests(run_dir) == before

    assert "already holds a run: pass resume=true" in refusal(capsys, *TINY, f"hydra.run.dir={run_dir}")
    assert digests(run_dir) == before


def test_resume_may_change_only_how_the_run_executes(tmp_path):
    """The keys of RESUME_MUTABLE (here a run started in bfloat16 resumed with precision auto, threads,
    progress, the logger, compilation) and a longer algo.episodes may change; a shorter algo.episodes,
    the seed, the method, the env and the algo may not."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    started = compose_dcfg(*TINY, "policy.precision=bfloat16", "algo.precision=bfloat16")
    record_run(started, run_dir, None)
    resumed = compose_dcfg(*TINY, "resume=true", "policy.precision=auto", "algo.precision=auto",
                           "trainer.threads=2", "trainer.progress=true", "trainer.device=cpu", "logger=csv",
                           "logger.video=false", "algo.compile=true", "policy.compile=true",
                           "policy.kernel=inductor", "env.orca.compile=true",
                           "trainer.portable_checkpoint=true", "algo.episodes=40")
    prepare_run_dir(resumed, run_dir)  # accepted
    record_run(resumed, run_dir, None)
    assert OmegaConf.load(run_dir / "config.yaml").algo.episodes == 40
    assert OmegaConf.load(run_dir / "config.yaml").resume is False  # a switch, not part of the run
    for change, key in [("algo.episodes=8", "algo.episodes: recorded 40, requested 8"),
                        ("seed=3", "seed: recorded 0, requested 3"),
                        ("env.time_step=0.5", "env.time_step"), ("algo.momentum=0.5", "algo.momentum"),
                        ("algo.updates_per_episode=2", "algo.updates_per_episode"),
                        ("entities.child.count=[2,2]", "entities.child.count"),
                        ("trainer.num_workers=2", "trainer.num_workers")]:
        with pytest.raises(RunDirError, match=key.replace("[", r"\[")):
            prepare_run_dir(compose_dcfg(*TINY, "resume=true", "algo.episodes=40", change), run_dir)
    with pytest.raises(RunDirError, match="method: recorded 'eb_cadrl', requested 'sarl'"):
        prepare_run_dir(compose_dcfg(*TINY, "method=sarl", "resume=true", "algo.episodes=40"), run_dir)


def test_a_run_recorded_before_a_key_was_renamed_still_resumes_and_loads(tmp_path):
    """config.yaml of a run recorded with ``env.d_max`` (renamed ``env.proximity_scale``) is read with the
    new name: resume=true sees no change, evaluate/render's loader keeps its value."""
    record_run(compose_dcfg(*TINY, "env.proximity_scale=10"), tmp_path, None)
    text = (tmp_path / "config.yaml").read_text()
    assert "  proximity_scale: 10.0\n" in text
    (tmp_path / "config.yaml").write_text(text.replace("  proximity_scale: 10.0\n", "  d_max: 10.0\n"))
    assert prepare_run_dir(compose_dcfg(*TINY, "env.proximity_scale=10", "resume=true"), tmp_path) is None
    with pytest.raises(RunDirError, match="env.proximity_scale: recorded 10.0, requested None"):
        prepare_run_dir(compose_dcfg(*TINY, "resume=true"), tmp_path)
    assert load_run_config(tmp_path, []).env.proximity_scale == 10.0


def test_info_json_keeps_every_launch(tmp_path):
    """A run resumed elsewhere keeps where each launch ran (first: where it started); an info.json of the
    older single-launch form becomes the first launch, and the run's files are written atomically."""
    intel = {"cpu": "Intel(R) Xeon(R) Processor", "precision": {"algo.precision": {"chosen": "bfloat16"}}}
    (tmp_path / "info.json").write_text(json.dumps(intel))
    record_launch(tmp_path, {"cpu": "AMD EPYC", "threads": 1}, resume=True, overrides=["resume=true"])
    launches = record_launch(tmp_path, {"cpu": "AMD EPYC", "threads": 2}, resume=True)
    assert json.loads((tmp_path / "info.json").read_text()) == {"launches": launches}
    assert [launch["cpu"] for launch in launches] == ["Intel(R) Xeon(R) Processor", "AMD EPYC", "AMD EPYC"]
    assert launches[0] == intel and launches[1]["overrides"] == ["resume=true"]
    assert launches[2]["threads"] == 2 and "overrides" not in launches[2]
    assert launches[1]["resume"] is True and launches[1]["started"] <= launches[2]["started"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["info.json"]


def test_resume_of_a_missing_run_starts_one_and_says_so(tmp_path, caplog):
    """resume=true where no run is yet (a relaunched sweep's new jobs) starts a new run, with a log line;
    overwrite=true discards a run; both switches at once are refused."""
    with caplog.at_level(logging.INFO, logger="ebcadrl.training.run_dir"):
        prepare_run_dir(compose_dcfg(*TINY, "resume=true"), tmp_path / "new")
    assert "resume=true: no previous run in" in caplog.text
    old = tmp_path / "old"
    record_run(compose_dcfg(*TINY), old, None)
    (old / "metrics").mkdir()
    (old / "metrics" / "val.csv").write_text("episode\n0\n")
    (old / "notes.txt").write_text("mine")
    with pytest.raises(RunDirError, match="already holds a run"):
        prepare_run_dir(compose_dcfg(*TINY, "seed=1"), old)
    with pytest.raises(RunDirError, match="resume=true and overwrite=true"):
        prepare_run_dir(compose_dcfg(*TINY, "resume=true", "overwrite=true"), old)
    prepare_run_dir(compose_dcfg(*TINY, "overwrite=true", "seed=1"), old)
    assert sorted(p.name for p in old.iterdir()) == ["notes.txt"]  # the run's files, nothing else


# ------------------------------------------------------------------------------------------------ sweeps
@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_a_sweep_runs_past_an_invalid_job_and_fails_at_its_end(launcher, tmp_path, monkeypatch):
    """The invalid job is recorded and the others run, with either launcher. joblib (two jobs at a time,
    the project's local launcher) also logs each job to its own W&B run of the sweep's group."""
    from test_sweeps import wandb_run_groups

    extra = [] if launcher == "basic" else ["hydra/launcher=local_parallel", "hydra.launcher.n_jobs=2",
                                            "logger=wandb", "logger.video=false", "logger.log_model=false"]
    monkeypatch.setenv("WANDB_MODE", "offline")
    sweep = tmp_path / "sweep"
    proc = train_cli("-m", *TINY, *extra, "algo.lr=0.001,-1,0.002", f"hydra.sweep.dir={sweep}")
    assert proc.returncode == 1, (proc.stdout + proc.stderr)[-3000:]
    finished = sorted(p.parents[2] for p in sweep.glob("*/eval/test/metrics.json"))
    assert [p.name[:2] for p in finished] == ["0-", "2-"]  # the jobs before and after the invalid one ran
    if launcher == "joblib":
        (id_a, group_a), (id_b, group_b) = (wandb_run_groups(p) for p in finished)
        assert id_a != id_b and group_a == group_b == f"eb_cadrl-{sweep.name}"
    out = proc.stdout + proc.stderr
    assert "1 sweep job(s) failed" in out
    assert "#1 " in out and "algo.lr=-1: invalid configuration: algo.lr must be" in out
    assert "Traceback" not in out


# ---------------------------------------------------------------------------------------------- divergence
@pytest.mark.parametrize(("override", "phase"),
                         [("algo.lr=10", "algo.lr"), ("algo.il_lr=1000", "algo.il_lr")])
def test_divergence_stops_the_run_and_keeps_the_last_finite_checkpoint(override, phase, tmp_path):
    """A learning rate that passes the validator but diverges stops the run with the episode and the
    likely keys; every checkpoint left is finite."""
    cfg = to_objects(compose_dcfg(*TINY, "algo.episodes=24", override))
    with pytest.raises(TrainingDiverged, match=rf"training diverged at episode \d+ .*{phase}"):
        run(cfg, tmp_path)
    for path in (tmp_path / "checkpoints").glob("*.pt"):
        state = torch.load(path, weights_only=True)["value_network"]
        assert all(torch.isfinite(v).all() for v in state.values()), path


def test_divergence_check_reads_the_loss_once_per_round(tmp_path, monkeypatch):
    """The guard adds no host sync per update: the loss is summed on the device and read after each
    round of updates."""
    from ebcadrl.training.builders import build_trainer

    trainer = build_trainer(to_objects(compose_dcfg(*TINY, "algo.episodes=8")), tmp_path)
    trainer.imitation()
    updates, checks = [], []
    update, check = trainer._update, trainer._check_loss
    monkeypatch.setattr(trainer, "_update", lambda: (updates.append(1), update())[1])
    monkeypatch.setattr(trainer, "_check_loss", lambda: (checks.append(len(updates)), check())[1])
    trainer.reinforcement()
    assert len(updates) > len(checks) > 0
    assert all(n % 4 == 0 for n in checks)  # after whole rounds of updates_per_episode=4


# ------------------------------------------------------------------------------------------ start checks
@pytest.mark.parametrize(("override", "match"), [
    ("algo.lr=inf", "algo.lr"), ("algo.lr=-1", "algo.lr"), ("algo.lr=0", "algo.lr"),
    ("algo.il_lr=inf", "algo.il_lr"), ("algo.il_lr=nan", "algo.il_lr"),
    ("algo.momentum=nan", "algo.momentum"), ("algo.momentum=-1", r"algo.momentum must be in \[0, 1\)"),
    ("algo.momentum=1", "algo.momentum"),
    ("algo.updates_per_episode=0", "algo.updates_per_episode must be >= 1"),
    ("seed=-1", rf"seed must be in \[0, {MAX_SEED}\)"),
    (f"seed={2**40}", "seed must be in"),
    ("env.scene_seed=-1", "env.scene_seed"),
    ("env.time_step=nan", "env.time_step"), ("env.time_limit=inf", "env.time_limit"),
    ("env.danger_distance=nan", "env.danger_distance"),
    ("reward.collision.child=nan", "reward.collision.child"),
])
def test_bad_values_are_refused_at_start_with_the_key(override, match):
    with pytest.raises(ValueError, match=match):
        validate_config(to_objects(compose_dcfg("+experiment=smoke", override)))


def test_valid_seeds_keep_the_splits_disjoint():
    """Every valid seed's train and demonstration scene seeds stay below the validation offset, and the
    validation and test scene seeds of every valid env.scene_seed stay apart."""
    from ebcadrl.config import DEMO_SEED_OFFSET, MAX_SCENE_SEED
    from ebcadrl.sim.scenarios import split_seed

    assert split_seed(MAX_SEED - 1 + DEMO_SEED_OFFSET, "train") < split_seed(0, "val")
    assert split_seed(MAX_SCENE_SEED - 1, "val") < split_seed(0, "test") == SPLIT_OFFSETS["test"]
    validate_config(to_objects(compose_dcfg("+experiment=smoke", f"seed={MAX_SEED - 1}")))


@pytest.mark.parametrize("override", ["+algo.episodez=5", "+episodez=5", "+entities.child.cnt=[1,1]"])
def test_added_keys_the_schema_lacks_are_refused(override):
    key = override[1:].split("=")[0]
    with pytest.raises(ValueError, match=rf"{key}: not a config key"):
        to_objects(compose_dcfg("+experiment=smoke", override))


def test_two_method_presets_are_refused_and_a_modifier_combines():
    with pytest.raises(ValueError, match="presets cadrl, sarl each set the method"):
        check_presets(["+experiment=[cadrl,sarl]"], CONF_DIR)
    check_presets(["+experiment=[cadrl,smoke]"], CONF_DIR)
    check_presets(["+experiment=sarl"], CONF_DIR)


def test_cli_typos_fail_with_one_line(tmp_path, capsys):
    for args in (["+algo.episodez=5"], ["+experiment=[cadrl,sarl]"]):
        error = refusal(capsys, *TINY, *args, f"hydra.run.dir={tmp_path / 'x'}")
        assert error.startswith("ebcadrl.train: invalid configuration:"), error
        assert not (tmp_path / "x" / "config.yaml").exists()



# ------------------------------------------------------------------------------------- clean failures
def test_a_damaged_last_checkpoint_fails_with_the_file_and_what_to_do(tmp_path):
    """An empty or truncated last.pt stops resume=true with the file named and the way out; a stale
    temporary file of a killed atomic write is removed on start."""
    from ebcadrl.training.checkpoint import CheckpointError

    run(to_objects(compose_dcfg(*TINY)), tmp_path)
    last = tmp_path / "checkpoints" / "last.pt"
    stale = tmp_path / "checkpoints" / ".last.pt.k1ll3d.tmp"
    stale.write_bytes(b"partial")
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=r"cannot read .*last\.pt .*truncated.*overwrite=true"):
        run(to_objects(compose_dcfg(*TINY, "resume=true")), tmp_path)
    assert not stale.exists()
    last.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"last\.pt \(0 bytes\)"):
        run(to_objects(compose_dcfg(*TINY, "resume=true")), tmp_path)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error where CUDA is missing")
def test_cuda_without_cuda_is_refused_before_the_run_dir_is_touched(tmp_path, capsys):
    error = refusal(capsys, *TINY, "trainer.device=cuda", f"hydra.run.dir={tmp_path / 'run'}")
    assert "trainer.device='cuda' but CUDA is not available" in error
    assert not (tmp_path / "run" / "config.yaml").exists()
    with pytest.raises(ValueError, match="trainer.device must be auto, cpu, cuda or cuda:N"):
        resolve_device("gpu")


def test_an_output_folder_that_cannot_be_made_is_refused_naming_the_key(tmp_path, capsys):
    from ebcadrl.training.output_location import OutputLocationCheck, output_location_problem

    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    assert output_location_problem(a_file) == f"{a_file} is a file, not a folder"
    assert output_location_problem(a_file / "run" / "x") == f"{a_file} is a file, not a folder"
    assert output_location_problem(tmp_path / "new" / "run") is None and (tmp_path / "new" / "run").is_dir()
    if Path("/proc").is_dir():  # a folder nothing can be made in, even by root
        assert output_location_problem("/proc/ebcadrl/run").startswith("cannot create it")
    sweep = OmegaConf.create({"hydra": {"sweep": {"dir": str(a_file / "sweep")}}})
    with pytest.raises(SystemExit, match=r"hydra\.sweep\.dir=.*a_file is a file, not a folder; choose"):
        OutputLocationCheck().on_multirun_start(config=sweep)
    # from the command line: one line naming the key, before Hydra's job runner would trace back
    assert refusal(capsys, *TINY, f"hydra.run.dir={a_file}").startswith(f"ebcadrl: hydra.run.dir={a_file}: ")
    assert a_file.read_text() == "not a folder"


def test_a_record_cut_short_by_a_kill_is_completed_by_the_next_launch(tmp_path):
    """A launch killed between the files of ``.hydra/`` left it without ``overrides.yaml``: the next
    launch writes the missing file and keeps those of the first launch."""
    dcfg = compose_dcfg(*TINY)
    first = OmegaConf.create({"hydra": {"overrides": {"task": ["seed=0"]}}})
    record_run(dcfg, tmp_path, first)
    (tmp_path / ".hydra" / "overrides.yaml").unlink()
    hydra_record = (tmp_path / ".hydra" / "hydra.yaml").read_text()
    second = OmegaConf.create({"hydra": {"overrides": {"task": ["seed=0", "resume=true"]}}})
    record_run(dcfg, tmp_path, second)
    assert OmegaConf.load(tmp_path / ".hydra" / "overrides.yaml") == ["seed=0", "resume=true"]
    assert (tmp_path / ".hydra" / "hydra.yaml").read_text() == hydra_record
