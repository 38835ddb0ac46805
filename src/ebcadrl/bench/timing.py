"""Timing: calls repeated for about ``target_s`` seconds after warm-up, the median rate of ``repeats``
runs, and the records every section writes."""

from __future__ import annotations

import math
import statistics
import sys
import time
from collections.abc import Callable, Sequence

import torch

from ebcadrl.bench.options import BenchOptions


def sync(device: torch.device) -> None:
    """Wait for queued kernels on CUDA (no-op on the CPU), so wall-clock timings are complete."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def progress(section: str, text: str) -> None:
    """One progress line on stderr (the tables go to stdout)."""
    print(f"[{section}] {text}", file=sys.stderr, flush=True)


def time_rates(fns: Sequence[tuple[Callable[[], object], float]], opts: BenchOptions,
               before_repeats: Callable[[], None] | None = None) -> list[tuple[float, dict]]:
    """Median rates of several ``(fn, units_per_call)`` in units/s, their timed repeats interleaved
    (fn 0, fn 1, …, fn 0, fn 1, …) so that a slow phase of a busy machine hits all of them alike.

    Per fn: ``opts.warmup`` untimed calls and one timed calibration call that fixes the number of calls
    per repeat (enough to last ``opts.target_s`` seconds, at least one); then ``before_repeats()`` (when
    given: e.g. to zero counters that should cover the timed calls only) and ``opts.repeats`` rounds of
    one timed repeat per fn. Returns per fn its median rate and ``{"calls", "repeats", "seconds",
    "spread", "rates"}`` (seconds: all its timed repeats together; spread: (max − min) / median of the
    repeats' rates; rates: the repeats' rates in order, round k of every fn timed back to back).
    """
    device = opts.device
    calls = []
    for fn, _ in fns:
        for _ in range(opts.warmup):
            fn()
        sync(device)
        t0 = time.perf_counter()
        fn()
        sync(device)
        once = time.perf_counter() - t0
        calls.append(max(1, math.ceil(opts.target_s / max(once, 1e-9))))
    if before_repeats is not None:
        before_repeats()
    rates: list[list[float]] = [[] for _ in fns]
    totals = [0.0] * len(fns)
    for _ in range(opts.repeats):
        for k, (fn, units_per_call) in enumerate(fns):
            sync(device)
            t0 = time.perf_counter()
            for _ in range(calls[k]):
                fn()
            sync(device)
            elapsed = time.perf_counter() - t0
            totals[k] += elapsed
            rates[k].append(units_per_call * calls[k] / elapsed)
    out = []
    for k in range(len(fns)):
        median = statistics.median(rates[k])
        out.append((median, {"calls": calls[k], "repeats": opts.repeats, "seconds": totals[k],
                             "spread": (max(rates[k]) - min(rates[k])) / median, "rates": rates[k]}))
    return out


def time_rate(fn: Callable[[], object], units_per_call: float, opts: BenchOptions,
              before_repeats: Callable[[], None] | None = None) -> tuple[float, dict]:
    """``time_rates`` of one ``fn``: its median rate and ``{"calls", "repeats", "seconds", "spread"}``."""
    rate, info = time_rates([(fn, units_per_call)], opts, before_repeats)[0]
    del info["rates"]
    return rate, info


def record(name: str, batch: int, value: float, unit: str, opts: BenchOptions, precision: str = "float32",
           **extra: object) -> dict:
    """One JSON record; ``extra`` holds measurement-specific fields."""
    return {"name": name, "batch": int(batch), "value": float(value), "unit": unit,
            "device": opts.device.type, "precision": precision, "threads": opts.threads, **extra}
