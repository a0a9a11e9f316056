"""The benchmark pages' markdown tables: per cell, over all cells, per ablation, the probability of improvement."""

from __future__ import annotations

from seed_stats import interval

#: The paper's numbers, for reference only (arXiv 2408.07753, AntMaze on D4RL's data, success over
#: its datasets and 5 seeds; ../shared/design/METHOD.md): another robot, other data, 2M steps.
PAPER = {
    ("original", "target"): {"sds": 0.708, "oracle": 0.666, "pds": 0.505, "goal_prediction": 0.312},
    ("four_rooms", "other_rooms"): {"sds": 0.750, "oracle": 0.755, "pds": 0.306, "goal_prediction": 0.524},
    ("random_cells", "same"): {"sds": 0.668, "oracle": 0.647, "pds": 0.555, "goal_prediction": 0.558},
    ("random_cells", "shifted"): {"sds": 0.647, "oracle": 0.633, "pds": 0.499, "goal_prediction": 0.583},
}


def counted(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("s" if count != 1 else "")


def method_table(keys: list[tuple], methods: list[str], value, kind: str = "method") -> str:
    """A markdown table of ``value(key, method)`` for each task / test set of ``keys`` and each method (or
    what ``kind`` names: an ablation). The longer list runs down the page, so that the table stays within
    the docs' column: a row per method and a column per cell, or, where there are more cells than methods,
    a row per cell."""
    names = [" / ".join(key) for key in keys]
    if len(keys) > len(methods):
        lines = ["| task / test set | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
        lines += [f"| {name} | " + " | ".join(value(key, m) for m in methods) + " |" for key, name in zip(keys, names)]
    else:
        lines = [f"| {kind} | " + " | ".join(names) + " |", "|---|" + "---|" * len(keys)]
        lines += [f"| {m} | " + " | ".join(value(key, m) for key in keys) + " |" for m in methods]
    return "\n".join(lines)


def ablation_table(cells: dict, stats: dict, columns: list[str]) -> str:
    """One row per ablation: its seeds, each seed's success, the mean and the IQM [95% CI]."""
    lines = [
        "| ablation | task / test set | seeds | per seed | mean [95% CI] | IQM [95% CI] |",
        "|---|---|---|---|---|---|",
    ]
    for c in columns:
        for key, by_column in cells.items():
            if c not in by_column:
                continue
            e, values = stats["cells"][key][c], [v for _, v in sorted(by_column[c].items())]
            lines.append(
                f"| {c} | {' / '.join(key)} | {len(values)} | {', '.join(f'{v:.2f}' for v in values)} | "
                f"{interval(e['mean'], e['mean_ci'])} | {interval(e['iqm'], e['iqm_ci'])} |"
            )
    return "\n".join(lines)


def markdown_table(cells: dict, stats: dict, columns: list[str], seeds: int) -> str:
    """Mean [95% CI] per method and cell; one with other than ``seeds`` seeds says how many; each cell's best
    in bold."""

    def value(key: tuple, c: str) -> str:
        estimates = stats["cells"][key]
        if c not in estimates:
            return "-"
        e, n = estimates[c], len(cells[key][c])
        text = interval(e["mean"], e["mean_ci"]) + ("" if n == seeds else f" ({counted(n, 'seed')})")
        # a cell of zeros, or of one method, has no best
        best = max(other["mean"] for other in estimates.values())
        return f"**{text}**" if e["mean"] == best > 0 and len(estimates) > 1 else text

    return method_table(list(cells), columns, value)


def overall_table(stats: dict, columns: list[str]) -> str:
    """Per column over all task / test-set cells: its seeds there, IQM and mean [95% CI], and P(first
    column > it) where there is another column; one seed has no interval."""
    overall, better = stats["overall"], stats["overall_better"]
    shown = [c for c in columns if c in overall]
    compared = len(shown) > 1
    lines = ["| | seeds | IQM [95% CI] | mean [95% CI] |" + (f" P({shown[0]} > it) [95% CI] |" if compared else "")]
    lines.append("|---" * (4 + compared) + "|")
    for c in shown:
        e, seeds = overall[c], len(stats["overall_scores"][c])
        p = f" {interval(*better[c]) if c in better else ''} |" if compared else ""
        lines.append(f"| {c} | {seeds} | {interval(e['iqm'], e['iqm_ci'])} | {interval(e['mean'], e['mean_ci'])} |{p}")
    return "\n".join(lines)


def improvement_table(better: dict, columns: list[str]) -> str:
    """P(sds > it) [95% CI] per method and cell; 0.5 is a tie."""
    shown = [c for c in columns if c != "sds" and any(c in by_column for by_column in better.values())]
    return method_table(list(better), shown, lambda key, c: interval(*better[key][c]) if c in better[key] else "-")


def paper_table(cells: dict, columns: list[str]) -> str:
    """The paper's numbers for the page's cells that it reports, in the page's column order."""
    keys = [key for key in cells if key in PAPER]
    shown = [c for c in columns if any(c in PAPER[key] for key in keys)]
    return method_table(keys, shown, lambda key, c: f"{PAPER[key][c]:.2f}" if c in PAPER[key] else "-")
