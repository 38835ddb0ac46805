"""A Hydra program (``ebcadrl.train``, ``ebcadrl.evaluate``, ``ebcadrl.render``) run in this process, as its
console script runs it, without a fresh interpreter's start (torch's import)."""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable

import pytest
from hydra.core.global_hydra import GlobalHydra


def run_program(main: Callable[[], None], *argv: str) -> None:
    """``main()``, an ``@hydra.main`` function, with the command line ``argv``; what Hydra set up in this
    process (the root logger it configured, its global state) is undone after it, even when it exits."""
    root = logging.getLogger()
    argv_before, handlers, level = sys.argv, root.handlers[:], root.level
    sys.argv = [main.__module__, *argv]
    try:
        main()
    finally:
        sys.argv = argv_before
        root.handlers[:] = handlers
        root.setLevel(level)
        GlobalHydra.instance().clear()


def refusal(main: Callable[[], None], *argv: str, prefix: str = "") -> str:
    """The one line ``main`` (run by ``run_program``) refuses ``argv`` with: its exit message, which the
    interpreter prints last; it must start with ``prefix``."""
    with pytest.raises(SystemExit) as refused:
        run_program(main, *argv)
    message = str(refused.value.code)
    assert message.startswith(prefix) and "\n" not in message, message
    return message
