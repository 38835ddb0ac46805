"""``python -m ebcadrl.report``: run discovery, grouping, tables and figures from fake run folders."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from PIL import Image

from ebcadrl.compose import compose_config
from ebcadrl.config import Config
from ebcadrl.metrics import EpisodeRecord, summarize, write_episodes_csv
from ebcadrl.report.build import build_report
from ebcadrl.report.cli import main
from ebcadrl.report.runs import find_runs
from ebcadrl.report.worlds import PAPER, RELEASE, run_world
from ebcadrl.sim.entities import TYPE_NAMES

REPO = Path(__file__).resolve().parents[1]
PAPER_ROWS = ["SR", "CR", "CR(A)", "CR(B)", "CR(C)", "CR(O)", "Time", "DD(A)", "DD(B)", "DD(C)"]


def fake_records(n: int, p_success: float, p_collision: float,
                 rng: np.random.Generator) -> list[EpisodeRecord]:
    """``n`` plausible episodes: outcomes, times and danger distances drawn at random."""
    records = []
    for i in range(n):
        u = rng.random()
        outcome = "success" if u < p_success else "collision" if u < p_success + p_collision else "timeout"
        danger = {t: rng.uniform(0.0, 0.3, size=rng.integers(0, 6)).astype(np.float32) for t in TYPE_NAMES}
        records.append(EpisodeRecord(
            scene_id=i, outcome=outcome,
            collided_type=str(rng.choice(TYPE_NAMES)) if outcome == "collision" else None,
            time=float(rng.uniform(20, 35)), steps=100, discounted_return=float(rng.normal(0.3, 0.1)),
            path_length=10.0, min_distance={t: float(rng.uniform(0, 2)) for t in TYPE_NAMES},
            danger_time=float(0.25 * sum(v.size for v in danger.values())),
            danger_sum={t: float(v.sum()) for t, v in danger.items()},
            danger_count={t: int(v.size) for t, v in danger.items()},
            intrusion_time=1.0, jerk=0.1, danger_values=danger,
        ))
    return records


def fake_run(path: Path, method: str, *, seed: int = 0, p_success: float = 0.6, p_collision: float = 0.2,
             train_csv: bool = False, overrides: dict | None = None, choices: tuple[str, ...] = (),
             episodes: int = 60) -> Path:
    """A finished run folder: config.yaml, metrics/val.csv, eval/test/{episodes.csv,metrics.json}.
    choices: config-group choices (``env=release``) composed into the config and, with ``overrides``,
    recorded in ``.hydra/overrides.yaml`` as training records them."""
    rng = np.random.default_rng(seed + 100 * len(method))
    dcfg = OmegaConf.structured(Config)
    dcfg.method, dcfg.seed = method, seed
    if choices:
        composed = compose_config(list(choices))
        for group in {c.partition("=")[0] for c in choices}:
            dcfg[group] = composed[group]
    for key, value in (overrides or {}).items():
        OmegaConf.update(dcfg, key, value)
    path.mkdir(parents=True)
    OmegaConf.save(dcfg, path / "config.yaml")
    if overrides is not None:
        (path / ".hydra").mkdir()
        OmegaConf.save(OmegaConf.create([f"+experiment={method}", f"seed={seed}", *choices,
                                         *(f"{k}={v}" for k, v in overrides.items())]),
                       path / ".hydra" / "overrides.yaml")
    (path / "metrics").mkdir()
    with (path / "metrics" / "val.csv").open("w", newline="") as f:
        writer = None
        for k, episode in enumerate((0, 1024, 2048, 3072)):
            summary = summarize(fake_records(20, p_success * k / 3, p_collision, rng), n_boot=50)
            writer = writer or csv.DictWriter(f, fieldnames=["episode", *summary])
            if k == 0:
                writer.writeheader()
            writer.writerow({"episode": episode, **summary})
    if train_csv:
        with (path / "metrics" / "train.csv").open("w", newline="") as f:
            f.write("episode,SR,CR,WS,discounted_return\n")
            for e in range(0, 3072, 64):
                f.write(f"{e},{p_success * e / 3072:.3f},{p_collision:.3f},0.1,{0.1 + e / 1e4:.3f}\n")
    records = fake_records(episodes, p_success, p_collision, rng)
    (path / "eval" / "test").mkdir(parents=True)
    write_episodes_csv(records, path / "eval" / "test" / "episodes.csv")
    (path / "eval" / "test" / "metrics.json").write_text(json.dumps(summarize(records, n_boot=200)))
    return path


def md_rows(text: str) -> list[list[str]]:
    """The cells of the first Markdown table in ``text``, header first, the separator line left out."""
    lines = []
    for ln in text.splitlines():
        if ln.startswith("|"):
            lines.append(ln)
        elif lines:
            break
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    return [cells[0], *cells[2:]]


def md_table(text: str) -> tuple[list[str], dict[str, list[str]]]:
    """Header cells and {row label: cells} of the first Markdown table in ``text``."""
    header, *rows = md_rows(text)
    return header, {row[0]: row[1:] for row in rows}


def test_report_on_two_methods(tmp_path):
    fake_run(tmp_path / "runs" / "a", "sarl_gp", p_success=0.5, p_collision=0.3)
    fake_run(tmp_path / "runs" / "b", "eb_cadrl", p_success=0.7, p_collision=0.1, train_csv=True)
    out = tmp_path / "report"
    report = main([str(tmp_path / "runs"), "--out", str(out)])
    assert report == out / "report.md"

    header, rows = md_table((out / "table1.md").read_text())
    assert header == ["Metric", "SARL-GP", "EB-CADRL"]  # the paper's column order
    assert set(PAPER_ROWS) <= set(rows) and all(len(cells) == 2 for cells in rows.values())
    metrics = {m: json.loads((tmp_path / "runs" / r / "eval" / "test" / "metrics.json").read_text())
               for m, r in (("SARL-GP", "a"), ("EB-CADRL", "b"))}
    best_sr = max(metrics, key=lambda m: metrics[m]["SR"])
    assert rows["SR"][header.index(best_sr) - 1].startswith("**")  # highest SR in bold
    sr = metrics["EB-CADRL"]
    assert rows["SR"][1].replace("*", "") == f"{sr['SR']:.3f} [{sr['SR_lo']:.3f}, {sr['SR_hi']:.3f}]"
    assert "larger DD" in (out / "table1.md").read_text()  # the bold direction is explained

    tex = (out / "table1.tex").read_text()
    assert r"\begin{tabular}{lcc}" in tex and r"\textbf{" in tex and "CR(O)" in tex
    with (out / "table1.csv").open() as f:
        table = list(csv.DictReader(f))
    assert {r["metric"] for r in table} >= set(PAPER_ROWS)
    assert {r["group"] for r in table} == {"SARL-GP", "EB-CADRL"}

    a_header, a_rows = md_table((out / "ablation.md").read_text())
    assert a_header[1:] == ["SR", "CR(A)", "CR(B)", "CR(C)", "CR(O)", "Reward", "Time", "Danger time"]
    assert set(a_rows) == {"SARL-GP", "EB-CADRL"}

    for stem in ("curves", "danger_distance"):
        assert (out / f"{stem}.pdf").stat().st_size > 0
        with Image.open(out / f"{stem}.png") as img:
            assert img.size[0] > 1000 and img.size[1] > 500
    assert not (out / "sweep.md").exists()  # nothing swept
    page = report.read_text()
    assert "![curves](curves.png)" in page and "metrics/train.csv" in page
    paper = "World: the paper's disc scene (`env=square_crossing entities=paper`)."  # the default
    assert all(paper in (out / f).read_text() for f in ("table1.md", "ablation.md", "report.md"))
    assert "World: the paper's disc scene (env=square" in tex


def test_seeds_are_pooled_and_sweeps_tabulated(tmp_path):
    root = tmp_path / "multirun"
    for child, seed in ((-1.0, 0), (-1.0, 1), (-4.0, 0)):
        fake_run(root / f"c{child}_s{seed}", "eb_cadrl", seed=seed, episodes=40,
                 overrides={"reward.collision.child": child})
    assert len(find_runs([root])) == 3
    report = build_report([root])
    out = root / "report"
    assert report == out / "report.md"
    header, rows = md_table((out / "table1.md").read_text())
    assert header[1:] == ["EB-CADRL (reward.collision.child=-4.0)", "EB-CADRL (reward.collision.child=-1.0)"]
    assert "Across seeds" in (out / "table1.md").read_text() and "(n=2)" in (out / "table1.md").read_text()
    assert "80 episodes, 2 seeds" in (out / "table1.md").read_text()  # the two seeds' episodes pooled

    s_header, *s_rows = md_rows((out / "sweep.md").read_text())
    assert s_header[:4] == ["Method", "reward.collision.child", "Seeds", "Episodes"]
    assert [r[:4] for r in s_rows] == [["EB-CADRL", "-4.0", "1", "40"], ["EB-CADRL", "-1.0", "2", "80"]]
    with Image.open(out / "sweep_reward.collision.child.png") as img:
        assert img.size[0] > 1000
    with (out / "sweep.csv").open() as f:
        sweep = list(csv.DictReader(f))
    assert {float(r["reward.collision.child"]) for r in sweep} == {-1.0, -4.0}
    assert all(float(r["WS_lo"]) <= float(r["WS"]) <= float(r["WS_hi"]) for r in sweep)


def test_runs_of_two_worlds_are_labelled_and_never_pooled(tmp_path):
    root = tmp_path / "runs"
    fake_run(root / "paper", "eb_cadrl", p_success=0.8, p_collision=0.1, episodes=40)  # no overrides file
    for seed in (0, 1):
        fake_run(root / f"release{seed}", "eb_cadrl", seed=seed, p_success=0.3, p_collision=0.5, episodes=30,
                 overrides={}, choices=RELEASE.choices)
    fake_run(root / "gp", "sarl_gp", episodes=20, overrides={}, choices=RELEASE.choices)
    out = tmp_path / "report"
    build_report([root], out)
    table = (out / "table1.md").read_text()
    header, rows = md_table(table)
    assert header == ["Metric", "EB-CADRL (paper world)", "SARL-GP (release world)",
                      "EB-CADRL (release world)"]  # the paper's world first, each in the paper's order
    assert "EB-CADRL (paper world): 40 episodes, 1 seed;" in table
    assert "EB-CADRL (release world): 60 episodes, 2 seeds" in table
    paper = json.loads((root / "paper" / "eval" / "test" / "metrics.json").read_text())
    assert rows["SR"][0].replace("*", "").startswith(f"{paper['SR']:.3f} [")  # nothing of the release runs
    assert "Worlds: paper world — the paper's disc scene" in table
    assert "release world — the release scene" in table and "never pooled" in table
    _, a_rows = md_table((out / "ablation.md").read_text())
    assert list(a_rows) == header[1:]
    with (out / "table1.csv").open() as f:
        assert {(r["group"], r["world"]) for r in csv.DictReader(f)} == {
            ("EB-CADRL (paper world)", "paper world"), ("EB-CADRL (release world)", "release world"),
            ("SARL-GP (release world)", "release world")}
    assert not (out / "sweep.md").exists()  # the world is no swept parameter

    build_report([root / "release0", root / "release1"], out)  # one world: no tags, its own line
    header, _ = md_table((out / "table1.md").read_text())
    assert header == ["Metric", "EB-CADRL"]
    assert ("World: the release scene (the authors' released code's world, with walls) "
            "(`env=release entities=release`).") in (out / "report.md").read_text()


def test_a_world_of_neither_preset_pair_is_named_by_its_difference():
    release = OmegaConf.to_container(compose_config(["env=release"]))  # the paper's discs in the walls
    world = run_world(release)
    assert world.name == "release world with entities.obstacle.count=[3, 3]" and world not in (PAPER, RELEASE)
    assert run_world(OmegaConf.to_container(compose_config(list(RELEASE.choices)))) == RELEASE
    assert run_world({"env": {"scenario": {"walls": {"count": 0}}}}) == PAPER  # keys it lacks: the paper's


@pytest.mark.parametrize("folder", ["runs", "reference"])
def test_the_committed_table1_runs_are_in_the_papers_world(folder):
    configs = sorted((REPO / "experiments" / "table1" / folder).rglob("config.yaml"))
    configs = [c for c in configs if c.parent.name != ".hydra"]
    assert configs
    for path in configs:
        assert run_world(OmegaConf.to_container(OmegaConf.load(path))) == PAPER, path


def test_runs_without_test_results_still_plot_validation(tmp_path):
    run = fake_run(tmp_path / "run", "cadrl")
    for f in (run / "eval" / "test").iterdir():
        f.unlink()
    out = tmp_path / "out"
    build_report([run], out)
    assert (out / "curves.png").is_file() and not (out / "danger_distance.png").exists()
    assert "No test results" in (out / "table1.md").read_text()


def test_no_runs_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no runs found"):
        build_report([tmp_path])
    with pytest.raises(ValueError, match="not a directory"):
        build_report([tmp_path / "missing"])


def test_seeds_with_metrics_only_are_averaged(tmp_path):
    runs = [fake_run(tmp_path / f"s{seed}", "sarl", seed=seed, episodes=30) for seed in (0, 1)]
    for run in runs:
        (run / "eval" / "test" / "episodes.csv").unlink()
    out = tmp_path / "out"
    build_report([tmp_path], out)
    sr = [json.loads((r / "eval" / "test" / "metrics.json").read_text())["SR"] for r in runs]
    _, rows = md_table((out / "table1.md").read_text())
    assert rows["SR"] == [f"{np.mean(sr):.3f}"]  # the mean over seeds, no pooled interval
    assert "60 episodes, 2 seeds" in (out / "table1.md").read_text()


def test_log_writes_the_tables_and_figures_to_an_offline_wandb_run(tmp_path, monkeypatch, capsys):
    from ebcadrl.wandb_offline import offline_runs

    monkeypatch.setenv("WANDB_MODE", "offline")
    fake_run(tmp_path / "runs" / "a", "sarl_gp", p_success=0.5, p_collision=0.3)
    fake_run(tmp_path / "runs" / "b", "eb_cadrl", p_success=0.7, p_collision=0.1)
    out = tmp_path / "report"
    main([str(tmp_path / "runs"), "--out", str(out), "--log"])
    (run,) = offline_runs(out)
    assert run.job_type == "report" and run.name == "report-report" and "report" in run.tags
    logged = {k for row in run.history for k in row}
    assert {"report/table1", "report/ablation", "report/curves", "report/danger_distance"} <= logged
    table = next(row["report/table1"] for row in run.history if "report/table1" in row)
    with (out / "table1.csv").open() as f:
        rows = list(csv.reader(f))
    assert table["_type"] == "table-file"
    assert (table["ncols"], table["nrows"]) == (len(rows[0]), len(rows) - 1)
    assert f"upload with: wandb sync {run.path.parent}" in capsys.readouterr().out
