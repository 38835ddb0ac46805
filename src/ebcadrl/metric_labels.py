"""How metrics and methods are shown: each summary key's label, unit, decimals and better direction
(``Metric``), the sets of them each table prints, the paper's method names, and value formatting.

Shared by the programs that print or tabulate ``metrics.summarize`` results (``ebcadrl.evaluate``,
``ebcadrl.report``) and the drawings' titles (``ebcadrl.render``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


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
    "release_eb_cadrl": "EB-CADRL (authors')", "release_sarl_gp": "SARL-GP (authors')",
}
METHOD_ORDER = tuple(DISPLAY_NAMES)


def format_value(x: float | None, digits: int) -> str:
    """``x`` with ``digits`` decimals; ``NaN`` for a missing or undefined value."""
    if x is None or not math.isfinite(float(x)):
        return "NaN"
    return f"{float(x):.{digits}f}"


def method_label(method: str) -> str:
    """The paper's name of a method (``eb_cadrl`` → ``EB-CADRL``)."""
    return DISPLAY_NAMES.get(method, method)
