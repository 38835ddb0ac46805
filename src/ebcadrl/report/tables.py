"""The report's tables: Table 1, the ablation table and the sweep table, each as Markdown, LaTeX and
CSV, each saying which world its runs are in."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ebcadrl.metric_labels import (
    ABLATION_METRICS,
    SWEEP_METRICS,
    TABLE1_METRICS,
    Metric,
    format_value,
)
from ebcadrl.report.groups import Group, show_value, sweep_keys, worlds
from ebcadrl.report.worlds import world_line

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


def _plain(markdown: str) -> str:
    """A Markdown line as LaTeX text: code spans lose their backticks."""
    return markdown.replace("`", "")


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
                "table": table, "group": g.label, "method": g.method, "world": g.world.name,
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
    world = world_line(worlds(groups))
    md = ["## Table 1 — metrics on test data", "", world, "", _md_table(header, rows_md), "",
          f"{BOLD_NOTE}", "", f"{INTERVAL_NOTE}", "", _episodes_note(groups)]
    if any(len(g.per_seed) > 1 for g in groups):
        seed_rows = [[m.label, *(_seed_cell(g, m) for g in groups)] for m in TABLE1_METRICS]
        md += ["", "### Across seeds — mean ± sample s.d. of the per-seed test metrics (n seeds)", "",
               _md_table(header, seed_rows)]
    text = "\n".join(md) + "\n"
    (out / "table1.md").write_text(text)
    (out / "table1.tex").write_text(_tex_table(
        header, rows_tex, f"Metrics on test data; 95% intervals in brackets. {_plain(world)} {BOLD_NOTE}",
        "tab:test"))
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
    world = world_line(worlds(groups))
    text = "\n".join(["## Ablation — metrics on test data", "", world, "", _md_table(header, rows_md), "",
                      note, "", _episodes_note(groups)]) + "\n"
    (out / "ablation.md").write_text(text)
    (out / "ablation.tex").write_text(_tex_table(
        header, rows_tex,
        f"Metrics on test data during ablation experiments; 95% intervals in brackets. {_plain(world)}",
        "tab:ablation"))
    _write_csv(out / "ablation.csv", _csv_rows("ablation", groups, ABLATION_METRICS))
    return text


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
        rows.append([g.describe(without=keys), *(show_value(g.params.get(k, "—")) for k in keys),
                     str(len(g.per_seed)), str(g.episodes), *cells])
        s = g.pooled or {}
        row: dict[str, Any] = {"method": g.method, "world": g.world.name,
                               **{k: show_value(g.params.get(k, "")) for k in keys},
                               "seeds": len(g.per_seed), "episodes": g.episodes}
        for m in SWEEP_METRICS:
            row.update({m.key: s.get(m.key, math.nan), f"{m.key}_lo": s.get(f"{m.key}_lo", math.nan),
                        f"{m.key}_hi": s.get(f"{m.key}_hi", math.nan)})
        csv_rows.append(row)
    text = "\n".join(["## Sweep — swept parameters against test metrics", "", world_line(worlds(groups)), "",
                      _md_table(header, rows), "", INTERVAL_NOTE]) + "\n"
    (out / "sweep.md").write_text(text)
    _write_csv(out / "sweep.csv", csv_rows)
    return text
