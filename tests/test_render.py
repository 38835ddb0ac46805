"""``python -m ebcadrl.render``: episode recording, frames, snapshot PNG, GIF and MP4, what it prints and
how it refuses an output it cannot write, W&B video logging."""

from __future__ import annotations

import re

import imageio.v2 as iio
import numpy as np
import pytest
import yaml
from omegaconf import OmegaConf
from PIL import Image

from ebcadrl.render import RenderConfig, check_options, main
from ebcadrl.training.builders import make_env
from ebcadrl.training.episodes import run_episodes
from ebcadrl.training.loggers import close_logger, log_scalars, make_logger
from ebcadrl.training.policy_sources import resolve_source
from ebcadrl.training.wandb_run import log_episode_video
from ebcadrl.viz.drawing import FRAME_DPI, FRAME_SIZE_IN, SNAPSHOT_DPI, SceneDrawer, render_frames
from ebcadrl.viz.episode import episode_from_steps, record_episode
from ebcadrl.wandb_offline import offline_runs
from programs import refusal as program_refusal
from programs import run_program
from test_evaluate import TINY_OVERRIDES, make_tiny_run

ORCA = ["policy=orca", *TINY_OVERRIDES]

SHORT = ["env.time_limit=4.0", "reward.t_pref=2.0"]  # at most 16 steps: 17 frames
SHORTER = ["env.time_limit=2.0", "reward.t_pref=1.0"]  # at most 9 frames
FRAME_W, FRAME_H = (round(x * FRAME_DPI) for x in FRAME_SIZE_IN)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return make_tiny_run(tmp_path_factory.mktemp("render") / "run")


@pytest.fixture(scope="module")
def orca_episode():
    source = resolve_source({"policy": "orca"}, [*TINY_OVERRIDES, *SHORT])
    env = make_env(source.cfg, split="test", num_envs=1, action_mode="velocity")
    return record_episode(env, source.make_policy(env), 2)


def test_record_episode(orca_episode):
    ep = orca_episode
    n_entities = ep.entity_radius.shape[0]
    assert ep.scene_id == 2 and ep.outcome in ("success", "collision", "timeout")
    assert 2 <= ep.num_frames <= 17 and ep.time[0] == 0.0
    assert np.allclose(np.diff(ep.time), 0.25)
    assert ep.robot_position.shape == (ep.num_frames, 2)
    assert ep.entity_position.shape == (ep.num_frames, n_entities, 2)
    assert ep.entity_goal is not None and ep.entity_goal.shape == (n_entities, 2)
    assert ep.present.sum() == 4  # one entity of each type
    assert (ep.collided_type is not None) == (ep.outcome == "collision")
    assert ep.frame_at(0.5) == 2 and ep.frame_at(1e9) == ep.num_frames - 1


def test_render_frames_are_rgb_images(orca_episode):
    frames = render_frames(orca_episode)
    assert len(frames) == orca_episode.num_frames
    assert all(f.shape == (FRAME_H, FRAME_W, 3) and f.dtype == np.uint8 for f in frames)
    assert not np.array_equal(frames[0], frames[-1])  # things move


def test_frames_drawn_over_a_kept_background_equal_whole_redraws(orca_episode):
    """``render_frames`` draws what never moves once: every frame has the pixels of a whole redraw."""
    frames = render_frames(orca_episode, label="orca")
    drawer = SceneDrawer(orca_episode, label="orca")
    for k, frame in enumerate(frames):
        drawer.draw(k)
        assert np.array_equal(frame, drawer.to_array()), f"frame {k}"


def test_episode_from_any_row_of_a_batched_rollout():
    source = resolve_source({"policy": "orca"}, [*TINY_OVERRIDES, *SHORT])
    env = make_env(source.cfg, split="test", num_envs=2, action_mode="velocity")
    steps = []
    run_episodes(env, source.make_policy(env), 2, lambda td, active: steps.append(td.clone()), progress=False)
    ep = episode_from_steps(steps, row=1)
    assert ep.scene_id == 1 and ep.entity_goal is None
    assert ep.num_frames <= 17 and ep.outcome != "running"


def test_cli_writes_png_gif_and_mp4(tiny_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "render"
    run_program(main, f"run={tiny_run}", "seed=3", "snapshot_time=1.0", f"out={out}", *SHORTER)
    assert [p.name for p in tmp_path.iterdir()] == ["render"]  # no outputs/<date> or .hydra of Hydra's
    png, gif, mp4 = sorted(out.iterdir(), key=lambda p: ("png", "gif", "mp4").index(p.suffix[1:]))
    source = resolve_source({"run": str(tiny_run)}, SHORTER)
    env = make_env(source.cfg, split="test", num_envs=1)
    expected = record_episode(env, source.make_policy(env), 3).num_frames  # the same deterministic episode

    assert png.name == "test_scene3_t1.00.png"
    with Image.open(png) as img:
        assert img.size == (round(FRAME_SIZE_IN[0] * SNAPSHOT_DPI), round(FRAME_SIZE_IN[1] * SNAPSHOT_DPI))
    with Image.open(gif) as img:
        assert img.n_frames == expected and img.size == (FRAME_W, FRAME_H)
        assert img.info["duration"] == 250  # real time: one frame per 0.25 s step
    reader = iio.get_reader(mp4)
    try:
        frames = [frame for frame in reader]  # not list(reader): its length hint is inf
        assert reader.get_meta_data()["fps"] == 4.0
    finally:
        reader.close()
    assert len(frames) == expected and frames[0].shape == (FRAME_H, FRAME_W, 3)


def refusal(*argv: str) -> str:
    """The one line that ``ebcadrl-render`` refuses ``argv`` with (as ``ebcadrl-evaluate`` does)."""
    return program_refusal(main, *argv, prefix="ebcadrl.render: ")


def test_it_prints_a_header_then_the_outcome_then_the_files(tiny_run, tmp_path, capsys):
    run_program(main, f"run={tiny_run}", "seed=3", "format=png", "snapshot_time=0", f"out={tmp_path}",
                "device=cpu", "policy.precision=float32", *SHORTER)
    header, outcome, wrote = capsys.readouterr().out.splitlines()
    assert header == (f"eb_cadrl-run [run {tiny_run}, best.pt, episode 24] — test scene 3: method eb_cadrl; "
                      "square_crossing 11 m, 1 adult, 1 bicycle, 1 child, 1 obstacle; 0.25 s steps, 2 s "
                      "limit; cpu, 1 thread, float32")
    assert re.fullmatch(r"eb_cadrl-run: test scene 3, (success|collision \(\w+\)|timeout) after [\d.]+ s, "
                        r"\d+ frames", outcome), outcome
    assert wrote == f"  wrote {tmp_path / 'test_scene3_t0.00.png'}"


def test_an_out_that_cannot_hold_files_is_refused_before_the_episode_is_played(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert refusal(*ORCA, f"out={a_file / 'x'}") == (
        f"ebcadrl.render: out={a_file / 'x'}: {a_file} is a file, not a folder; choose another folder with "
        "out=<folder>")
    run = make_tiny_run(tmp_path / "run")
    (run / "render").write_text("")  # where a run's files go without out=
    assert refusal(f"run={run}") == (f"ebcadrl.render: out={run / 'render'}: {run / 'render'} is a file, "
                                     "not a folder; choose another folder with out=<folder>")
    assert capsys.readouterr().out == ""  # no header: refused before anything was played


@pytest.mark.parametrize(("fmt", "name"), [
    ("png", "test_scene0_t0.00.png"), ("gif", "test_scene0.gif"), ("mp4", "test_scene0.mp4"),
])
def test_a_failed_write_ends_with_one_line_after_the_outcome_is_printed(fmt, name, tmp_path, capsys):
    (tmp_path / name).mkdir()  # a folder where the file goes; out= itself is a writable folder
    assert refusal(*ORCA, *SHORTER, "seed=0", f"format={fmt}", "snapshot_time=0", f"out={tmp_path}") == (
        f"ebcadrl.render: could not write {tmp_path / name} (Is a directory); the results are printed above")
    header, outcome = capsys.readouterr().out.splitlines()
    assert header.startswith("orca [ORCA robot] — test scene 0: method orca; square_crossing 11 m")
    assert outcome.startswith("orca: test scene 0, ")


def test_a_multirun_renders_each_scene_in_one_format(tmp_path):
    run_program(main, "-m", "policy=orca", "format=png", "seed=0,1", "snapshot_time=0",
                f"out={tmp_path / 'png'}", f"hydra.sweep.dir={tmp_path / 'sweep'}", *TINY_OVERRIDES, *SHORT)
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == ["test_scene0_t0.00.png",
                                                                      "test_scene1_t0.00.png"]
    assert [p.name for p in (tmp_path / "sweep").iterdir()] == ["multirun.yaml"]  # no job dirs


@pytest.mark.parametrize(("key", "value", "message"), [
    ("format", "webm", "format=webm: expected png, gif, mp4 or all"),
    ("seed", -1, "seed=-1: must be >= 0"),
    *[("seed", seed, f"seed={seed}: must be below 4294967296 (scene ids are counted modulo 2**32")
      for seed in (2**32, 2**63, 10**20)],  # aliased, or an int64 overflow traceback before
    ("fps", 0.0, "fps=0.0: must be >= 0.001"),
    ("snapshot_time", -1.0, "snapshot_time=-1.0: must be >= 0.0"),
])
def test_bad_arguments_name_the_argument(key, value, message):
    dcfg = OmegaConf.structured(RenderConfig)
    dcfg[key] = value
    with pytest.raises(ValueError, match=re.escape(message)):
        check_options(dcfg)


def test_a_refused_argument_ends_the_command_with_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as refused:
        run_program(main, "policy=orca", f"seed={2**32}")
    assert str(refused.value.code) == ("ebcadrl.render: seed=4294967296: must be below 4294967296 (scene ids "
                                       "are counted modulo 2**32: scene k + 2**32 would be scene k)")
    assert not list(tmp_path.iterdir())


def test_cfg_job_names_the_render_keys(capsys):
    run_program(main, "--cfg", "job", "policy=orca", "seed=7", "format=png", "snapshot_time=2")
    keys = yaml.safe_load(capsys.readouterr().out)
    assert (keys["seed"], keys["format"], keys["snapshot_time"], keys["fps"]) == (7, "png", 2.0, None)
    with pytest.raises(SystemExit):
        run_program(main, "policy=orca", "episodes=3")  # an evaluate key, not a render key
    assert capsys.readouterr().err.splitlines()[0] == "Could not override 'episodes'."


def test_log_episode_video_lands_on_its_validation_step(orca_episode, tmp_path, monkeypatch):
    """A real offline W&B run: the video is logged at ``val/step``, even behind rows already logged
    (W&B drops rows logged behind its global step, as the first validation video once was)."""
    frames = render_frames(orca_episode)[:3]
    log_episode_video(None, frames, step=5)  # no logger, no-op
    log_episode_video(object(), frames, step=5)  # not W&B, no-op
    monkeypatch.setenv("WANDB_MODE", "offline")
    logger = make_logger("wandb", tmp_path, name="video", mode="offline", project="ebcadrl")
    try:
        log_scalars(logger, {"il/loss": 1.0}, step=1)
        log_scalars(logger, {"il/loss": 0.5}, step=2)  # W&B's global step is now 2
        log_episode_video(logger, frames, step=0)
        log_episode_video(logger, frames, step=7, key="val/other")
    finally:
        close_logger(logger)
    (run,) = offline_runs(tmp_path)
    assert [row["val/step"] for row in run.rows_with("val/video")] == [0]
    assert run.rows_with("val/video")[0]["val/video"]["_type"] == "video-file"
    assert [row["val/step"] for row in run.rows_with("val/other")] == [7]
    assert run.metrics["val/video"]["step_metric"] == "val/step"
