"""``python -m ebcadrl.bench`` and ``ebcadrl-bench``: the command line (the package docstring says what
each section measures)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import torch

from ebcadrl.bench.budget import section_deadline
from ebcadrl.bench.eval import run_eval
from ebcadrl.bench.lookahead import run_lookahead
from ebcadrl.bench.options import PRECISIONS, SECTIONS, BenchOptions
from ebcadrl.bench.output import add_serial_ratios, format_table
from ebcadrl.bench.sim import run_sim
from ebcadrl.bench.train import run_train
from ebcadrl.runtime import choose_precision, cpu_model, resolve_device, tune_allocator
from ebcadrl.training.checkpoint import write_text_atomic

# seconds for `bench all` (by --quick): inside the 10 and 1 minutes it promises, with start-up to spare
DEFAULT_BUDGET_S = {False: 570.0, True: 50.0}
RUNNERS = {"sim": run_sim, "lookahead": run_lookahead, "train": run_train, "eval": run_eval}


def _int_list(text: str) -> tuple[int, ...]:
    """``"1,16,256"`` → ``(1, 16, 256)``; positive ints only."""
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m ebcadrl.bench",
        description="Throughput of the EB-CADRL pipeline (docs/design.md §9): ORCA and env steps, lookahead "
                    "decisions, SGD updates, end-to-end training and evaluation env-steps, each beside "
                    "the B = 1 figure. Progress goes to stderr, tables to stdout.",
    )
    p.add_argument("section", nargs="?", default="all", choices=[*SECTIONS, "all"],
                   help="what to measure (default: all, in the order sim, lookahead, train, eval)")
    p.add_argument("--device", default="cpu", help="cpu, cuda, cuda:N or auto (CUDA when present)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument("--json", type=Path, metavar="OUT", help="write all records as a JSON list to OUT")
    p.add_argument("--batches", type=_int_list, metavar="B,...",
                   help="batch sizes for sim and lookahead (default sim 1,16,256,1024; lookahead 1,16,256)")
    p.add_argument("--quick", action="store_true",
                   help="short smoke run: small batches, ~0.05 s per measurement, one repeat, a training "
                        "loop of 10 updates per finished episode (not the paper's 100)")
    p.add_argument("--seconds", type=float, help="seconds per timed repeat (default 1, quick 0.05)")
    p.add_argument("--repeats", type=int, help="timed repeats per measurement, median reported (default 3)")
    p.add_argument("--precision", choices=("auto", *PRECISIONS), default="auto",
                   help="acting precision in train and eval (auto: bfloat16 where native, else float32; "
                        "lookahead measures both where bfloat16 is native)")
    p.add_argument("--update-precision", choices=("auto", *PRECISIONS), default="auto",
                   help="precision of the SGD updates in train (algo.precision; bfloat16 = autocast)")
    p.add_argument("--train-envs", type=_int_list, metavar="B,...",
                   help="training envs per training-loop run (default 64,1; quick 2)")
    p.add_argument("--train-seconds", type=float,
                   help="time budget of each training-loop run, acting + updating (default 120, quick 2): "
                        "each finished episode brings its 100 updates (quick 10) at once, so a steady rate "
                        "needs a window that many episodes finish in")
    p.add_argument("--replay-fill", type=int,
                   help="replay transitions while timing updates (default 100000 = capacity; quick 2000)")
    p.add_argument("--eval-envs", type=_int_list, metavar="B,...",
                   help="evaluation envs (default 1,100; quick 2)")
    p.add_argument("--compile", action="store_true",
                   help="also time the compiled variants: sim, ORCA with orca_velocities(compile=True); "
                        "lookahead and eval, policy.compile (the frozen compiled network, compiled "
                        "candidates; eval also compiles ORCA); train: the compiled updates and acting "
                        "(algo.compile, policy.compile: the live network compiled)")
    p.add_argument("--eval-rounds", type=int, default=1, help="test episodes per eval env (default 1)")
    p.add_argument("--weights", metavar="PATH",
                   help="value-network checkpoint (ours or the authors') for train and eval: the start of "
                        "the training loop (no imitation fit) and the evaluated policy; default random init")
    p.add_argument("--epsilon", type=float,
                   help="train: a fixed exploration rate for the training loop (default: the schedule, "
                        "which starts at algo.eps_start = 0.5); 0.05 is the schedule's end")
    p.add_argument("--schedule", type=int, default=0, metavar="N",
                   help="train: run the training loop at N (>= 2) exploration rates evenly spaced along "
                        "the schedule's decay (algo.eps_start to algo.eps_end) and add the whole run's "
                        "env-steps/s (train_run_env_steps_per_s), integrated over the schedule")
    p.add_argument("--budget", type=float, metavar="SECONDS",
                   help="wall-time budget of the whole command: each section gets a share of the time left "
                        "and skips (saying so) what does not fit; default 570 for all (quick: 50), none "
                        "for one section")
    p.add_argument("--append", action="store_true",
                   help="with --json: keep the records already in OUT and add these (e.g. a --threads 2 run)")
    return p


def options_from_args(args: argparse.Namespace) -> BenchOptions:
    """``BenchOptions`` from the parsed command line, with the (quick) defaults filled in."""
    q = args.quick
    for flag, value in (("--threads", args.threads), ("--repeats", args.repeats),
                        ("--eval-rounds", args.eval_rounds), ("--replay-fill", args.replay_fill)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    for flag, value in (("--seconds", args.seconds), ("--train-seconds", args.train_seconds),
                        ("--budget", args.budget)):
        if value is not None and value <= 0:
            raise ValueError(f"{flag} must be positive, got {value}")
    if args.epsilon is not None and not 0.0 <= args.epsilon <= 1.0:
        raise ValueError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if args.schedule and (args.schedule < 2 or args.epsilon is not None):
        raise ValueError(f"--schedule must be >= 2 and without --epsilon, got {args.schedule}"
                         + (f" with --epsilon {args.epsilon}" if args.epsilon is not None else ""))
    device = resolve_device(args.device, "--device")
    return BenchOptions(
        device=device,
        threads=args.threads,
        quick=q,
        batches=args.batches,
        target_s=args.seconds or (0.05 if q else 1.0),
        repeats=args.repeats or (1 if q else 3),
        warmup=1,
        precision=choose_precision("--precision", args.precision, device).chosen,
        update_precision=choose_precision("--update-precision", args.update_precision, device).chosen,
        train_envs=args.train_envs or ((2,) if q else (64, 1)),
        train_seconds=args.train_seconds or (2.0 if q else 120.0),
        replay_fill=args.replay_fill or (2000 if q else 100_000),
        eval_envs=args.eval_envs or ((2,) if q else (1, 100)),
        eval_rounds=args.eval_rounds,
        weights=args.weights,
        epsilon=args.epsilon,
        schedule=args.schedule,
        compile=args.compile,
        budget_s=args.budget or (DEFAULT_BUDGET_S[q] if args.section == "all" else None),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the chosen sections, print their tables, write ``--json``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        opts = options_from_args(args)
    except ValueError as err:
        parser.error(str(err))
    old_threads = torch.get_num_threads()
    tune_allocator()  # as every entry point does (runtime.configure_torch)
    torch.set_num_threads(opts.threads)
    torch.manual_seed(0)
    sections = SECTIONS if args.section == "all" else (args.section,)
    device_name = torch.cuda.get_device_name(opts.device) if opts.device.type == "cuda" else "cpu"
    records: list[dict] = []
    kept: list[dict] = []
    if args.append and args.json is not None and args.json.is_file():
        kept = json.loads(args.json.read_text())
        if not isinstance(kept, list):
            parser.error(f"--append: {args.json} does not hold a JSON list of records")
    deadline = None if opts.budget_s is None else time.perf_counter() + opts.budget_s
    threads = f"{opts.threads} thread{'s' if opts.threads > 1 else ''}"
    hardware = device_name if opts.device.type == "cuda" else cpu_model()
    budget = "" if opts.budget_s is None else f"; budget {opts.budget_s:.0f} s"
    records_to = "" if args.json is None else f"; records to {args.json}"
    print(f"ebcadrl.bench {', '.join(sections)}: {hardware}, {threads}{budget}{records_to}", flush=True)
    try:
        for k, section in enumerate(sections):
            new = RUNNERS[section](replace(opts, deadline=section_deadline(sections[k:], deadline)))
            records += new
            add_serial_ratios(records)
            print(format_table(f"\n== {section} ({device_name}, {threads}) ==", new), flush=True)
            if args.json is not None:  # after every section, so a long run keeps what it measured
                write_text_atomic(json.dumps(kept + records, indent=2, allow_nan=True), args.json)
    finally:
        torch.set_num_threads(old_threads)
    if args.json is not None:
        print(f"\nwrote {args.json} ({len(kept + records)} records)")
    return 0


def cli() -> None:
    """The console script ``ebcadrl-bench`` (and ``python -m ebcadrl.bench``)."""
    sys.exit(main())

