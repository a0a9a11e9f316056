"""The benchmark pages' plots: success per method and cell, and the learning curves over seeds."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np
from result_tables import counted
from seed_stats import histories_of, seed_curves

from torchrl_sds.files import save_figure_atomically

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

#: Pixels per inch of the saved plots: a figure two panels wide is 1,125 pixels, which the docs' column
#: (about 750 pixels at 1280) shows at two thirds, its 9-point labels at about 12 pixels.
DPI = 150


def panels(count: int, height: float):
    """A figure with ``count`` panels, at most two per row (so that a panel is read at half the docs'
    column, not a quarter), and its axes in reading order."""
    columns = min(count, 2)
    rows = math.ceil(count / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.75 * columns, height * rows), squeeze=False)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, axes.flat


def column_style(k: int) -> dict:
    """The k-th column's colour and line style in every plot: tab10's ten colours, then the same
    ten dashed (and hatched on bars), since a colormap indexed past its end repeats its last colour."""
    return {"color": plt.cm.tab10(k % 10), "ls": "-" if k < 10 else "--", "hatch": None if k < 10 else "//"}


def bar_panel(ax, estimates: dict, columns: list[str], blind: float) -> None:
    """One cell's bars: each column's mean over seeds with its interval, and the context-blind line.

    The y axis runs past 1.0 so that the legend sits above bars and intervals that reach it.
    """
    names = [c for c in columns if c in estimates]
    means = np.array([estimates[c]["mean"] for c in names])
    cis = np.array([estimates[c]["mean_ci"] or [estimates[c]["mean"]] * 2 for c in names]).T
    bars = ax.bar(range(len(names)), means, yerr=np.abs(cis - means), capsize=3)
    for bar, name in zip(bars, names):
        style = column_style(columns.index(name))
        bar.set(facecolor=style["color"], edgecolor="white", hatch=style["hatch"])
    ax.axhline(blind, color="grey", ls="--", lw=1, label="context-blind play behaviour")
    ax.set_xticks(range(len(names)), names, rotation=40, ha="right", fontsize=9)
    ax.set(ylim=(0, 1.2), yticks=np.linspace(0, 1, 6), ylabel="success rate")
    ax.legend(fontsize=8, loc="upper right", borderaxespad=0.3)


def plot_bars(cells: dict, stats: dict, columns: list[str], blind: dict, path: Path) -> None:
    fig, axes = panels(len(cells), 3.8)
    for ax, key in zip(axes, cells):
        bar_panel(ax, stats["cells"][key], columns, blind[key])
        ax.set_title(" / ".join(key), fontsize=10)
    fig.tight_layout()
    save_figure_atomically(fig, path, dpi=DPI)
    plt.close(fig)


def plot_curves(records: dict, cells: dict, column: str, columns: list[str], path: Path) -> None:
    """Per cell, each column's mean curve over seeds, the band from its lowest to its highest seed,
    and the last third of training shaded (where the plateau is measured); one legend below them all,
    each column with its seeds (a range where cells differ)."""
    fig, axes = panels(len(cells), 3.2)
    seeds, lines = {}, {}
    for ax, (row, test_set) in zip(axes, cells):
        last = 0
        for k, c in enumerate(columns):
            histories = histories_of(records, column, c, row)
            if histories:
                steps, values = seed_curves(histories, test_set)
                style, last = column_style(k), max(last, steps[-1])
                (lines[c],) = ax.plot(steps, values.mean(0), marker="o", ms=3, color=style["color"], ls=style["ls"])
                ax.fill_between(steps, values.min(0), values.max(0), color=style["color"], alpha=0.12, lw=0)
                seeds.setdefault(c, set()).add(len(values))
        ax.axvspan(last * 2 / 3, last, color="grey", alpha=0.1, lw=0)
        ax.set(ylim=(0, 1.02), xlabel="gradient steps", ylabel="mean success")
        ax.set_title(f"{row} / {test_set}", fontsize=10)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(3, 3))
    shown = [c for c in columns if c in lines]
    labels = [f"{c} ({seed_range(seeds[c])})" for c in shown]
    # below the panels: curves that reach 1.0 leave no free corner inside one
    fig.legend(
        [lines[c] for c in shown], labels, loc="lower center", ncol=min(3, len(shown)), fontsize=8, frameon=False
    )
    fig.tight_layout(rect=(0, 0.06 * math.ceil(len(shown) / 3) / math.ceil(len(cells) / 2), 1, 1))
    save_figure_atomically(fig, path, dpi=DPI)
    plt.close(fig)


def seed_range(counts: set[int]) -> str:
    """``5 seeds``, or ``5-10 seeds`` where the cells hold different numbers."""
    low, high = min(counts), max(counts)
    return counted(low, "seed") if low == high else f"{low}-{high} seeds"
