"""``python -m ebcadrl.report <run dirs | multirun dir> [--out DIR]``: the paper's tables and figures.

A *run* is a folder with ``config.yaml`` and ``eval/test/metrics.json`` and/or ``metrics/val.csv`` (what
``ebcadrl.train`` and ``ebcadrl.evaluate`` write); other folders given are searched recursively. Runs are
grouped by ``method`` (from ``config.yaml``) and, within a method, by the swept parameters (read from
``.hydra/overrides.yaml`` when every run of the method has one, else by diffing the configs; ``seed``
is never a swept parameter). The runs of one group are seeds: their per-episode test records are
pooled for the tables and intervals, and the spread across seeds is reported beside them.

Written to ``--out`` (default ``<dir>/report`` for one folder, else ``outputs/report``):

* ``table1.{md,tex,csv}`` — the paper's Table 1 (WS, SR, CR, CR(A/B/C/O), Time, DD(A/B/C)), one column
  per group, the best value of each row in bold;
* ``ablation.{md,tex,csv}`` — the ablation table (SR, CR(A/B/C/O), Reward, Time, Danger time);
* ``sweep.{md,csv}`` and ``sweep_<parameter>.{png,pdf}`` — when runs differ in overrides;
* ``curves.{png,pdf}`` — Figure 2: CR, SR, reward and WS against training episodes (validation from
  ``metrics/val.csv``; training from ``metrics/train.csv``, else the CSV logger's ``csv/*/scalars/train``);
* ``danger_distance.{png,pdf}`` — Figure 4: per-type density histograms of the test danger distances;
* ``report.md`` — everything above on one page.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from ebcadrl.metrics import EpisodeRecord, danger_distance_values, read_episodes_csv, summarize


# --------------------------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class Metric:
    """A summary key as tables show it. better: ``max`` / ``min`` (which value is bold) or None."""

    key: str
    label: str
    better: str | None
    digits: int
    unit: str = ""


WS = Metric("WS", "WS", "max", 3)
SR = Metric("SR", "SR", "max", 3)
CR = Metric("CR", "CR", "min", 3)
CR_TYPES = tuple(Metric(f"CR_{t}", f"CR({t[0].upper()})", "min", 3)
                 for t in ("adult", "bicycle", "child", "obstacle"))
TIME = Metric("Time", "Time", "min", 2, "s")
DD_TYPES = tuple(Metric(f"DD_{t}", f"DD({t[0].upper()})", "max", 3, "m")
                 for t in ("adult", "bicycle", "child"))
REWARD = Metric("discounted_return", "Reward", "max", 3)
DANGER_TIME = Metric("danger_time", "Danger time", "min", 3, "s")
TIMEOUT = Metric("timeout_rate", "Timeout", None, 3)

TABLE1_METRICS = (WS, SR, CR, *CR_TYPES, TIME, *DD_TYPES)
ABLATION_METRICS = (SR, *CR_TYPES, REWARD, TIME, DANGER_TIME)
SWEEP_METRICS = (WS, SR, CR, CR_TYPES[2], TIME, DANGER_TIME)
EVAL_PRINT_METRICS = (*TABLE1_METRICS, DANGER_TIME, REWARD, TIMEOUT)

DISPLAY_NAMES = {
    "sarl": "SARL", "cadrl": "CADRL", "lstm_rl": "LSTM-RL", "sarl_gp": "SARL-GP", "eb_cadrl": "EB-CADRL",
    "eb_cadrl_no_type": "EB-CADRL (no type)", "orca": "ORCA",
    "release_eb_cadrl": "EB-CADRL (release)", "release_sarl_gp": "SARL-GP (release)",
}
METHOD_ORDER = tuple(DISPLAY_NAMES)
# Config keys that never make two runs different experiments.
IGNORED_KEYS = ("seed", "resume", "logger.", "trainer.device", "trainer.threads", "trainer.num_workers",
                "trainer.progress", "trainer.eval_num_envs", "model.init_from", "hydra.", "experiment")

BOLD_NOTE = (
    "Bold: the best value of a row among the columns — highest for WS and SR; lowest for CR, CR(·) and "
    "Time; highest for DD(·): the danger distance is the mean robot–entity surface distance over steps "
    "closer than the danger threshold (0.3 m), so a larger DD means the robot keeps farther away when it "
    "does come close (safer), the paper's convention."
)
INTERVAL_NOTE = (
    "Brackets: 95% intervals — Wilson for rates, percentile bootstrap over episodes for the means — of "
    "the test episodes of all seeds pooled. Time: s, mean over successful episodes; DD: m; Danger time: "
    "s per episode with d_min < 0.3 m; Reward: mean discounted return (each method has its own reward "
    "function, so compare it within a method only)."
)


def format_value(x: float | None, digits: int) -> str:
    """``x`` with ``digits`` decimals; ``NaN`` for a missing or undefined value."""
    if x is None or not math.isfinite(float(x)):
        return "NaN"
    return f"{float(x):.{digits}f}"


def method_label(method: str) -> str:
    """The paper's name of a method (``eb_cadrl`` → ``EB-CADRL``)."""
    return DISPLAY_NAMES.get(method, method)


# ------------------------------------------------------------------------------------------------ runs
@dataclass
class Run:
    """What one run folder holds. val: ``metrics/val.csv`` columns (``episode`` + summary keys);
    train: per metric key (episodes, values) of the training history; overrides: ``.hydra/overrides.yaml``."""

    path: Path
    config: dict[str, Any]
    test: dict[str, float] | None
    records: list[EpisodeRecord] | None
    val: dict[str, np.ndarray]
    train: dict[str, tuple[np.ndarray, np.ndarray]]
    train_source: str | None
    overrides: list[str] | None

    @property
    def method(self) -> str:
        return str(self.config.get("method", "unknown"))

    @property
    def seed(self) -> Any:
        return self.config.get("seed")


def is_run_dir(path: Path) -> bool:
    """A folder with ``config.yaml`` and test metrics or a validation history."""
    return (path / "config.yaml").is_file() and (
        (path / "eval" / "test" / "metrics.json").is_file() or (path / "metrics" / "val.csv").is_file()
    )


def find_runs(paths: Iterable[str | Path]) -> list[Path]:
    """Every run folder given or below a given folder (a run's own subfolders are not searched)."""
    found: list[Path] = []
    for p in map(Path, paths):
        if not p.is_dir():
            raise ValueError(f"{p}: not a directory")
        if is_run_dir(p):
            found.append(p)
            continue
        below = sorted(d for d in p.rglob("config.yaml") if is_run_dir(d.parent))
        # rglob also descends into runs; keep the outermost run of nested ones.
        runs = [d.parent for d in below]
        found += [r for r in runs if not any(o != r and o in r.parents for o in runs)]
    unique = list(dict.fromkeys(p.resolve() for p in found))
    if not unique:
        raise ValueError(
            f"no runs found under {', '.join(map(str, paths))} (a run folder has config.yaml and "
            "eval/test/metrics.json or metrics/val.csv)"
        )
    return unique


def _read_table_csv(path: Path) -> dict[str, np.ndarray]:
    """A CSV with a header as float columns (unparsable cells → NaN)."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}

    def num(x: str | None) -> float:
        try:
            return float(x) if x not in (None, "") else math.nan
        except ValueError:
            return math.nan

    return {k: np.array([num(r.get(k)) for r in rows]) for k in rows[0]}


def read_training_history(run_dir: Path) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], str | None]:
    """Training curves of a run: ``metrics/train.csv`` (columns ``episode`` + metric keys, optionally
    prefixed ``train/``), else the TorchRL CSV logger's ``csv/<name>/scalars/train/<key>.csv``
    (``step,value`` lines). Returns {key: (episodes, values)} and the source's name (None: no data)."""
    path = run_dir / "metrics" / "train.csv"
    if path.is_file():
        cols = _read_table_csv(path)
        x = cols.get("episode", cols.get("step"))
        if x is not None:
            out = {k.removeprefix("train/"): (x, v) for k, v in cols.items() if k not in ("episode", "step")}
            return out, "metrics/train.csv"
    out = {}
    for f in sorted(run_dir.glob("csv/*/scalars/train/*.csv")):
        data = np.loadtxt(f, delimiter=",", ndmin=2)
        if data.size:
            out[f.stem] = (data[:, 0], data[:, 1])
    return (out, "csv logger") if out else ({}, None)


def load_run(path: Path) -> Run:
    """Read everything the report uses from one run folder."""
    config = OmegaConf.to_container(OmegaConf.load(path / "config.yaml"), resolve=False)
    if not isinstance(config, dict):
        raise ValueError(f"{path}/config.yaml is not a mapping")
    test_dir = path / "eval" / "test"
    metrics, episodes = test_dir / "metrics.json", test_dir / "episodes.csv"
    val_csv = path / "metrics" / "val.csv"
    test = json.loads(metrics.read_text()) if metrics.is_file() else None
    records = read_episodes_csv(episodes) if episodes.is_file() else None
    val = _read_table_csv(val_csv) if val_csv.is_file() else {}
    train, train_source = read_training_history(path)
    ov_path = path / ".hydra" / "overrides.yaml"
    overrides = [str(o) for o in OmegaConf.load(ov_path)] if ov_path.is_file() else None
    return Run(path, config, test, records, val, train, train_source, overrides)


# ---------------------------------------------------------------------------------------------- groups
def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys → leaf values (lists become tuples, so values compare and hash)."""
    out: dict[str, Any] = {}
    for k, v in config.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{key}."))
        else:
            out[key] = tuple(v) if isinstance(v, list) else v
    return out


def _ignored(key: str) -> bool:
    return any(key == k or (k.endswith(".") and key.startswith(k)) for k in IGNORED_KEYS)


def _override_items(overrides: Sequence[str]) -> dict[str, str]:
    items = {}
    for o in overrides:
        key, sep, value = o.lstrip("+~").partition("=")
        if sep and not _ignored(key):
            items[key] = value
    return items


def swept_parameters(runs: Sequence[Run]) -> dict[Path, dict[str, Any]]:
    """Per run, the parameters its method's runs were swept over (key → value), seeds excluded.

    Keys come from ``.hydra/overrides.yaml`` when every run of the method has one, else from the
    configs that differ; values are the resolved config values where the key is a config leaf."""
    out: dict[Path, dict[str, Any]] = {r.path: {} for r in runs}
    by_method: dict[str, list[Run]] = {}
    for r in runs:
        by_method.setdefault(r.method, []).append(r)
    for group in by_method.values():
        flat = [flatten(r.config) for r in group]
        if all(r.overrides is not None for r in group):
            items = [_override_items(r.overrides or []) for r in group]
            keys = sorted(set().union(*items))
            values = [{k: f.get(k, i.get(k)) for k in keys} for f, i in zip(flat, items, strict=True)]
        else:
            keys = sorted(k for k in set().union(*flat) if not _ignored(k))
            values = [{k: f.get(k) for k in keys} for f in flat]
        varying = [k for k in keys if len({repr(v[k]) for v in values}) > 1]
        for r, v in zip(group, values, strict=True):
            out[r.path] = {k: v[k] for k in varying}
    return out


@dataclass
class Group:
    """The runs (seeds) of one method at one setting of the swept parameters.

    pooled: summary of all seeds' test episodes together (intervals included), None without test data.
    per_seed: each run's test summary. danger: pooled test danger distances per type name (m)."""

    method: str
    params: dict[str, Any]
    runs: list[Run]
    pooled: dict[str, float] | None = None
    per_seed: list[dict[str, float]] = field(default_factory=list)
    danger: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def label(self) -> str:
        if not self.params:
            return method_label(self.method)
        return f"{method_label(self.method)} ({', '.join(f'{k}={_show(v)}' for k, v in self.params.items())})"

    @property
    def episodes(self) -> int:
        return int(self.pooled["episodes"]) if self.pooled else 0

    def seed_stats(self, key: str) -> tuple[float, float, int]:
        """Mean and sample s.d. of ``key`` across seeds, and the number of seeds with a value."""
        vals = np.array([s[key] for s in self.per_seed if key in s and math.isfinite(s[key])], dtype=float)
        if vals.size == 0:
            return math.nan, math.nan, 0
        return float(vals.mean()), float(vals.std(ddof=1)) if vals.size > 1 else math.nan, int(vals.size)


def _show(v: Any) -> str:
    return "[" + ",".join(map(str, v)) + "]" if isinstance(v, tuple) else str(v)


def _ws_weights(config: Mapping[str, Any]) -> dict[str, float] | None:
    ws = config.get("trainer", {}).get("ws")
    return {k: float(v) for k, v in ws.items()} if isinstance(ws, Mapping) else None


def pool(group: Group) -> Group:
    """Fill in ``pooled``, ``per_seed`` and ``danger`` from the group's runs."""
    runs = [r for r in group.runs if r.test is not None or r.records is not None]
    weights = _ws_weights(group.runs[0].config)
    group.per_seed = [r.test if r.test is not None else summarize(r.records or [], weights) for r in runs]
    if not runs:
        return group
    if all(r.records is not None for r in runs):
        records = [rec for r in runs for rec in (r.records or [])]
        group.pooled = group.per_seed[0] if len(runs) == 1 else summarize(records, weights)
        group.danger = danger_distance_values(records)
    elif len(runs) == 1:
        group.pooled = group.per_seed[0]
    else:  # metrics.json only: the mean over seeds; pooled intervals unknown
        keys = set().union(*group.per_seed)
        with warnings.catch_warnings():  # a metric undefined in every seed stays NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            group.pooled = {k: (float(np.nanmean([s.get(k, math.nan) for s in group.per_seed]))
                                if not k.endswith(("_lo", "_hi")) else math.nan) for k in keys}
        group.pooled["episodes"] = float(sum(s.get("episodes", 0) for s in group.per_seed))
    return group


def _order(method: str) -> tuple[int, str]:
    return (METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER), method)


def _sort_value(v: Any) -> tuple[int, Any]:
    return (0, v) if isinstance(v, (int, float)) and not isinstance(v, bool) else (1, str(v))


def make_groups(runs: Sequence[Run]) -> list[Group]:
    """Runs grouped by method and swept parameters, in the paper's method order."""
    params = swept_parameters(runs)
    groups: dict[tuple, Group] = {}
    for r in runs:
        key = (r.method, tuple((k, repr(v)) for k, v in sorted(params[r.path].items())))
        groups.setdefault(key, Group(r.method, params[r.path], [])).runs.append(r)
    ordered = sorted(groups.values(), key=lambda g: (_order(g.method),
                                                     [_sort_value(v) for _, v in sorted(g.params.items())]))
    return [pool(g) for g in ordered]


# ---------------------------------------------------------------------------------------------- tables
def _best(groups: Sequence[Group], metric: Metric) -> str | None:
    """The formatted best value of ``metric`` among ``groups`` (None: fewer than two defined values)."""
    vals = [g.pooled.get(metric.key, math.nan) for g in groups if g.pooled]
    vals = [v for v in vals if math.isfinite(v)]
    if metric.better is None or len(vals) < 2:
        return None
    return format_value(max(vals) if metric.better == "max" else min(vals), metric.digits)


def _cell(group: Group, metric: Metric, best: str | None, style: str) -> str:
    s = group.pooled or {}
    value = format_value(s.get(metric.key), metric.digits)
    lo, hi = s.get(f"{metric.key}_lo", math.nan), s.get(f"{metric.key}_hi", math.nan)
    bold = best is not None and value == best
    interval = (f"[{format_value(lo, metric.digits)}, {format_value(hi, metric.digits)}]"
                if math.isfinite(lo) and math.isfinite(hi) else "")
    if style == "md":
        return (f"**{value}**" if bold else value) + (f" {interval}" if interval else "")
    return (f"\\textbf{{{value}}}" if bold else value) + (f" {{\\scriptsize {interval}}}" if interval else "")


def _seed_cell(group: Group, metric: Metric) -> str:
    mean, sd, n = group.seed_stats(metric.key)
    if n < 2:
        return format_value(mean, metric.digits) if n else "NaN"
    return f"{format_value(mean, metric.digits)} ± {format_value(sd, metric.digits)} (n={n})"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join([":---"] + [":---:"] * (len(header) - 1)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _tex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                 ("±", r"$\pm$"), ("·", r"$\cdot$"), ("—", "---"), ("–", "--")):
        text = text.replace(a, b)
    return text


def _tex_table(header: Sequence[str], rows: Sequence[Sequence[str]], caption: str, label: str) -> str:
    lines = [
        r"\begin{table*}[t]", r"\centering", r"\setlength{\tabcolsep}{4pt}",
        rf"\caption{{{_tex_escape(caption)}}}", rf"\label{{{label}}}",
        r"\begin{tabular}{l" + "c" * (len(header) - 1) + "}", r"\hline",
        " & ".join(_tex_escape(h) for h in header) + r" \\", r"\hline",
    ]
    lines += [" & ".join(r) + r" \\" for r in rows]
    lines += [r"\hline", r"\end{tabular}", r"\end{table*}"]
    return "\n".join(lines) + "\n"


def _episodes_note(groups: Sequence[Group]) -> str:
    parts = [f"{g.label}: {g.episodes} episodes, {len(g.per_seed)} seed{'s' * (len(g.per_seed) != 1)}"
             for g in groups]
    return "Test data — " + "; ".join(parts) + "."


def _csv_rows(table: str, groups: Sequence[Group], metrics: Sequence[Metric]) -> list[dict[str, Any]]:
    rows = []
    for m in metrics:
        best = _best(groups, m)
        for g in groups:
            s = g.pooled or {}
            mean, sd, n = g.seed_stats(m.key)
            rows.append({
                "table": table, "group": g.label, "method": g.method,
                "params": json.dumps(g.params, default=str), "metric": m.label, "key": m.key, "unit": m.unit,
                "value": s.get(m.key, math.nan),
                "lo": s.get(f"{m.key}_lo", math.nan), "hi": s.get(f"{m.key}_hi", math.nan),
                "best": best is not None and format_value(s.get(m.key), m.digits) == best,
                "episodes": g.episodes, "seeds": len(g.per_seed), "seed_mean": mean, "seed_sd": sd,
            })
    return rows


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["empty"])
        writer.writeheader()
        writer.writerows(rows)


NO_TEST = "No test results (eval/test/metrics.json or episodes.csv) in these runs."


def _no_test_data(out: Path, stem: str, title: str) -> str:
    text = f"## {title}\n\n{NO_TEST}\n"
    (out / f"{stem}.md").write_text(text)
    for suffix in (".tex", ".csv"):
        (out / f"{stem}{suffix}").unlink(missing_ok=True)
    return text


def table1(groups: Sequence[Group], out: Path) -> str:
    """Write ``table1.{md,tex,csv}`` (metrics as rows, groups as columns); returns the Markdown."""
    groups = [g for g in groups if g.pooled]
    if not groups:
        return _no_test_data(out, "table1", "Table 1 — metrics on test data")
    header = ["Metric", *(g.label for g in groups)]
    rows_md, rows_tex = [], []
    for m in TABLE1_METRICS:
        best = _best(groups, m)
        rows_md.append([m.label, *(_cell(g, m, best, "md") for g in groups)])
        rows_tex.append([m.label, *(_cell(g, m, best, "tex") for g in groups)])
    md = ["## Table 1 — metrics on test data", "", _md_table(header, rows_md), "",
          f"{BOLD_NOTE}", "", f"{INTERVAL_NOTE}", "", _episodes_note(groups)]
    if any(len(g.per_seed) > 1 for g in groups):
        seed_rows = [[m.label, *(_seed_cell(g, m) for g in groups)] for m in TABLE1_METRICS]
        md += ["", "### Across seeds — mean ± sample s.d. of the per-seed test metrics (n seeds)", "",
               _md_table(header, seed_rows)]
    text = "\n".join(md) + "\n"
    (out / "table1.md").write_text(text)
    (out / "table1.tex").write_text(_tex_table(
        header, rows_tex, f"Metrics on test data; 95% intervals in brackets. {BOLD_NOTE}", "tab:test"))
    _write_csv(out / "table1.csv", _csv_rows("table1", groups, TABLE1_METRICS))
    return text


def ablation_table(groups: Sequence[Group], out: Path) -> str:
    """Write ``ablation.{md,tex,csv}`` (groups as rows, the ablation metrics as columns)."""
    groups = [g for g in groups if g.pooled]
    if not groups:
        return _no_test_data(out, "ablation", "Ablation — metrics on test data")
    header = ["", *(m.label for m in ABLATION_METRICS)]
    best = {m.key: _best(groups, m) for m in ABLATION_METRICS}
    rows_md = [[g.label, *(_cell(g, m, best[m.key], "md") for m in ABLATION_METRICS)] for g in groups]
    rows_tex = [[_tex_escape(g.label), *(_cell(g, m, best[m.key], "tex") for m in ABLATION_METRICS)]
                for g in groups]
    note = ("Bold: best of a column — highest SR and Reward, lowest CR(·), Time and Danger time. "
            + INTERVAL_NOTE)
    text = "\n".join(["## Ablation — metrics on test data", "", _md_table(header, rows_md), "", note,
                      "", _episodes_note(groups)]) + "\n"
    (out / "ablation.md").write_text(text)
    (out / "ablation.tex").write_text(_tex_table(
        header, rows_tex, "Metrics on test data during ablation experiments; 95% intervals in brackets.",
        "tab:ablation"))
    _write_csv(out / "ablation.csv", _csv_rows("ablation", groups, ABLATION_METRICS))
    return text


def sweep_keys(groups: Sequence[Group]) -> list[str]:
    """Every swept parameter of any method, in first-seen order."""
    return list(dict.fromkeys(k for g in groups for k in g.params))


def sweep_table(groups: Sequence[Group], out: Path) -> str | None:
    """Write ``sweep.{md,csv}``: swept parameters against the test metrics (None: nothing swept)."""
    keys = sweep_keys(groups)
    groups = [g for g in groups if g.params and g.pooled]
    if not keys or not groups:
        return None
    header = ["Method", *keys, "Seeds", "Episodes", *(m.label for m in SWEEP_METRICS)]
    rows, csv_rows = [], []
    for g in groups:
        cells = [_cell(g, m, None, "md") for m in SWEEP_METRICS]
        rows.append([method_label(g.method), *(_show(g.params.get(k, "—")) for k in keys),
                     str(len(g.per_seed)), str(g.episodes), *cells])
        s = g.pooled or {}
        row: dict[str, Any] = {"method": g.method, **{k: _show(g.params.get(k, "")) for k in keys},
                               "seeds": len(g.per_seed), "episodes": g.episodes}
        for m in SWEEP_METRICS:
            row.update({m.key: s.get(m.key, math.nan), f"{m.key}_lo": s.get(f"{m.key}_lo", math.nan),
                        f"{m.key}_hi": s.get(f"{m.key}_hi", math.nan)})
        csv_rows.append(row)
    text = "\n".join(["## Sweep — swept parameters against test metrics", "", _md_table(header, rows), "",
                      INTERVAL_NOTE]) + "\n"
    (out / "sweep.md").write_text(text)
    _write_csv(out / "sweep.csv", csv_rows)
    return text


# --------------------------------------------------------------------------------------------- figures
CURVE_PANELS = (
    ("CR", "Collision rate", "CR (fraction of episodes)"),
    ("SR", "Success rate", "SR (fraction of episodes)"),
    ("discounted_return", "Reward", "mean discounted return per episode"),
    ("WS", "Weighted score", "WS = SR − Σ w·CR(type)"),
)
TYPE_PANELS = (("adult", "Adults"), ("bicycle", "Bicycles"), ("child", "Children"))


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _save(fig, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1])
    return paths


def _validation_curve(group: Group, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(episodes, value, band lo, band hi): one seed → its 95% interval; several → mean ± s.d."""
    series = [(r.val["episode"], r.val[key], r.val.get(f"{key}_lo"), r.val.get(f"{key}_hi"))
              for r in group.runs if "episode" in r.val and key in r.val]
    if not series:
        return None
    if len(series) == 1:
        x, y, lo, hi = series[0]
        return x, y, (lo if lo is not None else y), (hi if hi is not None else y)
    xs = np.unique(np.concatenate([s[0] for s in series]))
    stack = np.full((len(series), xs.size), math.nan)
    for i, (x, y, _, _) in enumerate(series):
        stack[i, np.searchsorted(xs, x)] = y
    with warnings.catch_warnings():  # all-NaN columns (an episode only some seeds validated at)
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(stack, axis=0)
        sd = np.nan_to_num(np.nanstd(stack, axis=0, ddof=1), nan=0.0)
    return xs, mean, mean - sd, mean + sd


def _binned_training(group: Group, key: str, bins: int = 100) -> tuple[np.ndarray, np.ndarray] | None:
    """Training history of all seeds, averaged in ``bins`` equal episode bins: (bin centres, means)."""
    pts = [r.train[key] for r in group.runs if key in r.train]
    if not pts:
        return None
    x = np.concatenate([p[0] for p in pts])
    y = np.concatenate([p[1] for p in pts])
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size == 0:
        return None
    unique = np.unique(x)
    if unique.size <= bins:  # few logged episodes: the mean at each, no binning
        idx, centres = np.searchsorted(unique, x), unique
    else:
        edges = np.linspace(x.min(), x.max() + 1e-9, bins + 1)
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
        centres = 0.5 * (edges[:-1] + edges[1:])
    counts = np.bincount(idx, minlength=centres.size)
    sums = np.bincount(idx, weights=y, minlength=centres.size)
    ok = counts > 0
    return centres[ok], sums[ok] / counts[ok]


def curves_figure(groups: Sequence[Group], out: Path) -> list[Path]:
    """Figure 2: a 2×2 grid of CR, SR, reward and WS against training episodes (empty list: no data)."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    groups = [g for g in groups if any(r.val or r.train for r in g.runs)]
    if not groups:
        return []
    fig = Figure(figsize=(12, 8.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    colors = _colors(len(groups))
    has_train = any(r.train for g in groups for r in g.runs)
    multi = any(len(g.runs) > 1 for g in groups)
    for ax, (key, title, ylabel) in zip(axes, CURVE_PANELS, strict=True):
        for g, c in zip(groups, colors, strict=True):
            train = _binned_training(g, key)
            if train is not None:
                ax.plot(*train, color=c, lw=1.0, ls="--", alpha=0.8)
            val = _validation_curve(g, key)
            if val is not None:
                x, y, lo, hi = val
                ax.fill_between(x, lo, hi, color=c, alpha=0.18, lw=0)
                ax.plot(x, y, color=c, lw=1.8, marker="o", ms=3.5)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in axes[2:]:
        ax.set_xlabel("training episode (RL phase)")
    seeds = [f" ({len(g.runs)} seeds)" if len(g.runs) > 1 else "" for g in groups]
    handles = [Line2D([], [], color=c, lw=2, label=g.label + n)
               for g, c, n in zip(groups, colors, seeds, strict=True)]
    handles.append(Line2D([], [], color="k", lw=1.8, marker="o", ms=3.5, label="validation"))
    if has_train:
        handles.append(Line2D([], [], color="k", lw=1.0, ls="--", label="training (mean per episode bin)"))
    else:
        handles.append(Line2D([], [], color="none", label="training: not recorded (validation only)"))
    band = "bands: 95% interval (one seed)" + ("; mean ± s.d. across seeds" if multi else "")
    handles.append(Line2D([], [], color="none", label=band))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(4, len(handles)), frameon=False)
    fig.suptitle("Training and validation metrics")
    return _save(fig, out, "curves")


def danger_figure(groups: Sequence[Group], out: Path, danger_distance: float = 0.3) -> list[Path]:
    """Figure 4: per-type density histograms of the test danger distances (0 < d < danger, m)."""
    from matplotlib.figure import Figure

    groups = [g for g in groups if g.danger]
    if not groups:
        return []
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = fig.subplots(1, len(TYPE_PANELS), sharey=True)
    bins = np.linspace(0.0, danger_distance, 16)
    for ax, (t, title) in zip(axes, TYPE_PANELS, strict=True):
        for g, c in zip(groups, _colors(len(groups)), strict=True):
            d = g.danger.get(t, np.zeros(0))
            if d.size == 0:
                ax.plot([], [], color=c, label=f"{g.label} (no danger steps)")
                continue
            label = f"{g.label} (n={d.size}, mean {d.mean():.3f} m)"
            if len(groups) <= 2:  # fills stay readable for two methods, outlines only beyond
                ax.hist(d, bins=bins, density=True, histtype="stepfilled", color=c, alpha=0.25)
            ax.hist(d, bins=bins, density=True, histtype="step", color=c, lw=1.6, label=label)
            ax.axvline(d.mean(), color=c, ls=":", lw=1.2)
        ax.set_title(f"{title}: d(e, t) < {danger_distance:g} m")
        ax.set_xlabel("danger distance d (m)")
        ax.set_xlim(0.0, danger_distance)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_ylabel("density (1/m)")
    axes[0].set_ylim(0, axes[0].get_ylim()[1] * (1.15 + 0.08 * len(groups)))  # shared: room for the legends
    fig.suptitle("Density histograms of danger distances on the test scenes (dotted: mean = DD)")
    return _save(fig, out, "danger_distance")


def _numeric(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def sweep_figures(groups: Sequence[Group], out: Path) -> list[Path]:
    """Per numeric swept parameter: WS, SR and CR(child) against it, with 95% error bars."""
    from matplotlib.figure import Figure

    paths: list[Path] = []
    panels = (WS, SR, CR_TYPES[2])
    for key in sweep_keys(groups):
        members = [g for g in groups if g.pooled and _numeric(g.params.get(key))]
        if len({g.params[key] for g in members}) < 2:
            continue
        lines: dict[str, list[Group]] = {}
        for g in members:
            rest = ", ".join(f"{k}={_show(v)}" for k, v in g.params.items() if k != key)
            lines.setdefault(method_label(g.method) + (f" ({rest})" if rest else ""), []).append(g)
        fig = Figure(figsize=(13, 4.2), layout="constrained")
        axes = fig.subplots(1, len(panels))
        for (label, gs), c in zip(lines.items(), _colors(len(lines)), strict=True):
            gs = sorted(gs, key=lambda g: g.params[key])
            x = np.array([g.params[key] for g in gs], dtype=float)
            for ax, m in zip(axes, panels, strict=True):
                y = np.array([g.pooled.get(m.key, math.nan) for g in gs])
                lo = np.array([g.pooled.get(f"{m.key}_lo", math.nan) for g in gs])
                hi = np.array([g.pooled.get(f"{m.key}_hi", math.nan) for g in gs])
                err = np.nan_to_num(np.stack([y - lo, hi - y]), nan=0.0)
                ax.errorbar(x, y, yerr=err, color=c, marker="o", capsize=3, label=label)
        for ax, m, ylabel in zip(axes, panels, ("WS", "SR (fraction of episodes)",
                                                "CR(child) (fraction of episodes)"), strict=True):
            ax.set_xlabel(key)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{m.label} vs {key}")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"Test metrics against {key} (error bars: 95% intervals)")
        paths += _save(fig, out, "sweep_" + "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in key))
    return paths


# ---------------------------------------------------------------------------------------------- report
def default_out(paths: Sequence[str | Path]) -> Path:
    """``<dir>/report`` for one folder, else ``outputs/report``."""
    return Path(paths[0]) / "report" if len(paths) == 1 else Path("outputs") / "report"


def build_report(paths: Sequence[str | Path], out: str | Path | None = None) -> Path:
    """Find the runs, write every table and figure to ``out`` and return ``out / "report.md"``."""
    runs = [load_run(p) for p in find_runs(paths)]
    groups = make_groups(runs)
    out = Path(out) if out is not None else default_out(paths)
    out.mkdir(parents=True, exist_ok=True)
    danger = float(runs[0].config.get("env", {}).get("danger_distance", 0.3))
    sections = [table1(groups, out), ablation_table(groups, out)]
    sweep = sweep_table(groups, out)
    if sweep:
        sections.append(sweep)
    figures = curves_figure(groups, out) + danger_figure(groups, out, danger) + sweep_figures(groups, out)
    pngs = [f"![{p.stem}]({p.name})" for p in figures if p.suffix == ".png"]
    no_data = "No validation, training or danger-distance data to plot."
    sections.append("## Figures\n\n" + ("\n".join(pngs) if pngs else no_data))
    runs_md = [f"- `{r.path}` → {g.label} (seed {r.seed}; training curves: {r.train_source or 'none'})"
               for g in groups for r in g.runs]
    sections.append("## Runs\n\n" + "\n".join(runs_md))
    report = out / "report.md"
    report.write_text("# ebcadrl report\n\n" + "\n\n".join(s.strip() for s in sections) + "\n")
    return report


def main(argv: Sequence[str] | None = None) -> Path:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m ebcadrl.report", description=__doc__.split("\n")[0])
    parser.add_argument("paths", nargs="+", help="run folders or folders to search (e.g. a multirun dir)")
    parser.add_argument("--out", default=None, help="output folder (default: <dir>/report or outputs/report)")
    args = parser.parse_args(argv)
    report = build_report(args.paths, args.out)
    print(report.read_text())
    print(f"wrote {report.parent}/ (report.md, table1, ablation, figures)")
    return report


def cli() -> None:
    """The console script ``ebcadrl-report`` (and ``python -m ebcadrl.report``): a bad argument exits with
    one line."""
    try:
        main()
    except ValueError as err:
        sys.exit(f"ebcadrl.report: {err}")


if __name__ == "__main__":
    cli()
