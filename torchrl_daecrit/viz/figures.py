"""The paper's Fig. 6 (per-set success and collision bars) and Fig. 7 (four trajectories) [Sec. VII-B].

:func:`plot_teams` draws the teams experiment (docs/teams.md) in Fig. 6's style: team and
per-robot success against the number of robots K, one line per attack/defense series.

Fig. 7's fixed scene: the robot goes from (0, -4) to (0, 4); four ORCA obstacles
start opposite their goals (4, -4), (-4, -4), (-4, 4), (4, 4), so all five agents
meet near the origin. :func:`fig7_scenario` builds it as a
:class:`~torchrl_daecrit.envs.scenarios.Scenario`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..envs.scenarios import Scenario  # noqa: E402
from .trajectory import Trajectory, draw_trajectory  # noqa: E402

__all__ = ["FIG7_OBSTACLE_GOALS", "fig7_scenario", "plot_fig6", "plot_fig7", "plot_teams", "plot_sensing"]

#: Obstacle goals of Fig. 7 (the caption's order); each starts at the opposite point.
FIG7_OBSTACLE_GOALS = ((4.0, -4.0), (-4.0, -4.0), (-4.0, 4.0), (4.0, 4.0))


def _save(fig, path: Path, title: str, dpi: int) -> Path:
    """Title, lay out, write ``path`` and close ``fig``; returns ``path``."""
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def fig7_scenario() -> Scenario:
    """Fig. 7's scene: robot (0, -4) -> (0, 4), four obstacles from ``-goal`` to ``goal``."""
    goals = np.asarray(FIG7_OBSTACLE_GOALS, dtype=np.float64)
    return Scenario(
        robot_pos=np.array([[0.0, -4.0]]),
        robot_goal=np.array([[0.0, 4.0]]),
        obstacle_pos=-goals,
        obstacle_goal=goals.copy(),
    )


def plot_fig6(
    per_set: Mapping[str, Mapping[str, Sequence[float]]],
    path: str | Path,
    paper: Mapping[str, Mapping[str, float]] | None = None,
    title: str = "",
) -> Path:
    """Fig. 6: success (left) and collision (right) rate of each method on each test set.

    Args:
        per_set: ``method -> {"success": [per-set rates], "collision": [...]}``.
        path: PNG to write.
        paper: optional ``method -> {"success": mean, "collision": mean}`` drawn
            as dashed lines (the paper reports only the means over sets).
        title: figure title.
    """
    if not per_set:
        raise ValueError("per_set is empty: need at least one method")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    methods = list(per_set)
    n_sets = max(len(v["success"]) for v in per_set.values())
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    width = 0.8 / len(methods)
    x = np.arange(1, n_sets + 1)
    colors = plt.cm.tab10(np.arange(len(methods)))
    for ax, metric, label in ((axes[0], "success", "Success rate"), (axes[1], "collision", "Collision rate")):
        for i, m in enumerate(methods):
            vals = [np.nan if v is None else v for v in per_set[m][metric]]
            ax.bar(x[: len(vals)] + (i - (len(methods) - 1) / 2) * width, vals, width, color=colors[i], label=m)
            if paper and m in paper and paper[m].get(metric) is not None:
                ax.axhline(paper[m][metric], color=colors[i], ls="--", lw=1, label=f"{m} (paper mean)")
        ax.set_xticks(x)
        ax.set_xlabel("test set")
        ax.set_ylabel(label)
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
    return _save(fig, path, title, dpi=110)


def plot_fig7(panels: Sequence[tuple[str, Trajectory]], path: str | Path, title: str = "") -> Path:
    """Fig. 7: trajectories side by side (2 x 2 for four panels), each with its title.

    Panels that ran under an attack show the received obstacle positions as faint dots.
    """
    if not panels:
        raise ValueError("panels is empty: need at least one (title, trajectory)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(panels)
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 5.2 * rows), squeeze=False)
    for ax, (label, traj) in zip(axes.flat, panels):
        draw_trajectory(ax, traj, label, show_sent=True)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return _save(fig, path, title, dpi=110)


def _check_series(series: Mapping[str, Mapping[str, Sequence]], fields: Sequence[str]) -> None:
    """A ValueError unless ``series`` is non-empty and each entry has ``fields`` of one non-zero length."""
    if not series:
        raise ValueError("series is empty: need at least one series")
    for label, v in series.items():
        n = len(v[fields[0]])
        if n == 0 or any(len(v[f]) != n for f in fields[1:]):
            raise ValueError(f"series {label!r}: {', '.join(fields[:-1])} and {fields[-1]} need the same non-zero length")


def plot_teams(series: Mapping[str, Mapping[str, Sequence[float]]], path: str | Path, title: str = "") -> Path:
    """Team success (left) and per-robot success (right) against the number of robots K.

    Args:
        series: ``label -> {"robots": [K...], "team_success": [...], "success": [...]}`` (same length).
        path: PNG to write.
        title: figure title.
    """
    _check_series(series, ("robots", "team_success", "success"))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), sharey=True)
    for ax, metric, name in ((axes[0], "team_success", "Team success"), (axes[1], "success", "Success per robot")):
        for label, v in series.items():
            style = "--" if label.startswith("attack") else "-"
            ax.plot(v["robots"], v[metric], style, marker="o", label=label)
        ks = sorted({k for v in series.values() for k in v["robots"]})
        ax.set_xticks(ks)
        ax.set_xlabel("robots K")
        ax.set_title(name)
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("rate")
    axes[1].legend(fontsize=7, loc="lower left")
    return _save(fig, path, title, dpi=120)


def plot_sensing(series: Mapping[str, Mapping[str, Sequence]], path: str | Path, title: str = "") -> Path:
    """Success against the sensing preset's position noise SD: clean (left) and attacked (right).

    Args:
        series: ``label -> {"sigma_pos": [...], "preset": [...], "success": [...]}`` (same length); a label
            starting with ``attack`` goes to the right panel, the others to the left.
        path: PNG to write.
        title: figure title.
    """
    _check_series(series, ("sigma_pos", "preset", "success"))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    for ax, attacked, name in ((axes[0], False, "Clean"), (axes[1], True, "Biased(2) attack")):
        ticks: dict = {}
        for label, v in series.items():
            if label.startswith("attack") != attacked:
                continue
            order = sorted(range(len(v["sigma_pos"])), key=lambda i: v["sigma_pos"][i])
            xs = [v["sigma_pos"][i] for i in order]
            ys = [float("nan") if v["success"][i] is None else v["success"][i] for i in order]
            ax.plot(xs, ys, marker="o", label=label.split(", ", 1)[-1])
            ticks.update({v["sigma_pos"][i]: v["preset"][i] for i in order})
        ax.set_xscale("symlog", linthresh=0.05)
        ax.set_xticks(sorted(ticks))
        ax.set_xticklabels([f"{ticks[x]}\n{x:g} m" for x in sorted(ticks)], fontsize=8)
        ax.set_xlabel("sensing preset (position noise SD)")
        ax.set_title(name)
        ax.set_ylim(0.0, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    axes[0].legend(fontsize=7, loc="lower left")
    return _save(fig, path, title, dpi=120)
