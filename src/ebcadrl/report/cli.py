"""``python -m ebcadrl.report`` and ``ebcadrl-report``: the command line of the report (the package
docstring says what it writes)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import ebcadrl.report
from ebcadrl.report.build import build_report
from ebcadrl.report.wandb_log import log_report


def main(argv: Sequence[str] | None = None) -> Path:
    """The command line (see the package docstring); returns the ``report.md`` written."""
    summary = ebcadrl.report.__doc__.split("\n")[0]
    parser = argparse.ArgumentParser(prog="python -m ebcadrl.report", description=summary)
    parser.add_argument("paths", nargs="+", help="run folders or folders to search (e.g. a multirun dir)")
    parser.add_argument("--out", default=None, help="output folder (default: <dir>/report or outputs/report)")
    parser.add_argument("--log", action="store_true",
                        help="also log the tables and figures to a new W&B run (job_type report) under "
                             "<out>/wandb")
    parser.add_argument("--wandb-mode", choices=("offline", "online"), default="offline",
                        help="with --log: offline (default; upload later with wandb sync) or online")
    parser.add_argument("--project", default="ebcadrl", help="with --log: the W&B project (default ebcadrl)")
    args = parser.parse_args(argv)
    report = build_report(args.paths, args.out)
    print(report.read_text())
    print(f"wrote {report.parent}/ (report.md, table1, ablation, figures)")
    if args.log:
        offline = log_report(report.parent, mode=args.wandb_mode, project=args.project)
        print(f"logged to W&B{f': {offline}; upload with: wandb sync {offline}' if offline else ''}")
    return report


def cli() -> None:
    """The console script ``ebcadrl-report`` (and ``python -m ebcadrl.report``): a bad argument exits with
    one line."""
    try:
        main()
    except ValueError as err:
        sys.exit(f"ebcadrl.report: {err}")

