"""``python -m ebcadrl.dashboard <run or sweep dirs> --entity E [--project P] [--dry-run OUT]``: saved
W&B views (workspaces) that answer the paper's questions, built from the keys the runs actually log.

Three views, each a ``wandb_workspaces`` ``Workspace`` over the runs' W&B groups:

* **reward-weight sweep**: parallel coordinates of the swept ``reward.*`` config keys against test WS,
  SR and CR per type, a run comparer and a runs table with those columns pinned;
* **method comparison**: Table 1's test metrics per method (runs grouped by ``method``, so seeds pool)
  and the validation curves (SR, CR, WS against RL episodes, ``val/step``), grouped by method;
* **training health**: the V-learning and imitation losses, ε, updates/s and env steps/s, and the
  validation videos.

The keys come from the runs' offline files (``ebcadrl.wandb_offline``), so a view never names a key no
run logs: building fails, naming the key, instead. Saving needs the network (``wandb login``) and
the runs uploaded first (``wandb sync <dir>/**/wandb/offline-run-*``); ``--dry-run OUT`` writes the
views' specs as JSON and touches no network. Needs the ``dashboards`` extra (``wandb-workspaces``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ebcadrl.config import flatten
from ebcadrl.training.wandb_run import VIDEO_KEY
from ebcadrl.wandb_offline import OfflineRun, offline_runs

TEST_METRICS = ("test/WS", "test/SR", "test/CR", "test/CR_adult", "test/CR_bicycle", "test/CR_child",
                "test/CR_obstacle")
TABLE1_METRICS = (*TEST_METRICS, "test/Time", "test/DD_adult", "test/DD_bicycle", "test/DD_child")
VAL_CURVES = ("val/SR", "val/CR", "val/WS")
HEALTH_CURVES = (("train/step", "train/loss"), ("il/step", "il/loss"), ("train/step", "train/epsilon"),
                 ("perf/step", "perf/updates_per_s"), ("perf/step", "perf/env_steps_per_s"))
SWEPT_PREFIX = "reward."
VIEW_NAMES = {"sweep": "reward-weight sweep", "methods": "method comparison", "health": "training health"}


def _workspaces():
    try:
        import wandb_workspaces.reports.v2 as wr
        import wandb_workspaces.workspaces as ws
    except ImportError as err:
        raise ValueError("the dashboards need wandb-workspaces: pip install -e '.[dashboards]'") from err
    return ws, wr


# ------------------------------------------------------------------------------------------ the runs
@dataclass
class RunKeys:
    """What a set of runs logs: ``history`` and ``summary`` keys, ``config`` keys, the ``swept``
    ``reward.*`` keys (their values differ between runs), the W&B ``groups`` and the ``methods``."""

    history: set[str]
    summary: set[str]
    config: set[str]
    swept: list[str]
    groups: list[str]
    methods: list[str]
    project: str

    @classmethod
    def of(cls, runs: Sequence[OfflineRun]) -> RunKeys:
        """The keys of ``runs`` (training runs; an evaluation re-attached to one adds its keys)."""
        configs = [flatten(r.config) for r in runs]
        swept = sorted(k for k in set().union(*configs) if k.startswith(SWEPT_PREFIX)
                       and len({json.dumps(c.get(k)) for c in configs}) > 1)
        projects = {r.project for r in runs if r.project}
        return cls(
            history=set().union(*(r.history_keys() for r in runs)),
            summary=set().union(*(r.summary for r in runs)),
            config=set().union(*configs),
            swept=swept,
            groups=sorted({r.group for r in runs if r.group}),
            methods=sorted({str(c["method"]) for c in configs if "method" in c}),
            project=projects.pop() if len(projects) == 1 else "",
        )

    def need(self, keys: Iterable[str], where: str, view: str) -> list[str]:
        """``keys``, each checked to be among the logged ``where`` (``history`` / ``summary`` /
        ``config``) keys; an error naming the first one no run logs."""
        have = getattr(self, where)
        keys = list(keys)
        for key in keys:
            if key not in have:
                raise ValueError(f"the {view} view needs {where} key {key!r}, which none of the runs logs "
                                 f"(train them with logger=wandb; the runs log {len(have)} {where} keys)")
        return keys


def _runset(ws, keys: RunKeys, *, groupby: str | None = None, pinned: Sequence[str] = ()):
    """The view's runs: the training runs of the given groups, optionally grouped by a config key."""
    filters = [ws.Metric("JobType") == "train"]
    if keys.groups:
        filters.append(ws.Metric("Group").isin(keys.groups))
    return ws.RunsetSettings(filters=filters, groupby=[ws.Config(groupby)] if groupby else [],
                             pinned_columns=list(pinned))


# ----------------------------------------------------------------------------------------- the views
def sweep_view(keys: RunKeys, entity: str, project: str):
    """(a) Parallel coordinates of the swept reward keys against test WS, SR and CR per type."""
    ws, wr = _workspaces()
    view = VIEW_NAMES["sweep"]
    if not keys.swept:
        raise ValueError(f"the {view} view needs runs that differ in a reward.* key; these runs do not "
                         "(sweep e.g. -m reward.collision.child=-1,-4)")
    swept = keys.need(keys.swept, "config", view)
    metrics = keys.need(TEST_METRICS, "summary", view)
    columns = [wr.ParallelCoordinatesPlotColumn(metric=wr.Config(k), display_name=k[len(SWEPT_PREFIX):])
               for k in swept]
    columns += [wr.ParallelCoordinatesPlotColumn(metric=wr.SummaryMetric(k), display_name=k,
                                                 inverted=k.startswith("test/CR")) for k in metrics]
    panels = [wr.ParallelCoordinatesPlot(title="reward weights → test WS, SR, CR per type", columns=columns),
              wr.RunComparer(diff_only="split")]
    panels += [wr.ScalarChart(title=k, metric=wr.SummaryMetric(k)) for k in metrics[:3]]
    pinned = [f"config:{k}" for k in swept] + [f"summary:{k}" for k in metrics]
    return ws.Workspace(entity=entity, project=project, name=view,
                        sections=[ws.Section(name="reward-weight sweep", is_open=True, panels=panels)],
                        runset_settings=_runset(ws, keys, pinned=pinned))


def methods_view(keys: RunKeys, entity: str, project: str):
    """(b) Table 1 per method (seeds grouped) and the validation curves against RL episodes."""
    ws, wr = _workspaces()
    view = VIEW_NAMES["methods"]
    keys.need(["method"], "config", view)
    table = keys.need(TABLE1_METRICS, "summary", view)
    curves = keys.need(VAL_CURVES, "history", view)
    bars = [wr.BarPlot(title=k, metrics=[wr.SummaryMetric(k)], groupby="config.method",
                       groupby_aggfunc="mean", groupby_rangefunc="stddev") for k in table]
    lines = [wr.LinePlot(title=f"{k} against RL episodes", x="val/step", y=[k], groupby="config.method",
                         groupby_aggfunc="mean", groupby_rangefunc="stddev") for k in curves]
    return ws.Workspace(
        entity=entity, project=project, name=view,
        sections=[ws.Section(name="Table 1 (test)", is_open=True, panels=bars),
                  ws.Section(name="validation curves", is_open=True, panels=lines)],
        runset_settings=_runset(ws, keys, groupby="method", pinned=[f"summary:{k}" for k in table]),
    )


def health_view(keys: RunKeys, entity: str, project: str):
    """(c) Losses, ε, updates/s, env steps/s and the validation videos."""
    ws, wr = _workspaces()
    view = VIEW_NAMES["health"]
    lines = [wr.LinePlot(title=y, x=keys.need([x], "history", view)[0], y=keys.need([y], "history", view))
             for x, y in HEALTH_CURVES]
    media = [wr.MediaBrowser(title="validation scene 0", media_keys=keys.need([VIDEO_KEY], "history", view),
                             mode="gallery", gallery_axis="step")]
    return ws.Workspace(
        entity=entity, project=project, name=view,
        sections=[ws.Section(name="training", is_open=True, panels=lines),
                  ws.Section(name="validation videos", is_open=True, panels=media)],
        runset_settings=_runset(ws, keys),
    )


BUILDERS = {"sweep": sweep_view, "methods": methods_view, "health": health_view}


def build_views(paths: Sequence[str | Path], *, entity: str | None, project: str | None = None,
                views: Sequence[str] = tuple(BUILDERS)) -> dict[str, Any]:
    """``{view: Workspace}`` for the offline W&B runs under ``paths``; ``project`` defaults to the runs'
    own. Errors name what is missing (entity, project, runs, a key)."""
    if not entity:
        raise ValueError("--entity is missing: the W&B entity (user or team) that holds the project")
    runs = [r for p in paths for r in offline_runs(p)]
    keys = RunKeys.of([r for r in runs if r.job_type == "train"] or runs)
    project = project or keys.project
    if not project:
        raise ValueError("--project is missing and the runs do not share one W&B project")
    unknown = [v for v in views if v not in BUILDERS]
    if unknown:
        raise ValueError(f"--views {unknown[0]!r}: expected some of {', '.join(BUILDERS)}")
    return {v: BUILDERS[v](keys, entity, project) for v in views}


def view_spec(workspace: Any) -> dict[str, Any]:
    """The saved view as W&B stores it (JSON-ready), built offline."""
    return workspace._to_model().model_dump(by_alias=True, exclude_none=True, mode="json")


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """The command line (see the module docstring); returns the views."""
    parser = argparse.ArgumentParser(prog="python -m ebcadrl.dashboard", description=__doc__.split("\n")[0])
    parser.add_argument("paths", nargs="+", help="run or sweep dirs holding offline W&B runs")
    parser.add_argument("--entity", default=None, help="W&B entity (user or team)")
    parser.add_argument("--project", default=None, help="W&B project (default: the runs' own)")
    parser.add_argument("--views", default=",".join(BUILDERS), help="comma-separated: sweep,methods,health")
    parser.add_argument("--dry-run", metavar="OUT", default=None,
                        help="write the views' specs to OUT/<view>.json instead of saving them (no network)")
    args = parser.parse_args(argv)
    views = build_views(args.paths, entity=args.entity, project=args.project,
                        views=[v for v in args.views.split(",") if v])
    for name, workspace in views.items():
        if args.dry_run:
            out = Path(args.dry_run)
            out.mkdir(parents=True, exist_ok=True)
            (out / f"{name}.json").write_text(json.dumps(view_spec(workspace), indent=1))
            print(f"{VIEW_NAMES[name]}: {out / f'{name}.json'}")
        else:
            workspace.save()
            print(f"{VIEW_NAMES[name]}: {workspace.url}")
    return views


def cli() -> None:
    """The console script ``ebcadrl-dashboard`` (and ``python -m ebcadrl.dashboard``): a bad argument
    exits with one line."""
    try:
        main()
    except ValueError as err:
        sys.exit(f"ebcadrl.dashboard: {err}")


if __name__ == "__main__":
    cli()
