"""Validation curves of training recipes: WS (with its interval) against wall time and against RL
episodes, in one figure and one CSV.

    python experiments/recipe/curves.py --out experiments/recipe/recipes \
        paper=experiments/recipe/runs/paper_ref fast=experiments/recipe/runs/fast_a

Each ``name=run_dir`` reads ``run_dir/metrics/val.csv`` (``episode``, ``wall_s``, ``WS``, ``WS_lo``,
``WS_hi``, ``SR``, ``CR``, ``timeout_rate``); a row without ``wall_s`` (an older version wrote it) is
drawn against episodes only. Writes ``OUT.csv`` and ``OUT.png``.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

COLUMNS = ("episode", "updates", "wall_s", "WS", "WS_lo", "WS_hi", "SR", "CR", "timeout_rate")


def read(run: Path) -> list[dict[str, float]]:
    with (run / "metrics" / "val.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))

    def num(x: str | None) -> float:
        return float(x) if x not in (None, "") else math.nan

    return [{k: num(r.get(k)) for k in COLUMNS} for r in rows]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="name=run_dir")
    p.add_argument("--out", type=Path, required=True, help="path stem of the CSV and PNG")
    p.add_argument("--reference", type=float, action="append", default=[],
                   help="a horizontal WS line (e.g. the authors' network here, 0.764)")
    p.add_argument("--wall-offset", action="append", default=[], metavar="NAME=SECONDS",
                   help="add SECONDS to a run's wall_s (time its val.csv does not count, e.g. an "
                        "imitation phase run by an older version)")
    args = p.parse_args()
    offsets = {k: float(v) for k, _, v in (o.partition("=") for o in args.wall_offset)}
    curves = {}
    for item in args.runs:
        name, _, path = item.partition("=")
        curves[name] = read(Path(path))
        if name in offsets:  # the offset is the wall time up to the first validation, if that lacks it
            for r in curves[name]:
                first = r["episode"] == 0 and math.isnan(r["wall_s"])
                r["wall_s"] = (0.0 if first else r["wall_s"]) + offsets[name]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.with_suffix(".csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["recipe", *COLUMNS])
        for name, rows in curves.items():
            for r in rows:
                writer.writerow([name, *(r[k] for k in COLUMNS)])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for name, rows in curves.items():
        for ax, x_key, scale in ((axes[0], "wall_s", 3600.0), (axes[1], "episode", 1.0)):
            pts = [r for r in rows if not math.isnan(r[x_key])]
            if not pts:
                continue
            x = [r[x_key] / scale for r in pts]
            line, = ax.plot(x, [r["WS"] for r in pts], marker="o", ms=3, label=name)
            ax.fill_between(x, [r["WS_lo"] for r in pts], [r["WS_hi"] for r in pts],
                            color=line.get_color(), alpha=0.15)
    for ax, label in ((axes[0], "wall time (h, one core)"), (axes[1], "RL episodes")):
        ax.set_xlabel(label)
        for ws in args.reference:
            ax.axhline(ws, color="k", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("validation WS (95% interval)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out.with_suffix(".png"), dpi=120)
    print(f"wrote {args.out.with_suffix('.csv')} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
