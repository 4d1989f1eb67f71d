"""Clean obstacle data from ORCA episodes of the env, for fitting the defenses [§VII-A].

Episodes of :class:`~torchrl_daecrit.envs.CrowdNavEnv` (circle crossing, 1..10
obstacles) with an ORCA-driven robot (:class:`~torchrl_daecrit.envs.OrcaPolicy`);
an episode ends as the env decides (goal, collision or timeout). From the
ground-truth keys we take

* samples z = (p_{t-1}, v_{t-1}, p_t) of every real obstacle and step (the DAE's
  training data, Eq. 5-9; also the SSR identification data), and
* per-obstacle trajectories (p_t, v_t), t = 0..T (PID-Piper's windows).

Collection is deterministic for a given ``seed`` (the env's episode stream).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from torchrl_daecrit import keys
from torchrl_daecrit.envs import CrowdNavEnv, OrcaPolicy

__all__ = ["OrcaData", "collect_orca_data"]


@dataclass
class OrcaData:
    """Clean ORCA obstacle data.

    Attributes:
        p_prev, v_prev, p: ``[M, 2]`` float32 samples (t-1, t-1, t).
        episode: ``[M]`` int64, the episode each sample came from.
        trajectories: list of ``[T+1, 4]`` float32 tensors (px, py, vx, vy) per
            (episode, obstacle), t = 0..T.
        episodes: number of (possibly truncated) episodes collected.
        seed: the env seed.
    """

    p_prev: torch.Tensor
    v_prev: torch.Tensor
    p: torch.Tensor
    episode: torch.Tensor
    trajectories: list[torch.Tensor]
    episodes: int
    seed: int

    def __len__(self) -> int:
        return int(self.p.shape[0])

    @property
    def z(self) -> torch.Tensor:
        """``[M, 6]`` clean DAE inputs (p_{t-1}, v_{t-1}, p_t)."""
        return torch.cat([self.p_prev, self.v_prev, self.p], -1)

    def summary(self) -> dict:
        return {"samples": len(self), "episodes": self.episodes, "trajectories": len(self.trajectories),
                "seed": self.seed}


def collect_orca_data(
    samples: int = 138_500,
    *,
    seed: int = 0,
    obstacles: tuple[int, int] = (1, 10),
    batch_size: int = 32,
    chunk_steps: int = 100,
    robot_visible: bool = False,
) -> OrcaData:
    """Runs ORCA episodes until at least ``samples`` obstacle samples are collected.

    Args:
        samples: minimum number of (p_{t-1}, v_{t-1}, p_t) samples (paper: 138,500).
        seed: seed of the env's episode stream (use disjoint seeds for train/val).
        obstacles: obstacle-count range per episode (inclusive).
        batch_size: parallel episodes B.
        chunk_steps: steps per rollout chunk (episodes still running at the end
            of a chunk are kept, truncated).
        robot_visible: whether obstacles see the robot (paper: False).
    """
    if samples < 1 or batch_size < 1 or chunk_steps < 2:
        raise ValueError(
            f"samples and batch_size must be >= 1 and chunk_steps >= 2, got {samples}, {batch_size}, {chunk_steps}"
        )
    env = CrowdNavEnv(batch_size=batch_size, obstacles=obstacles, seed=seed, action_mode="velocity",
                      robot_visible=robot_visible)
    policy = OrcaPolicy(dt=env.dt)
    cols: dict[str, list[torch.Tensor]] = {"p_prev": [], "v_prev": [], "p": [], "episode": []}
    trajectories: list[torch.Tensor] = []
    total, episode_base = 0, 0
    with torch.no_grad():
        while total < samples:
            td = env.rollout(chunk_steps, policy, break_when_any_done=False)  # [B, T]
            nxt = td.get("next")
            done = nxt.get(keys.DONE).squeeze(-1)  # [B, T]
            # episode index of each frame: increments after every done frame
            ep_in_row = torch.cumsum(done.long(), dim=1) - done.long()  # [B, T]
            n_ep_row = ep_in_row[:, -1] + 1
            offsets = torch.cumsum(n_ep_row, 0) - n_ep_row
            ep = ep_in_row + offsets.unsqueeze(1) + episode_base
            episode_base += int(n_ep_row.sum())
            mask = nxt.get(keys.OBS_MASK)  # [B, T, N]
            cols["p_prev"].append(nxt.get(keys.TRUE_PREV_POS)[mask])
            cols["v_prev"].append(nxt.get(keys.TRUE_PREV_VEL)[mask])
            cols["p"].append(nxt.get(keys.TRUE_POS)[mask])
            cols["episode"].append(ep.unsqueeze(-1).expand(mask.shape)[mask])
            total += int(mask.sum())
            trajectories.extend(_trajectories(td, done))
    data = {k: torch.cat(v) for k, v in cols.items()}
    return OrcaData(data["p_prev"].float(), data["v_prev"].float(), data["p"].float(), data["episode"],
                    trajectories, episode_base, seed)


def _trajectories(td, done: torch.Tensor) -> list[torch.Tensor]:
    """Per-(episode, obstacle) (p, v) sequences from one rollout chunk ``[B, T]``."""
    out = []
    B, T = done.shape
    root_pos, root_vel = td.get(keys.TRUE_POS), td.get(keys.TRUE_VEL)
    nxt = td.get("next")
    next_pos, next_vel = nxt.get(keys.TRUE_POS), nxt.get(keys.TRUE_VEL)
    mask = td.get(keys.OBS_MASK)
    for b in range(B):
        start = 0
        ends = done[b].nonzero().flatten().tolist()
        if not ends or ends[-1] != T - 1:
            ends.append(T - 1)
        for end in ends:
            # states: root at `start`, then next of every frame start..end
            pos = torch.cat([root_pos[b, start:start + 1], next_pos[b, start:end + 1]], 0)  # [L+1, N, 2]
            vel = torch.cat([root_vel[b, start:start + 1], next_vel[b, start:end + 1]], 0)
            real = mask[b, start]
            for j in real.nonzero().flatten().tolist():
                out.append(torch.cat([pos[:, j], vel[:, j]], -1).float())
            start = end + 1
    return out
