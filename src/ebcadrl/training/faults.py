"""Fault injection for the kill-and-resume tests: named points where a run must survive being killed.

``EBCADRL_KILL_AT=<point>#<k>`` SIGKILLs this process at the ``k``-th time it passes ``<point>`` (a
point's name, e.g. ``last.pt:written``: inside the write of ``last.pt``, its temporary file complete
but not yet renamed); ``EBCADRL_FULL_AT=<point>#<k>`` raises ``ENOSPC`` there instead (a full disk).
``EBCADRL_FAULT_TRACE=<file>`` appends every point passed to ``<file>``, one name a line, so that a
test can list the points of a run. Unset (always, outside the tests), a point costs a dict lookup.
"""

from __future__ import annotations

import errno
import os
import signal
from collections import Counter

KILL_AT, FULL_AT, TRACE = "EBCADRL_KILL_AT", "EBCADRL_FULL_AT", "EBCADRL_FAULT_TRACE"
_passed: Counter[str] = Counter()


def _hits(variable: str, point: str) -> bool:
    """Whether ``variable`` names this pass of ``point`` (``<point>#<k>``, ``k`` counted from 1)."""
    target = os.environ.get(variable)
    if not target:
        return False
    name, _, k = target.rpartition("#")
    return name == point and _passed[point] == int(k)


def fault_point(point: str) -> None:
    """Pass the fault point ``point``: count it, trace it, and kill or fail here if asked to."""
    if not (os.environ.get(KILL_AT) or os.environ.get(FULL_AT) or os.environ.get(TRACE)):
        return
    _passed[point] += 1
    if trace := os.environ.get(TRACE):
        with open(trace, "a") as f:
            f.write(point + "\n")
    if _hits(KILL_AT, point):
        os.kill(os.getpid(), signal.SIGKILL)
    if _hits(FULL_AT, point):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
