"""The whole report: every table and figure of the runs found, and ``report.md`` with all of them."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ebcadrl.report.figures import curves_figure, danger_figure, sweep_figures
from ebcadrl.report.groups import make_groups, worlds
from ebcadrl.report.runs import find_runs, load_run
from ebcadrl.report.tables import ablation_table, sweep_table, table1
from ebcadrl.report.worlds import world_line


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
    header = f"# ebcadrl report\n\n{world_line(worlds(groups))}\n\n"
    report.write_text(header + "\n\n".join(s.strip() for s in sections) + "\n")
    return report
