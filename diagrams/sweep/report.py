"""What a sweep's results say: the summary table per grid point and the plots against each parameter.

Functions of the results rows (dicts, as :func:`eyehand.diagrams.sweep.engine.read_results` returns them) and the
spec; only ok trials count in the statistics.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from eyehand.diagrams.sweep.engine import SweepSpec


def is_number(x) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def summarize(rows: list[dict], spec: SweepSpec) -> list[dict]:
    """One row per grid point (scenario and grid values): trials, ok, failed, and per metric over the ok
    trials: the rate of true values (true/false metrics) or the mean, median and 95th percentile (numbers)."""
    keys = ("scenario", *(p.name for p in spec.grid_parameters))
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row)
    summary = []
    for key, members in groups.items():
        ok = [r for r in members if r["status"] == "ok"]
        entry = {**dict(zip(keys, key, strict=True)), "trials": len(members), "ok": len(ok),
                 "failed": len(members) - len(ok)}
        for metric in spec.metrics:
            values = [r[metric] for r in ok if r[metric] is not None]
            if values and all(isinstance(v, bool) for v in values):
                entry[f"{metric}_rate"] = sum(values) / len(values)
            elif values and all(is_number(v) for v in values):
                entry[f"{metric}_mean"] = float(np.mean(values))
                entry[f"{metric}_median"] = float(np.median(values))
                entry[f"{metric}_p95"] = float(np.percentile(values, 95))
        summary.append(entry)
    return summary


def write_summary(summary: list[dict], path: Path) -> Path:
    """The summary as CSV (numbers to 6 significant digits)."""
    columns = list(dict.fromkeys(k for entry in summary for k in entry))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        for entry in summary:
            writer.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in entry.items()})
    return path


def format_summary(summary: list[dict]) -> str:
    """The summary as a text table: grid point, trials, failed, rates and medians."""
    if not summary:
        return "(no trials)"
    columns = [c for c in dict.fromkeys(k for e in summary for k in e)
               if c not in ("ok",) and not c.endswith(("_mean", "_p95"))]
    cells = [[_cell(e.get(c)) for c in columns] for e in summary]
    widths = [max(len(c), *(len(row[k]) for row in cells)) for k, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines)


def _cell(value) -> str:
    if value is None:
        return "-"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def write_plots(rows: list[dict], spec: SweepSpec, out: Path) -> list[Path]:
    """``plot_<parameter>.png`` for each parameter (the scenario when there are none): each true/false metric's
    rate, and each numeric metric's values with their median, against the parameter, one colour per scenario.
    Random parameters are binned into equal-count bins; only ok trials count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    metrics = [m for m in spec.metrics if _metric_kind(ok, m) is not None]
    axes_names = [p.name for p in spec.parameters] or ["scenario"]
    paths = []
    for name in axes_names:
        param = next((p for p in spec.parameters if p.name == name), None)
        fig, axes = plt.subplots(max(1, len(metrics)), 1, figsize=(7, 1 + 2.4 * max(1, len(metrics))),
                                 sharex=True, squeeze=False)
        x_all = [r[name] for r in ok]
        positions, labels = _x_positions(x_all)
        for ax, metric in zip(axes[:, 0], metrics, strict=False):
            kind = _metric_kind(ok, metric)
            for k, scenario in enumerate(spec.scenarios):
                mine = [r for r in ok if r["scenario"] == scenario and r[metric] is not None]
                if not mine:
                    continue
                x = np.array([positions(r[name]) for r in mine], dtype=float)
                y = np.array([float(r[metric]) for r in mine])
                centres, groups = _bins(x, x_all_positions=np.array([positions(v) for v in x_all], dtype=float))
                colour = f"C{k}"
                if kind == "bool":
                    rate = np.array([y[g].mean() for g in groups])
                    n = np.array([len(g) for g in groups])
                    ax.errorbar(centres, rate, yerr=np.sqrt(rate * (1 - rate) / n), color=colour, marker="o",
                                capsize=3, label=scenario)
                    ax.set_ylim(-0.05, 1.05)
                else:
                    ax.scatter(x, y, s=10, alpha=0.4, color=colour)
                    ax.plot(centres, [np.median(y[g]) for g in groups], color=colour, marker="o", label=scenario)
            ax.set_ylabel(f"{metric} rate" if kind == "bool" else metric, fontsize=8)
            ax.grid(alpha=0.3)
            if len(spec.scenarios) > 1:
                ax.legend(fontsize=7, loc="best")
        if not metrics:
            axes[0, 0].text(0.5, 0.5, "no ok trial with a plottable metric", ha="center",
                            transform=axes[0, 0].transAxes)
        bottom = axes[-1, 0]
        if labels is not None:
            bottom.set_xticks(range(len(labels)), labels, fontsize=8)
        bottom.set_xlabel(name + (" (offset from the base scenario)" if param is not None and param.offset else ""))
        fig.suptitle(spec.description or "sweep", fontsize=9)
        fig.tight_layout()
        path = out / f"plot_{re.sub(r'[^A-Za-z0-9._-]+', '_', name).strip('_')}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def _metric_kind(rows: list[dict], metric: str) -> str | None:
    values = [r[metric] for r in rows if r[metric] is not None]
    if values and all(isinstance(v, bool) for v in values):
        return "bool"
    if values and all(is_number(v) for v in values):
        return "number"
    return None


def _x_positions(values: list):
    """A function from a parameter value to its x position, and tick labels for categorical values."""
    if values and all(is_number(v) for v in values):
        return float, None
    labels = sorted({str(v) for v in values})
    return (lambda v: labels.index(str(v))), labels


def _bins(x: np.ndarray, x_all_positions: np.ndarray, max_distinct: int = 12):
    """Group positions: each distinct value when there are few, else equal-count bins over all trials' values
    (the same bins for every scenario). Returns the centre and the member indices of each non-empty group."""
    distinct = np.unique(x_all_positions)
    if len(distinct) <= max_distinct:
        return list(distinct[np.isin(distinct, x)]), [np.flatnonzero(x == v) for v in distinct if np.any(x == v)]
    count = int(np.clip(round(math.sqrt(len(x_all_positions))), 2, 10))
    edges = np.quantile(x_all_positions, np.linspace(0, 1, count + 1))
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, count - 1)
    centres, groups = [], []
    for b in range(count):
        members = np.flatnonzero(which == b)
        if len(members):
            centres.append(float(np.mean(x[members])))
            groups.append(members)
    return centres, groups
