"""The bench's time budget (``--budget``): each section gets a share of the time left, and a measurement
still running when its section's share is spent is stopped and reported as skipped, so that a run ends
in time on any CPU (a slow one measures less, and says what it left out).

Measurements are stopped by ``SIGALRM`` (the main thread only; elsewhere the budget only skips the
measurements that start after it is spent). Every measurement builds its own env and network, so one
stopped half-way leaves nothing behind for the next."""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

from ebcadrl.bench.options import BenchOptions
from ebcadrl.bench.timing import progress

T = TypeVar("T")

# Shares of the time left when a section starts: the training loop's windows are the longest
# measurements, the rest scale their repeats to whatever they are given.
SHARES = {"sim": 0.15, "lookahead": 0.2, "train": 0.5, "eval": 0.15}


class BudgetSpent(Exception):
    """Raised inside a measurement when its section's share of the budget is spent."""


def section_deadline(sections: Sequence[str], deadline: float | None) -> float | None:
    """The ``time.perf_counter()`` time by which the first of ``sections`` (those still to run, in
    order) must end: its share of the time left before ``deadline`` (``None``: no budget)."""
    if deadline is None:
        return None
    now = time.perf_counter()
    share = SHARES[sections[0]] / sum(SHARES[s] for s in sections)
    return now + max(deadline - now, 0.0) * share


def seconds_left(opts: BenchOptions) -> float:
    """Seconds left in the current section's share (``inf`` without a budget)."""
    return math.inf if opts.deadline is None else opts.deadline - time.perf_counter()


@contextlib.contextmanager
def alarm(seconds: float, error: type[BaseException]) -> Iterator[None]:
    """Raise ``error`` in the main thread after ``seconds`` of wall time (``SIGALRM``). Nests: an
    outer alarm due sooner is left to fire first, and one due later is re-armed on exit with the time
    it had left. A no-op off the main thread or where ``SIGALRM`` does not exist."""
    if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        yield
        return
    outer_left, _ = signal.getitimer(signal.ITIMER_REAL)
    if 0 < outer_left <= seconds:  # the outer alarm comes first: it is the one that fires
        yield
        return

    def on_alarm(signum, frame):
        raise error

    t0 = time.perf_counter()
    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, max(seconds, 1e-3))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
        if outer_left > 0:
            signal.setitimer(signal.ITIMER_REAL, max(outer_left - (time.perf_counter() - t0), 1e-3))


def budgeted(opts: BenchOptions, section: str, what: str, measure: Callable[[], T]) -> T | None:
    """``measure()``, unless its section's share of the budget is spent before it starts or while it
    runs: then ``None``, with the reason printed."""
    left = seconds_left(opts)
    if left <= 0:
        progress(section, f"skipped {what}: this section's share of --budget is spent")
        return None
    if math.isinf(left):
        return measure()
    try:
        with alarm(left, BudgetSpent):
            return measure()
    except BudgetSpent:
        progress(section, f"stopped {what}: this section's share of --budget ran out during it")
        return None
