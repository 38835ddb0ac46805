"""The report's figures: Figure 2's training curves, Figure 4's danger-distance histograms and one
figure per numeric swept parameter, each as PNG and PDF (matplotlib imported when drawing)."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ebcadrl.metric_labels import CR_TYPES, SR, WS
from ebcadrl.report.groups import Group, sweep_keys

CURVE_PANELS = (
    ("CR", "Collision rate", "CR (fraction of episodes)"),
    ("SR", "Success rate", "SR (fraction of episodes)"),
    ("discounted_return", "Reward", "mean discounted return per episode"),
    ("WS", "Weighted score", "WS = SR − Σ w·CR(type)"),
)
TYPE_PANELS = (("adult", "Adults"), ("bicycle", "Bicycles"), ("child", "Children"))


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def _save(fig, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    fig.savefig(paths[0], dpi=150)
    fig.savefig(paths[1])
    return paths


def _validation_curve(group: Group, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(episodes, value, band lo, band hi): one seed → its 95% interval; several → mean ± s.d."""
    series = [(r.val["episode"], r.val[key], r.val.get(f"{key}_lo"), r.val.get(f"{key}_hi"))
              for r in group.runs if "episode" in r.val and key in r.val]
    if not series:
        return None
    if len(series) == 1:
        x, y, lo, hi = series[0]
        return x, y, (lo if lo is not None else y), (hi if hi is not None else y)
    xs = np.unique(np.concatenate([s[0] for s in series]))
    stack = np.full((len(series), xs.size), math.nan)
    for i, (x, y, _, _) in enumerate(series):
        stack[i, np.searchsorted(xs, x)] = y
    with warnings.catch_warnings():  # all-NaN columns (an episode only some seeds validated at)
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(stack, axis=0)
        sd = np.nan_to_num(np.nanstd(stack, axis=0, ddof=1), nan=0.0)
    return xs, mean, mean - sd, mean + sd


def _binned_training(group: Group, key: str, bins: int = 100) -> tuple[np.ndarray, np.ndarray] | None:
    """Training history of all seeds, averaged in ``bins`` equal episode bins: (bin centres, means)."""
    pts = [r.train[key] for r in group.runs if key in r.train]
    if not pts:
        return None
    x = np.concatenate([p[0] for p in pts])
    y = np.concatenate([p[1] for p in pts])
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    if x.size == 0:
        return None
    unique = np.unique(x)
    if unique.size <= bins:  # few logged episodes: the mean at each, no binning
        idx, centres = np.searchsorted(unique, x), unique
    else:
        edges = np.linspace(x.min(), x.max() + 1e-9, bins + 1)
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
        centres = 0.5 * (edges[:-1] + edges[1:])
    counts = np.bincount(idx, minlength=centres.size)
    sums = np.bincount(idx, weights=y, minlength=centres.size)
    ok = counts > 0
    return centres[ok], sums[ok] / counts[ok]


def curves_figure(groups: Sequence[Group], out: Path) -> list[Path]:
    """Figure 2: a 2×2 grid of CR, SR, reward and WS against training episodes (empty list: no data)."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    groups = [g for g in groups if any(r.val or r.train for r in g.runs)]
    if not groups:
        return []
    fig = Figure(figsize=(12, 8.5), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True).ravel()
    colors = _colors(len(groups))
    has_train = any(r.train for g in groups for r in g.runs)
    multi = any(len(g.runs) > 1 for g in groups)
    for ax, (key, title, ylabel) in zip(axes, CURVE_PANELS, strict=True):
        for g, c in zip(groups, colors, strict=True):
            train = _binned_training(g, key)
            if train is not None:
                ax.plot(*train, color=c, lw=1.0, ls="--", alpha=0.8)
            val = _validation_curve(g, key)
            if val is not None:
                x, y, lo, hi = val
                ax.fill_between(x, lo, hi, color=c, alpha=0.18, lw=0)
                ax.plot(x, y, color=c, lw=1.8, marker="o", ms=3.5)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in axes[2:]:
        ax.set_xlabel("training episode (RL phase)")
    seeds = [f" ({len(g.runs)} seeds)" if len(g.runs) > 1 else "" for g in groups]
    handles = [Line2D([], [], color=c, lw=2, label=g.label + n)
               for g, c, n in zip(groups, colors, seeds, strict=True)]
    handles.append(Line2D([], [], color="k", lw=1.8, marker="o", ms=3.5, label="validation"))
    if has_train:
        handles.append(Line2D([], [], color="k", lw=1.0, ls="--", label="training (mean per episode bin)"))
    else:
        handles.append(Line2D([], [], color="none", label="training: not recorded (validation only)"))
    band = "bands: 95% interval (one seed)" + ("; mean ± s.d. across seeds" if multi else "")
    handles.append(Line2D([], [], color="none", label=band))
    fig.legend(handles=handles, loc="outside lower center", ncol=min(4, len(handles)), frameon=False)
    fig.suptitle("Training and validation metrics")
    return _save(fig, out, "curves")


def danger_figure(groups: Sequence[Group], out: Path, danger_distance: float = 0.3) -> list[Path]:
    """Figure 4: per-type density histograms of the test danger distances (0 < d < danger, m)."""
    from matplotlib.figure import Figure

    groups = [g for g in groups if g.danger]
    if not groups:
        return []
    fig = Figure(figsize=(13, 4.2), layout="constrained")
    axes = fig.subplots(1, len(TYPE_PANELS), sharey=True)
    bins = np.linspace(0.0, danger_distance, 16)
    for ax, (t, title) in zip(axes, TYPE_PANELS, strict=True):
        for g, c in zip(groups, _colors(len(groups)), strict=True):
            d = g.danger.get(t, np.zeros(0))
            if d.size == 0:
                ax.plot([], [], color=c, label=f"{g.label} (no danger steps)")
                continue
            label = f"{g.label} (n={d.size}, mean {d.mean():.3f} m)"
            if len(groups) <= 2:  # fills stay readable for two methods, outlines only beyond
                ax.hist(d, bins=bins, density=True, histtype="stepfilled", color=c, alpha=0.25)
            ax.hist(d, bins=bins, density=True, histtype="step", color=c, lw=1.6, label=label)
            ax.axvline(d.mean(), color=c, ls=":", lw=1.2)
        ax.set_title(f"{title}: d(e, t) < {danger_distance:g} m")
        ax.set_xlabel("danger distance d (m)")
        ax.set_xlim(0.0, danger_distance)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[0].set_ylabel("density (1/m)")
    axes[0].set_ylim(0, axes[0].get_ylim()[1] * (1.15 + 0.08 * len(groups)))  # shared: room for the legends
    fig.suptitle("Density histograms of danger distances on the test scenes (dotted: mean = DD)")
    return _save(fig, out, "danger_distance")


def _numeric(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def sweep_figures(groups: Sequence[Group], out: Path) -> list[Path]:
    """Per numeric swept parameter: WS, SR and CR(child) against it, with 95% error bars."""
    from matplotlib.figure import Figure

    paths: list[Path] = []
    panels = (WS, SR, CR_TYPES[2])
    for key in sweep_keys(groups):
        members = [g for g in groups if g.pooled and _numeric(g.params.get(key))]
        if len({g.params[key] for g in members}) < 2:
            continue
        lines: dict[str, list[Group]] = {}
        for g in members:  # one line per method, world and other parameters
            lines.setdefault(g.describe(without=(key,)), []).append(g)
        fig = Figure(figsize=(13, 4.2), layout="constrained")
        axes = fig.subplots(1, len(panels))
        for (label, gs), c in zip(lines.items(), _colors(len(lines)), strict=True):
            gs = sorted(gs, key=lambda g: g.params[key])
            x = np.array([g.params[key] for g in gs], dtype=float)
            for ax, m in zip(axes, panels, strict=True):
                y = np.array([g.pooled.get(m.key, math.nan) for g in gs])
                lo = np.array([g.pooled.get(f"{m.key}_lo", math.nan) for g in gs])
                hi = np.array([g.pooled.get(f"{m.key}_hi", math.nan) for g in gs])
                err = np.nan_to_num(np.stack([y - lo, hi - y]), nan=0.0)
                ax.errorbar(x, y, yerr=err, color=c, marker="o", capsize=3, label=label)
        for ax, m, ylabel in zip(axes, panels, ("WS", "SR (fraction of episodes)",
                                                "CR(child) (fraction of episodes)"), strict=True):
            ax.set_xlabel(key)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{m.label} vs {key}")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.suptitle(f"Test metrics against {key} (error bars: 95% intervals)")
        paths += _save(fig, out, "sweep_" + "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in key))
    return paths
