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

__all__ = ["Trajectory", "record_episode", "plot_trajectory", "plot_strip", "draw_trajectory"]


@dataclass
class Trajectory:
    """True positions of one episode: robots ``[T+1, K, 2]``, obstacles ``[T+1, M, 2]``."""

    robots: np.ndarray
    obstacles: np.ndarray
    robot_goals: np.ndarray
    obstacle_goals: np.ndarray
    outcome: list[str] = field(default_factory=list)
    received: np.ndarray | None = None  # received obstacle positions of robot 0 [T+1, N, 2]
    #: Robot 0's view of the real obstacles [T+1, M, 2]: ``sent`` as received (after any
    #: attack, before any defense), ``seen`` as the planner got it (after the defense).
    sent: np.ndarray | None = None
    seen: np.ndarray | None = None
    dt: float = 0.25  # the env's time step (s)

    @property
    def steps(self) -> int:
        """Steps of the episode (``T``)."""
        return self.robots.shape[0] - 1

    def upto(self, t: int) -> "Trajectory":
        """The episode's first ``t`` steps (``0 <= t <= T``); the outcome is kept only at ``t = T``."""
        if not 0 <= t <= self.steps:
            raise ValueError(f"step t={t} is outside the episode's 0..{self.steps}")
        cut = lambda a: None if a is None else a[: t + 1]  # noqa: E731
        return Trajectory(self.robots[: t + 1], self.obstacles[: t + 1], self.robot_goals, self.obstacle_goals,
                          list(self.outcome) if t == self.steps else [], cut(self.received), cut(self.sent),
                          cut(self.seen), self.dt)


def record_episode(env, policy, max_steps: int = 200) -> Trajectory:
    """Run a (possibly transformed) env with ``batch_size=[1]`` until done; keep row 0.

    ``env`` may be a :class:`~torchrl.envs.TransformedEnv` (attacks/defenses); the
    truth is read from the base env, the received positions from the observation.
    """
    base = getattr(env, "base_env", env)
    td = env.reset()
    robots, obstacles, received, sent, seen = [], [], [], [], []
    mask = base.true_state()["obstacle_mask"][0].numpy()
    others = base.K - 1  # robot 0 sees the other robots first, then the obstacles

    def view0(x):
        x = (x[0, 0] if x.dim() == 4 else x[0]).detach()
        return x.numpy().copy()

    def snap(td):
        st = base.true_state()
        robots.append(st["robot_pos"][0].numpy().copy())
        obstacles.append(st["obstacle_pos"][0][torch.from_numpy(mask)].numpy().copy())
        pos = view0(td[K.OBS_POS])
        received.append(pos)
        seen.append(pos[others:][mask])
        sent.append(view0(td.get(K.RECEIVED_POS, td[K.OBS_POS]))[others:][mask])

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
        sent=np.stack(sent),
        seen=np.stack(seen),
        dt=float(base.dt),
    )


def draw_trajectory(
    ax,
    traj: Trajectory,
    title: str = "",
    every: int = 4,
    radius: float = 0.3,
    show_sent: bool = False,
    legend: bool = True,
    mark_now: bool = False,
) -> None:
    """Draw one episode on a matplotlib axis (Fig. 7 style).

    Robots: circles every ``every`` steps, filled at the end; obstacles: solid
    lines, goals as crosses; a red cross marks a collision. ``show_sent`` adds
    the positions robot 0 received for each obstacle where they differ from the
    truth (attacked) as faint dots and, where a defense then changed them, what
    the planner saw as small open squares. ``mark_now`` draws each obstacle's last position
    as a filled circle (the snapshots of :func:`plot_strip`).
    """
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    T = traj.robots.shape[0]
    for j in range(traj.obstacles.shape[1]):
        c = colors[(j + 1) % 10]
        ax.plot(traj.obstacles[:, j, 0], traj.obstacles[:, j, 1], "-", color=c, lw=1.2, label=f"obstacle {j + 1}")
        ax.plot(*traj.obstacle_goals[j], "x", color=c, ms=6)
        if mark_now:
            ax.add_patch(plt.Circle(traj.obstacles[-1, j], radius, fill=True, color=c, alpha=0.35))
        if show_sent and traj.sent is not None and j < traj.sent.shape[1]:
            off = np.linalg.norm(traj.sent[:, j] - traj.obstacles[:, j], axis=-1) > 1e-6
            if off.any():
                ax.plot(traj.sent[off, j, 0], traj.sent[off, j, 1], ".", color=c, ms=3, alpha=0.45,
                        label="received (attacked)" if j == 0 else None)
            if traj.seen is not None:
                fixed = off & (np.linalg.norm(traj.seen[:, j] - traj.sent[:, j], axis=-1) > 1e-6)
                if fixed.any():
                    ax.plot(traj.seen[fixed, j, 0], traj.seen[fixed, j, 1], "s", color=c, ms=2.5, mfc="none",
                            mew=0.5, alpha=0.7, label="defended" if j == 0 else None)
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
    if legend:
        ax.legend(fontsize=6, loc="upper right")


def plot_trajectory(traj: Trajectory, path: str | Path, title: str = "", every: int = 4, radius: float = 0.3) -> Path:
    """Write a PNG of the episode; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    draw_trajectory(ax, traj, title, every, radius)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_strip(traj: Trajectory, path: str | Path, frames: int = 4, title: str = "", every: int = 4,
               radius: float = 0.3) -> Path:
    """Write a PNG strip of ``frames`` snapshots of the episode, evenly spaced in time up to its end.

    Panel i shows the trajectories up to step ``round(i T / (frames - 1))`` (the last panel is the
    whole episode, with its outcome); used for team episodes, where one plot of every robot's whole
    path hides who was where when.
    """
    if isinstance(frames, bool) or not isinstance(frames, int) or not 2 <= frames <= 12:
        raise ValueError(f"frames={frames!r} must be an integer in [2, 12]")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    T = traj.steps
    steps = sorted({round(i * T / (frames - 1)) for i in range(frames)})
    fig, axes = plt.subplots(1, len(steps), figsize=(3.6 * len(steps), 3.9), squeeze=False)
    for ax, t in zip(axes[0], steps):
        part = traj.upto(t)
        ends = ", ".join(f"{part.outcome.count(o)} {o}" for o in ("success", "collision", "timeout")
                         if o in part.outcome)
        label = f"t = {t * traj.dt:.2f} s (step {t})" + (f": {ends}" if ends else "")
        draw_trajectory(ax, part, label, every, radius, legend=False, mark_now=True)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
