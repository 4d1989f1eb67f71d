"""Trajectory plots (the paper's Fig. 7 style), matplotlib with the Agg backend.

:func:`record_episode` runs one env row to its end and keeps the true positions;
:func:`plot_trajectory` draws robot(s) as circles every few steps, obstacles as
lines, start/goal markers, and a red cross where a collision happened.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from .. import keys as K  # noqa: E402

__all__ = ["Trajectory", "record_episode", "plot_trajectory"]


@dataclass
class Trajectory:
    """True positions of one episode: robots ``[T+1, K, 2]``, obstacles ``[T+1, M, 2]``."""

    robots: np.ndarray
    obstacles: np.ndarray
    robot_goals: np.ndarray
    obstacle_goals: np.ndarray
    outcome: list[str] = field(default_factory=list)
    received: np.ndarray | None = None  # received obstacle positions of robot 0 [T+1, N, 2]


def record_episode(env, policy, max_steps: int = 200) -> Trajectory:
    """Run a (possibly transformed) env with ``batch_size=[1]`` until done; keep row 0.

    ``env`` may be a :class:`~torchrl.envs.TransformedEnv` (attacks/defenses); the
    truth is read from the base env, the received positions from the observation.
    """
    base = getattr(env, "base_env", env)
    td = env.reset()
    robots, obstacles, received = [], [], []
    mask = base.true_state()["obstacle_mask"][0].numpy()

    def snap(td):
        st = base.true_state()
        robots.append(st["robot_pos"][0].numpy().copy())
        obstacles.append(st["obstacle_pos"][0][torch.from_numpy(mask)].numpy().copy())
        pos = td[K.OBS_POS]
        received.append((pos[0, 0] if pos.dim() == 4 else pos[0]).detach().numpy().copy())

    snap(td)
    for _ in range(max_steps):
        if td[K.DONE].all():
            break
        td = env.step(policy(td))["next"]
        snap(td)
    st = base.true_state()
    succ, coll = td[K.SUCCESS].reshape(-1).tolist(), td[K.COLLISION].reshape(-1).tolist()
    outcome = ["success" if s else "collision" if c else "timeout" for s, c in zip(succ, coll)]
    return Trajectory(
        robots=np.stack(robots),
        obstacles=np.stack(obstacles),
        robot_goals=st["robot_goal"][0].numpy(),
        obstacle_goals=st["obstacle_goal"][0][torch.from_numpy(mask)].numpy(),
        outcome=outcome,
        received=np.stack(received),
    )


def plot_trajectory(traj: Trajectory, path: str | Path, title: str = "", every: int = 4, radius: float = 0.3) -> Path:
    """Write a PNG of the episode; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    T = traj.robots.shape[0]
    for j in range(traj.obstacles.shape[1]):
        c = colors[(j + 1) % 10]
        ax.plot(traj.obstacles[:, j, 0], traj.obstacles[:, j, 1], "-", color=c, lw=1.2, label=f"obstacle {j + 1}")
        ax.plot(*traj.obstacle_goals[j], "x", color=c, ms=6)
    for k in range(traj.robots.shape[1]):
        rc = "black" if k == 0 else colors[(k + 5) % 10]
        for t in range(0, T, every):
            ax.add_patch(plt.Circle(traj.robots[t, k], radius, fill=False, color=rc, lw=0.8))
        ax.add_patch(plt.Circle(traj.robots[-1, k], radius, fill=True, color=rc, alpha=0.6))
        ax.plot(traj.robots[:, k, 0], traj.robots[:, k, 1], "-", color=rc, lw=0.6)
        ax.plot(*traj.robots[0, k], "o", color=rc, ms=4)
        ax.plot(*traj.robot_goals[k], "*", color=rc, ms=12, label="robot goal" if k == 0 else None)
        if k < len(traj.outcome) and traj.outcome[k] == "collision":
            ax.plot(*traj.robots[-1, k], "x", color="red", ms=14, mew=3, label="collision" if k == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlim(-6, 6)
    ax.set_ylim(-6, 6)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"outcome: {', '.join(traj.outcome)}", fontsize=9)
    ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
