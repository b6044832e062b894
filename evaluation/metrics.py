"""Aggregate metrics of benchmark episodes: pure functions of the episode dicts of ``results.json``."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from statistics import median

Z95 = 1.959963984540054  # two-sided 95% standard normal quantile

#: The identifiers a summary row groups episodes by, in table order.
GROUP_BY = ("controller", "sensor", "noise_model", "noise", "task")
ALL_TASKS = "all"


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (``(0, 1)`` when ``n == 0``)."""
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n], got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    low = 0.0 if successes == 0 else centre - half  # exact bounds, not 1 - 1e-16
    high = 1.0 if successes == n else centre + half
    return low, high


@dataclass(frozen=True)
class SummaryRow:
    """Aggregates of the episodes of one controller x sensor x noise x task (``task = "all"``: pooled)."""

    controller: str
    sensor: str
    noise_model: str
    noise: float
    task: str
    episodes: int
    successes: int
    success_rate: float
    ci_low: float  # 95% Wilson interval of the success rate
    ci_high: float
    median_time_to_realize: float | None  # s, over successful episodes
    median_time_to_first_realize: float | None  # s, over episodes that were realized at least once
    median_path_length: float  # m, median over episodes of the mean per-robot path
    collisions_per_episode: float  # mean robot-robot contact begins
    median_min_separation: float  # m
    realized_on_estimates_not_truth: int  # episodes that ended realized on the estimates only
    median_estimate_error: float | None  # m, on-board sensing
    median_known_fraction: float | None  # ordered pairs known at the end (on-board discovery)


def _median(values: Iterable[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(median(kept)) if kept else None


def summarize_group(key: dict, episodes: Sequence[dict]) -> SummaryRow:
    """The summary row of ``episodes`` (all sharing ``key``)."""
    successes = sum(bool(e["realized"]) for e in episodes)
    low, high = wilson_interval(successes, len(episodes))
    return SummaryRow(
        **key,
        episodes=len(episodes),
        successes=successes,
        success_rate=successes / len(episodes),
        ci_low=low,
        ci_high=high,
        median_time_to_realize=_median(e["time_to_realize"] for e in episodes),
        median_time_to_first_realize=_median(e["time_to_first_realize"] for e in episodes),
        median_path_length=_median(sum(e["path_length"]) / len(e["path_length"]) for e in episodes),
        collisions_per_episode=sum(e["collisions"] for e in episodes) / len(episodes),
        median_min_separation=_median(e["min_separation"] for e in episodes),
        realized_on_estimates_not_truth=sum(bool(e["realized_on_estimates_not_truth"]) for e in episodes),
        median_estimate_error=_median(e["estimate_error"] for e in episodes),
        median_known_fraction=_median(e.get("known_fraction") for e in episodes),  # absent before it was added
    )


def summarize(episodes: Sequence[dict], pool_tasks: bool = False) -> list[SummaryRow]:
    """One row per controller x sensor x noise x task, in first-seen order; ``pool_tasks``: one row per
    controller x sensor x noise over all its tasks (``task = "all"``)."""
    groups: dict[tuple, list[dict]] = {}
    for e in episodes:
        key = tuple(ALL_TASKS if pool_tasks and k == "task" else e[k] for k in GROUP_BY)
        groups.setdefault(key, []).append(e)
    return [summarize_group(dict(zip(GROUP_BY, key)), group) for key, group in groups.items()]


def table_rows(episodes: Sequence[dict]) -> list[SummaryRow]:
    """The rows of ``summary.md``: per controller x sensor x noise (first-seen order) its tasks, then a pooled row
    ``task = "all"`` when it has several."""
    rows = summarize(episodes)
    ordered: list[SummaryRow] = []
    for pooled in summarize(episodes, pool_tasks=True):
        setting = [r for r in rows if (r.controller, r.sensor, r.noise_model, r.noise)
                   == (pooled.controller, pooled.sensor, pooled.noise_model, pooled.noise)]
        ordered += setting + ([pooled] if len(setting) > 1 else [])
    return ordered


def write_csv(rows: Sequence[SummaryRow], path: str | Path) -> Path:
    """The summary rows as CSV (one column per :class:`SummaryRow` field; empty cells for None)."""
    path = Path(path)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([f.name for f in fields(SummaryRow)])
        for row in rows:
            writer.writerow(["" if v is None else v for v in asdict(row).values()])
    return path


def write_lines(lines: Sequence[str], path: str | Path) -> Path:
    """Write a table's (or any text's) lines to ``path``, one per line, making its folder; says where."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")
    return path


def _fmt(value: float | None, digits: int = 1) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def markdown_table(rows: Sequence[SummaryRow]) -> str:
    """The table a paper prints: success with its Wilson interval, median time and path, collisions, estimate error."""
    lines = ["| controller | sensor | noise | task | success | 95% CI | median time [s] | median first [s] "
             "| median path [m] | collisions / ep. | est. only | median est. error [m] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        noise = "-" if r.noise_model == "none" else f"{r.noise_model} {r.noise:g}"
        task = f"**{r.task}**" if r.task == ALL_TASKS else r.task
        lines.append(f"| {r.controller} | {r.sensor} | {noise} | {task} | {r.successes}/{r.episodes} "
                     f"| {r.ci_low:.2f}-{r.ci_high:.2f} | {_fmt(r.median_time_to_realize)} "
                     f"| {_fmt(r.median_time_to_first_realize)} | {_fmt(r.median_path_length)} "
                     f"| {r.collisions_per_episode:.2f} | {r.realized_on_estimates_not_truth} "
                     f"| {_fmt(r.median_estimate_error, 3)} |")
    return "\n".join(lines) + "\n"
