"""The figures of an `auv-sweep` (`tools.sweep`): a PNG per criterion over the first two swept
parameters (heatmaps for a grid over two or more, else curves) and the overview of them all."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tools.sweep_plan import Plan

if TYPE_CHECKING:
    import pandas as pd

#: A second swept parameter with at most this many values is drawn as one curve per value.
MAX_CURVES = 5


def _groups(table: pd.DataFrame, others: list[str]) -> tuple[list[tuple[str, pd.DataFrame]], str]:
    """Panels: one per combination of the `others` parameters if there are few (<= 6), else the
    whole table with a note that values are medians over them."""
    if not others:
        return [("", table)], ""
    groups = list(table.groupby(others, sort=True))
    if len(groups) <= 6:
        panels = []
        for key, part in groups:
            key = key if isinstance(key, tuple) else (key,)
            panels.append((", ".join(f"{n} = {v:g}" for n, v in zip(others, key)), part))
        return panels, ""
    return [("", table)], f" (median over {', '.join(others)})"


def _edges(values: np.ndarray) -> np.ndarray:
    if values.size == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mid = (values[1:] + values[:-1]) / 2.0
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


def _layout(table: pd.DataFrame, plan: Plan) -> tuple[str, list[str]]:
    """How to draw: "curve" (one swept parameter), "heatmap" (a grid over two or more) or
    "scatter" (a random sample); and the swept parameters."""
    swept = [n for n in plan.names if table[n].nunique() > 1] if len(table) else []
    if len(swept) == 1:
        return "curve", swept
    return ("scatter" if plan.kind == "random" else "heatmap"), swept


def _few_curves(table: pd.DataFrame, kind: str, swept: list[str]) -> bool:
    """A heatmap whose second parameter has <= MAX_CURVES values is also drawn as curves."""
    return kind == "heatmap" and table[swept[1]].nunique() <= MAX_CURVES


def _draw(ax: Any, fig: Any, part: pd.DataFrame, kind: str, swept: list[str], criterion: str, label: str,
          limits: tuple[float, float], whole: pd.DataFrame) -> None:
    x = swept[0]
    if kind == "curve":
        if len(swept) > 1:
            y = swept[1]
            for value, curve in part.groupby(y, sort=True):
                curve = curve.groupby(x, as_index=False)[criterion].median()
                ax.plot(curve[x], curve[criterion], "o-", ms=3, label=f"{y} = {value:g}")
            ax.legend(fontsize=7)
        else:
            curve = part.groupby(x, as_index=False)[criterion].median()
            ax.plot(curve[x], curve[criterion], "o-", ms=3)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    elif kind == "scatter":
        points = ax.scatter(part[x], part[swept[1]], c=part[criterion], s=10, cmap="viridis",
                            vmin=limits[0], vmax=limits[1])
        fig.colorbar(points, ax=ax, label=label)
        ax.set_ylabel(swept[1])
    else:
        y = swept[1]
        xs, ys = np.array(sorted(whole[x].unique())), np.array(sorted(whole[y].unique()))
        grid = part.pivot_table(index=y, columns=x, values=criterion, aggfunc="median").reindex(index=ys, columns=xs)
        mesh = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(grid.to_numpy(dtype=float)),
                             cmap="viridis", vmin=limits[0], vmax=limits[1], shading="flat")
        fig.colorbar(mesh, ax=ax, label=label)
        ax.set_ylabel(y)
    ax.set_xlabel(x)


def _limits(values: pd.Series) -> tuple[float, float]:
    finite = values.to_numpy(dtype=float)
    finite = finite[np.isfinite(finite)]
    return (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)


def plot_criteria(table: pd.DataFrame, plan: Plan, criteria: dict[str, str], out_dir: Path) -> list[Path]:
    """Figures of the criteria over the first two swept parameters: `<criterion>.png` per
    criterion (panels per value of a third parameter, or medians over the rest) and
    `criteria.png` with every criterion in one figure. A grid over two parameters is drawn as
    heatmaps (blank cells: skipped or diverged runs), and also as curves in `criteria-curves.png`
    when the second parameter has <= MAX_CURVES values; one parameter as curves; a random
    sample as a scatter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kind, swept = _layout(table, plan)
    if not swept:
        return []
    written = []
    for criterion, unit in criteria.items():
        label = f"{criterion} [{unit}]"
        panels, note = _groups(table, swept[2:])
        fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 4.4), squeeze=False)
        for ax, (title, part) in zip(axes[0], panels):
            _draw(ax, fig, part, kind, swept, criterion, label, _limits(table[criterion]), table)
            ax.set_title(title or f"{criterion}{note}", fontsize=9)
        fig.suptitle(f"{criterion}{note}, {len(table)} runs of {plan.size} planned", fontsize=10)
        fig.tight_layout()
        written.append(out_dir / f"{criterion}.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    written.append(_overview(plt, table, criteria, kind, swept, out_dir / "criteria.png"))
    if _few_curves(table, kind, swept):
        written.append(_overview(plt, table, criteria, "curve", swept, out_dir / "criteria-curves.png"))
    return written


def _overview(plt: Any, table: pd.DataFrame, criteria: dict[str, str], kind: str, swept: list[str],
              path: Path) -> Path:
    """Every criterion in one figure, drawn as `kind`."""
    cols = min(3, len(criteria))
    rows = math.ceil(len(criteria) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.0 * rows), squeeze=False)
    note = f" (median over {', '.join(swept[2:])})" if swept[2:] else ""
    for ax, (criterion, unit) in zip(axes.ravel(), criteria.items()):
        _draw(ax, fig, table, kind, swept, criterion, f"[{unit}]", _limits(table[criterion]), table)
        ax.set_title(criterion, fontsize=10)
    for ax in axes.ravel()[len(criteria):]:
        ax.set_visible(False)
    fig.suptitle(f"{', '.join(criteria)}{note}; {len(table)} runs", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
