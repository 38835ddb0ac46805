"""What W&B receives, read back from the offline ``.wandb`` files (no fake logger, no network): a smoke
run's axes, summary, config, identity, media, table and model artifact; ``evaluate log=true``
re-attaching to the training run; a 2 × 2 reward-weight sweep end to end."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from ebcadrl.dashboard import (
    TEST_METRICS,
    RunKeys,
    build_views,
    flatten,
    main,
    methods_view,
    sweep_view,
    view_spec,
)
from ebcadrl.evaluate import log_key_prefix
from ebcadrl.evaluate import main as evaluate_main
from ebcadrl.training.wandb_run import hydra_metadata, run_identity, step_key, summary_op
from ebcadrl.wandb_offline import OfflineRun, offline_runs
from programs import run_program
from test_train import FAST, cli, finish

STEP_DROPPED = "less than the current step"  # W&B's warning when a row is logged behind its global step


def val_rows(run_dir: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((run_dir / "metrics" / "val.csv").open()))


def test_run_identity_from_presets_and_sweep():
    choices = {"model": "cadrl", "recipe": "fast", "hydra/launcher": "basic", "hydra/output": "default"}
    hydra = hydra_metadata(["+experiment=[cadrl,smoke]", "+recipe=fast", "seed=1"], choices)
    assert hydra["choices"] == {"experiment": ["cadrl", "smoke"], "hydra/launcher": "basic", "model": "cadrl",
                                "recipe": "fast"}
    identity = run_identity("cadrl", job_type="train", hydra=hydra, sweep="2026-01-01_00-00-00")
    assert identity.group == "cadrl-2026-01-01_00-00-00" and identity.job_type == "train"
    assert identity.tags == ["cadrl", "smoke", "recipe:fast", "sweep"]
    assert identity.notes == "+experiment=[cadrl,smoke] +recipe=fast seed=1"
    assert run_identity("cadrl", job_type="evaluate").group == "cadrl"
    assert run_identity("cadrl", job_type="train", group="mine").group == "mine"  # logger.group wins
    assert (step_key("val/WS"), summary_op("val/WS"), summary_op("val/CR"), summary_op("test/SR_lo")) == (
        "val/step", "max", "min", "none")


def check_logged_phases(run: OfflineRun) -> None:
    """Every logged key is declared against its phase's step; no row without its step."""
    for key in run.history_keys() - {k for k in run.history_keys() if k.endswith("/step")}:
        assert run.metrics.get(key, {}).get("step_metric") == step_key(key), key
        assert all(step_key(key) in row for row in run.rows_with(key)), key


def test_smoke_run_logs_axes_summary_config_media_table_and_model(tmp_path, monkeypatch):
    out = finish(cli("+experiment=smoke", "logger=wandb", "logger.mode=offline", *FAST,
                     f"hydra.run.dir={tmp_path}"), timeout=300)
    assert STEP_DROPPED not in out
    (run,) = offline_runs(tmp_path)
    check_logged_phases(run)
    assert {k.split("/")[0] for k in run.history_keys()} == {"il", "val", "train", "perf", "test"}

    # identity and config: the resolved config, the overrides and the chosen presets
    assert (run.job_type, run.group, run.name) == ("train", "eb_cadrl", f"eb_cadrl-{tmp_path.name}")
    assert run.tags == ["eb_cadrl", "smoke"] and run.notes.startswith("+experiment=smoke logger=wandb")
    assert run.config_value("hydra.choices.experiment") == "smoke"
    assert "algo.episodes=12" in run.config_value("hydra.overrides")
    assert run.config_value("algo.episodes") == 12 and run.config_value("reward.collision.child") == -2.0

    # imitation against its epochs, RL phases against RL episodes
    assert [row["il/step"] for row in run.rows_with("il/loss")] == [1, 2]  # smoke: 2 imitation epochs
    val = val_rows(tmp_path)
    assert [row["val/step"] for row in run.rows_with("val/WS")] == [int(r["episode"]) for r in val]
    # one video per validation, the first at episode 0 (the imitation start), none dropped
    videos = run.rows_with("val/video")
    assert [row["val/step"] for row in videos] == [int(r["episode"]) for r in val]
    assert all(row["val/video"]["_type"] == "video-file" for row in videos)

    # summary: best validation values, the model selection's pick, no interval bounds
    ws = [float(r["WS"]) for r in val]
    best = max(range(len(ws)), key=lambda i: (ws[i], -i))  # the first of equal maxima, as the trainer keeps
    assert run.summary["val/WS"] == {"max": pytest.approx(max(ws))}
    assert run.summary["val/CR"] == {"min": pytest.approx(min(float(r["CR"]) for r in val))}
    assert run.summary["val/SR"] == {"max": pytest.approx(max(float(r["SR"]) for r in val))}
    assert run.summary["val/best_WS"] == pytest.approx(max(ws))
    assert run.summary["val/best_episode"] == int(val[best]["episode"])
    assert not [k for k in run.summary if k.endswith(("_lo", "_hi"))]
    assert "val/WS_lo" in run.history_keys() and "test/SR_hi" in run.history_keys()

    # the test episodes as a table, the best checkpoint as a model artifact
    assert run.summary["test/episode_table"]["_type"] == "table-file"
    assert run.summary["test/episode_table"]["nrows"] == 4
    (model,) = [a for a in run.artifacts if a["type"] == "model"]
    assert model["name"] == f"model-{run.run_id}" and "best" in model["aliases"]
    assert model["files"] == ["best.pt"] and model["metadata"]["episode"] == int(val[best]["episode"])

    # evaluate log=true: logged into the same W&B run, as its evaluation (issue 21, item 9)
    monkeypatch.setenv("WANDB_MODE", "offline")
    run_program(evaluate_main, f"run={tmp_path}", "episodes=3", "progress=false", "log=true")
    runs = offline_runs(tmp_path)
    assert len(runs) == 2 and {r.run_id for r in runs} == {run.run_id}  # re-attached, no new run
    evaluation = next(r for r in runs if r.path != run.path)
    assert evaluation.group == "eb_cadrl" and evaluation.name == run.name
    # a 3-episode evaluation is not the run's test: its keys carry its folder's name (eval/test-episodes=3)
    key = log_key_prefix(tmp_path / "eval" / "test-episodes=3")
    assert key == "test-episodes_3"
    assert [row[f"{key}/step"] for row in evaluation.rows_with(f"{key}/SR")] == [int(val[best]["episode"])]
    assert evaluation.summary[f"{key}/episodes"] == 3
    assert evaluation.summary[f"{key}/episode_table"]["nrows"] == 3
    assert "test/SR" not in evaluation.summary

    # resume=true of the finished run continues into the same W&B run id
    finish(cli("+experiment=smoke", "logger=wandb", "logger.mode=offline", *FAST, "resume=true",
               f"hydra.run.dir={tmp_path}"), timeout=300)
    assert {r.run_id for r in offline_runs(tmp_path)} == {run.run_id}


def test_reward_weight_sweep_offline_end_to_end(reward_sweep):
    """Four runs in one group, distinct names, the swept values in each config, the best validation WS
    in each summary, the test table, the first validation video."""
    sweep, out = reward_sweep
    assert STEP_DROPPED not in out
    runs = offline_runs(sweep)
    assert len(runs) == 4
    assert {r.group for r in runs} == {f"eb_cadrl-{sweep.name}"}
    assert len({r.name for r in runs}) == 4 and len({r.run_id for r in runs}) == 4
    swept = {(r.config_value("reward.collision.child"), r.config_value("reward.collision.bicycle"))
             for r in runs}
    assert swept == {(-1.0, -1.0), (-1.0, -2.0), (-4.0, -1.0), (-4.0, -2.0)}
    for run in runs:
        run_dir = run.path.parents[2]
        overrides = run.config_value("hydra.overrides")
        assert f"reward.collision.child={run.config_value('reward.collision.child'):g}" in overrides
        assert "sweep" in run.tags and run.job_type == "train"
        ws = [float(r["WS"]) for r in val_rows(run_dir)]
        assert run.summary["val/best_WS"] == pytest.approx(max(ws))
        assert run.summary["test/episode_table"]["nrows"] == 2
        assert run.rows_with("val/video")[0]["val/step"] == 0
        check_logged_phases(run)


def test_log_model_false_logs_no_model_artifact(reward_sweep):
    """The shared sweep runs with ``logger.log_model=false``: its runs log their other artifacts (the test
    episode tables) but no model; by default a run logs its best checkpoint as one
    (``test_smoke_run_logs_axes_summary_config_media_table_and_model``)."""
    sweep, _ = reward_sweep
    runs = offline_runs(sweep)
    assert len(runs) == 4
    for run in runs:
        assert run.config_value("logger.log_model") is False
        types = {a["type"] for a in run.artifacts}
        assert types and "model" not in types, types


# ------------------------------------------------------------------------------------- dashboards
def panel_keys(panel) -> list[tuple[str, str]]:
    """``(where, key)`` of every key a panel reads: ``history`` (curves, media), ``summary``, ``config``."""
    where = {"SummaryMetric": "summary", "Config": "config"}
    keys: list[tuple[str, str]] = []
    for column in getattr(panel, "columns", None) or []:
        keys.append((where[type(column.metric).__name__], column.metric.name))
    for metric in [*(getattr(panel, "metrics", None) or []), getattr(panel, "metric", None)]:
        if metric:
            keys.append((where[type(metric).__name__], metric.name))
    if type(panel).__name__ == "LinePlot":
        keys += [("history", panel.x), *(("history", y) for y in panel.y)]
    keys += [("history", k) for k in getattr(panel, "media_keys", None) or []]
    return keys


def test_dashboard_views_read_only_keys_the_sweep_logs(reward_sweep, tmp_path):
    pytest.importorskip("wandb_workspaces", reason="the `dashboards` extra is not installed")
    sweep, _ = reward_sweep
    runs = offline_runs(sweep)
    views = main([str(sweep), "--entity", "someone", "--dry-run", str(tmp_path / "views")])
    written = sorted(p.name for p in (tmp_path / "views").iterdir())
    assert written == ["health.json", "methods.json", "sweep.json"]
    assert set(views) == {"sweep", "methods", "health"}
    logged = {"history": set.intersection(*(r.history_keys() for r in runs)),
              "summary": set.intersection(*(set(r.summary) for r in runs)),
              "config": set.intersection(*(set(flatten(r.config)) for r in runs))}
    kinds: dict[str, set[str]] = {}
    for name, view in views.items():
        assert (view.entity, view.project) == ("someone", "ebcadrl")
        panels = [p for section in view.sections for p in section.panels]
        kinds[name] = {type(p).__name__ for p in panels}
        for panel in panels:
            for where, key in panel_keys(panel):
                assert key in logged[where], (name, type(panel).__name__, where, key)
        filters = view_spec(view)["spec"]["section"]["runSets"][0]["filters"]["filters"]
        (group,) = [f for f in filters if f["key"] == {"section": "run", "name": "group"}]
        assert (group["op"], group["value"]) == ("IN", [f"eb_cadrl-{sweep.name}"])
    assert {"ParallelCoordinatesPlot", "RunComparer"} <= kinds["sweep"]
    parallel = views["sweep"].sections[0].panels[0]
    assert type(parallel).__name__ == "ParallelCoordinatesPlot"
    swept = [("config", "reward.collision.bicycle"), ("config", "reward.collision.child")]
    assert panel_keys(parallel) == [*swept, *(("summary", k) for k in TEST_METRICS)]
    curves = [p for s in views["methods"].sections for p in s.panels if type(p).__name__ == "LinePlot"]
    assert [(p.x, p.y, p.groupby) for p in curves] == [("val/step", [k], "config.method")
                                                       for k in ("val/SR", "val/CR", "val/WS")]
    assert views["methods"].runset_settings.groupby[0].name == "method"
    assert {"LinePlot", "MediaBrowser"} == kinds["health"]
    health_keys = {k for s in views["health"].sections for p in s.panels for _, k in panel_keys(p)}
    assert {"train/loss", "il/loss", "train/epsilon", "perf/updates_per_s", "perf/env_steps_per_s",
            "val/video"} <= health_keys


def test_dashboard_bad_input_names_what_is_missing(tmp_path):
    with pytest.raises(ValueError, match="--entity is missing"):
        build_views([tmp_path], entity=None)
    with pytest.raises(ValueError, match=f"{tmp_path}: no offline W&B runs"):
        build_views([tmp_path], entity="someone")
    pytest.importorskip("wandb_workspaces", reason="the `dashboards` extra is not installed")
    keys = RunKeys(history={"val/SR"}, summary=set(), config={"method", "reward.x"}, swept=["reward.x"],
                   groups=["g"], methods=["eb_cadrl"], project="p")
    with pytest.raises(ValueError, match="needs summary key 'test/WS'"):
        sweep_view(keys, "someone", "p")
    with pytest.raises(ValueError, match="needs summary key 'test/WS'"):
        methods_view(keys, "someone", "p")
    keys.swept = []
    with pytest.raises(ValueError, match="differ in a reward"):
        sweep_view(keys, "someone", "p")
