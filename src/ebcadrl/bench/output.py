"""The bench's tables: each section's records as text, with the ratios to the serial (B = 1) value."""

from __future__ import annotations

import math
from collections.abc import Sequence


def add_serial_ratios(records: list[dict]) -> None:
    """Set ``vs_b1`` = value / (value of the B = 1 record with the same name, precision and device)."""
    def key(r: dict) -> tuple:
        return r["name"], r["precision"], r["device"], r.get("compiled", False), r.get("kernel")

    serial = {key(r): r["value"] for r in records if r["batch"] == 1}
    for r in records:
        base = serial.get(key(r))
        if base:
            r["vs_b1"] = r["value"] / base


def _note(rec: dict) -> str:
    """The table's free-text column for the extras worth reading at a glance."""
    if rec["name"].startswith(("lookahead", "matmul", "eval")) and rec.get("compiled"):
        how = "the AMX kernel" if rec.get("kernel") == "amx" else "compiled"
        return f"{how}, frozen weights; " + _plain_note(rec)
    if rec["name"] in ("train_env_steps_per_s", "train_run_env_steps_per_s") and rec.get("compiled_acting"):
        return "compiled updates and acting; " + _plain_note(rec)
    if rec["name"] in ("updates_per_s", "update_gflops", "update_matmul_roof_gflops", "train_env_steps_per_s",
                       "train_run_env_steps_per_s") and rec.get("compiled"):
        return "compiled updates; " + _plain_note(rec)
    return _plain_note(rec)


def _plain_note(rec: dict) -> str:
    if "missing" in rec:
        return f"not timed: {rec['missing']}"
    if rec["name"] == "rvo2_agent_steps_per_s":
        return "RVO2 itself (pyrvo): one core, doStep only"
    if "vs_rvo2" in rec:
        if rec.get("kernel") == "c":
            step = ", the C step"
        else:
            step = ", torch, compiled" if rec.get("compiled") else ", torch"
        if math.isnan(rec["vs_rvo2"]):
            return f"RVO2 not timed in this run{step}"
        return f"×{rec['vs_rvo2']:.2f} RVO2 (same run){step}"
    if "roof_fraction" in rec:
        inside = f"; {rec['network_gflops']:.3g} inside the network" if "network_gflops" in rec else ""
        return f"{rec['roof_fraction']:.0%} of mm roof{inside}"
    if rec["name"] == "update_matmul_roof_gflops":
        return "torch.mm over the update's forward and backward products"
    if "network_share" in rec:
        return f"{rec['network_share']:.0%} of the time in the network"
    if "reset_fraction" in rec:
        return f"{rec['reset_fraction']:.1%} of rows reset per step"
    if "acting_s" in rec:
        return (f"acting {rec['acting_s']:.1f} s, updating {rec['updating_s']:.1f} s "
                f"({rec['update_precision']}), {rec['episodes']} episodes of {rec['steps_per_episode']:.0f} "
                f"steps at ε {rec['epsilon']:.2f}, {rec['updates']} updates, weights {rec['weights']}")
    if "run_hours" in rec:
        at = ", ".join(f"{e:.3g}" for e in rec["epsilons"])
        return (f"{rec['episodes']} episodes, {rec['run_hours']:.1f} h of acting + updating; measured at "
                f"ε {at}, weights {rec['weights']}")
    if "replay_size" in rec:
        return f"replay {rec['replay_size']}, labels={rec['labels']}"
    if "episodes" in rec:
        return f"{rec['episodes']} episodes in {rec['seconds']:.1f} s, weights {rec['weights']}"
    return ""


def format_table(title: str, records: Sequence[dict]) -> str:
    """A plain-text table of ``records``: name, B, precision, value, unit, speed-up over B = 1, note."""
    header = f"{'name':<28} {'B':>5} {'precision':<9} {'value':>10} {'unit':<14} {'×B=1':>7}  note"
    lines = [title, header, "-" * len(header)]
    for r in records:
        ratio = f"{r['vs_b1']:.2f}" if "vs_b1" in r else "—"
        lines.append(f"{r['name']:<28} {r['batch']:>5} {r['precision']:<9} {r['value']:>10.4g} "
                     f"{r['unit']:<14} {ratio:>7}  {_note(r)}")
    return "\n".join(lines)
