"""Benchmark figures: success rate versus noise, time-to-realize distributions, trajectories of a few episodes.

Figures are ``minik_env.rendering.new_figure`` figures (own Agg canvas, no pyplot): headless, and the process's
matplotlib backend is left as it is.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from evaluation.metrics import SummaryRow, summarize
from evaluation.suite import Suite
from minik_env.config import EnvConfig
from minik_env.rendering import new_figure, plot_trajectories


def _series(row: SummaryRow) -> str:
    return f"{row.controller} ({row.sensor})"


def plot_success_vs_noise(episodes: Sequence[dict], path: str | Path) -> Path:
    """Success rate (pooled over tasks) with its 95% Wilson interval against the noise level, one line per
    controller x sensor."""
    pooled = summarize(episodes, pool_tasks=True)
    fig = new_figure(figsize=(6, 4))
    ax = fig.subplots()
    for name in dict.fromkeys(_series(r) for r in pooled):
        series = sorted((r for r in pooled if _series(r) == name), key=lambda r: r.noise)
        x = np.array([r.noise for r in series])
        y = np.array([r.success_rate for r in series])
        err = np.array([[r.success_rate - r.ci_low for r in series], [r.ci_high - r.success_rate for r in series]])
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=name)
    models = sorted({r.noise_model for r in pooled})
    ax.set_xlabel(f"noise level ({', '.join(models)})")
    ax.set_ylabel("success rate (95% Wilson interval)")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_time_to_realize(episodes: Sequence[dict], path: str | Path) -> Path:
    """Box plots of the time to realize of the successful episodes, per task, one box per controller x sensor x
    noise level."""
    tasks = list(dict.fromkeys(e["task"] for e in episodes))
    series = list(dict.fromkeys((e["controller"], e["sensor"], e["noise_model"], e["noise"]) for e in episodes))
    fig = new_figure(figsize=(max(6.0, 1.2 * len(tasks) * max(1, len(series)) ** 0.5), 4))
    ax = fig.subplots()
    width = 0.8 / len(series)
    for s, (controller, sensor, model, noise) in enumerate(series):
        data = [[e["time_to_realize"] for e in episodes if e["task"] == t and e["realized"]
                 and (e["controller"], e["sensor"], e["noise_model"], e["noise"]) == (controller, sensor, model, noise)]
                for t in tasks]
        positions = np.arange(len(tasks)) - 0.4 + width * (s + 0.5)
        kept = [(p, d) for p, d in zip(positions, data) if d]
        color = f"C{s % 10}"
        if kept:
            ax.boxplot([d for _, d in kept], positions=[p for p, _ in kept], widths=0.9 * width, showfliers=False,
                       patch_artist=True, boxprops={"facecolor": color, "alpha": 0.5}, medianprops={"color": "k"})
            for p, d in kept:
                ax.plot(np.full(len(d), p), d, ".", color=color, alpha=0.8)
        label = f"{controller} ({sensor})" + ("" if model == "none" else f", {model} {noise:g}")
        ax.plot([], [], "s", color=color, alpha=0.5, label=label)
    ax.set_xticks(np.arange(len(tasks)), tasks, rotation=20)
    ax.set_ylabel("time to realize [s] (successes)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def plot_episode_trajectories(episodes: Sequence[dict], suite: Suite, folder: str | Path) -> list[Path]:
    """``minik_env.rendering.plot_trajectories`` of every episode that kept its trajectory, as
    ``folder/TASK_START_CONTROLLER_SENSOR.png``: one file name, never a path (see :func:`plot_name`)."""
    written = []
    for e in episodes:
        if "trajectory" not in e:
            continue
        task = suite.task(e["task"])
        radius = EnvConfig.from_kwargs(**{**suite.env, **task.env}).radius
        start = f"pos{e['layout']}" if e["layout"] is not None else f"seed {e['seed']}"
        outcome = f"realized at {e['time_to_realize']:.0f} s" if e["realized"] else "not realized"
        path = inside(folder, plot_name(e["task"], start.replace(" ", ""), e["controller"], e["sensor"]))
        written.append(plot_trajectories(np.array(e["trajectory"]["poses"]), task.task, path,
                                         title=f"{e['controller']} on {e['task']}, {start} ({e['sensor']}): "
                                               f"{outcome}", radius=radius))
    return written


def plot_name(*parts: str) -> str:
    """``"_".join(parts) + ".png"`` with every character outside ``[A-Za-z0-9._+=,-]`` (``:``, ``/``, spaces, ...)
    replaced by ``-``: a spec such as ``ppo:../../x`` must not reach outside the plot folder."""
    name = re.sub(r"[^A-Za-z0-9._+=,-]", "-", "_".join(parts))
    return f"{'-' + name if name.startswith('.') else name}.png"  # no hidden files, never "." or ".."


def inside(folder: str | Path, name: str) -> Path:
    """``folder / name``, refused (ValueError) unless it resolves to a path inside ``folder``."""
    path = Path(folder) / name
    if not path.resolve().is_relative_to(Path(folder).resolve()) or path.resolve() == Path(folder).resolve():
        raise ValueError(f"plot file {name!r} would lie outside the output folder {str(folder)!r}")
    return path


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
