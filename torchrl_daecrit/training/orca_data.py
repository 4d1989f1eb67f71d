"""Obstacle data from ORCA episodes of the env, for fitting the defenses [§VII-A].

Episodes of :class:`~torchrl_daecrit.envs.CrowdNavEnv` (circle crossing, 1..10
obstacles) with an ORCA-driven robot (:class:`~torchrl_daecrit.envs.OrcaPolicy`);
an episode ends as the env decides (goal, collision or timeout). From the
ground-truth keys we take

* samples z = (p_{t-1}, v_{t-1}, p_t) of every real obstacle and step (the DAE's
  training data, Eq. 5-9; also the SSR identification data), and
* per-obstacle trajectories (p_t, v_t), t = 0..T (PID-Piper's windows).

With ``sensing=PRESET`` (docs/sensing.md) the same kind of episodes run with the
preset's sensing transforms on the env, and each sample and trajectory also
records what the robot *received* (``OBS_POS`` at t; ``OBS_POS``/``OBS_VEL`` at
t-1), aligned with the truth. A dropped or out-of-range measurement stays NaN
there (never zero); the fits select the samples whose received values they need
(:meth:`OrcaData.sensed_ok`). The truth fields are the same kind of data as
without sensing; with ``ideal`` (the default) nothing is wrapped around the env
and the data are bit-identical to the exact-data collection (docs/sensing-defenses.md).

Collection is deterministic for a given ``seed`` (the env's episode stream; the
sensing transforms are seeded with :func:`data_sensing_seed` of it).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import torch

from torchrl_daecrit import keys
from torchrl_daecrit.envs import CrowdNavEnv, OrcaPolicy

__all__ = ["OrcaData", "collect_orca_data", "data_sensing_seed"]


def data_sensing_seed(seed: int) -> int:
    """Seed of the sensing transforms for data seed ``seed``: ``(seed * 1_000_003 + 271_829) mod 2**31``.

    A stream of its own (the sensing transforms own their generators), distinct per data seed,
    so training (``data_seed``) and validation (``data_seed + 1``) see different sensor draws.
    """
    return (int(seed) * 1_000_003 + 271_829) % (2**31)


@dataclass
class OrcaData:
    """ORCA obstacle data: the truth, and (with a sensing preset) what was received.

    Attributes:
        p_prev, v_prev, p: ``[M, 2]`` float32 true samples (t-1, t-1, t).
        episode: ``[M]`` int64, the episode each sample came from.
        trajectories: list of ``[T+1, 4]`` float32 tensors (px, py, vx, vy) per
            (episode, obstacle), t = 0..T (true states).
        episodes: number of (possibly truncated) episodes collected.
        seed: the env seed.
        sensing: the sensing preset the episodes ran with (``"ideal"``: exact observations).
        sensed_p_prev, sensed_v_prev, sensed_p: ``[M, 2]`` float32 received
            samples aligned with the true ones (NaN where no measurement was
            made); ``None`` for ``ideal``, where the received values are the truth.
        sensed_trajectories: received (px, py, vx, vy) per trajectory, aligned
            with ``trajectories`` (NaN rows where missing); ``None`` for ``ideal``.
    """

    p_prev: torch.Tensor
    v_prev: torch.Tensor
    p: torch.Tensor
    episode: torch.Tensor
    trajectories: list[torch.Tensor]
    episodes: int
    seed: int
    sensing: str = "ideal"
    sensed_p_prev: torch.Tensor | None = None
    sensed_v_prev: torch.Tensor | None = None
    sensed_p: torch.Tensor | None = None
    sensed_trajectories: list[torch.Tensor] | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return int(self.p.shape[0])

    @property
    def z(self) -> torch.Tensor:
        """``[M, 6]`` clean (true) DAE inputs (p_{t-1}, v_{t-1}, p_t)."""
        return torch.cat([self.p_prev, self.v_prev, self.p], -1)

    @property
    def received(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The received (p_{t-1}, v_{t-1}, p_t), ``[M, 2]`` each (the truth for ``ideal``; NaN where missing)."""
        if self.sensed_p is None:
            return self.p_prev, self.v_prev, self.p
        return self.sensed_p_prev, self.sensed_v_prev, self.sensed_p

    @property
    def received_trajectories(self) -> list[torch.Tensor]:
        """Received (p, v) per trajectory (the true ones for ``ideal``)."""
        return self.trajectories if self.sensed_trajectories is None else self.sensed_trajectories

    def sensed_ok(self, *which: str) -> torch.Tensor:
        """``[M]`` bool: samples whose received ``which`` (of ``"p_prev"``, ``"v_prev"``, ``"p"``) are all finite.

        All True for ``ideal``. The fits keep only these samples: a missing
        measurement is dropped from the fit, never read as a zero.
        """
        names = ("p_prev", "v_prev", "p")
        bad = [w for w in which if w not in names]
        if bad or not which:
            raise ValueError(f"sensed_ok needs some of {names}, got {which!r}")
        ok = torch.ones(len(self), dtype=torch.bool)
        if self.sensed_p is None:
            return ok
        for w, t in zip(names, self.received):
            if w in which:
                ok &= torch.isfinite(t).all(-1)
        return ok

    def summary(self) -> dict:
        out = {"samples": len(self), "episodes": self.episodes, "trajectories": len(self.trajectories),
               "seed": self.seed}
        if self.sensed_p is not None:
            out["sensing"] = self.sensing
            out["sensed_missing"] = {w: int((~self.sensed_ok(w)).sum()) for w in ("p_prev", "v_prev", "p")}
        return out


def collect_orca_data(
    samples: int = 138_500,
    *,
    seed: int = 0,
    obstacles: tuple[int, int] = (1, 10),
    batch_size: int = 32,
    chunk_steps: int = 100,
    robot_visible: bool = False,
    sensing: str = "ideal",
    robots: int = 1,
    robot_planner: str | None = None,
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
        sensing: a sensing preset name (docs/sensing.md). Not ``ideal``: the env
            runs with ``make_sensing(sensing, seed=data_sensing_seed(seed))`` and
            the received values are recorded too (NaN where missing).
        robots: learned robots per episode (Algorithm 2, docs/teams.md). With K > 1
            every robot's view gives samples, so the other robots' motion (abrupt
            velocity changes between the 81 discrete actions, which ORCA agents do
            not make) is in the data beside the ORCA obstacles'. Needs ``robot_planner``.
        robot_planner: a planner checkpoint (``checkpoints/crit_lstm_team.pt``) whose
            greedy one-step lookahead drives the robots instead of the ORCA robot.
            The per-obstacle ``trajectories`` (PID-Piper's windows) are only
            collected with the ORCA robot (``robot_planner`` None).

    Raises:
        ConfigError: an unknown sensing preset (the message names it).
    """
    if samples < 1 or batch_size < 1 or chunk_steps < 2:
        raise ValueError(
            f"samples and batch_size must be >= 1 and chunk_steps >= 2, got {samples}, {batch_size}, {chunk_steps}"
        )
    from ..errors import ConfigError
    from ..sensing import PRESETS, check_sensing, make_sensing

    if not isinstance(sensing, str) or sensing not in PRESETS:
        raise ConfigError(f"sensing={sensing!r} must be a sensing preset name; valid: {', '.join(PRESETS)}")
    sensing = check_sensing(sensing)
    if isinstance(robots, bool) or not isinstance(robots, int) or not 1 <= robots <= 16:
        raise ConfigError(f"robots={robots!r} must be an integer in [1, 16]")
    if obstacles[1] == 0 and robots == 1:
        raise ConfigError(f"obstacles={tuple(obstacles)} with one robot gives no samples (a robot's view holds the "
                          "obstacles and the other robots)")
    if robots > 1 and robot_planner is None:
        raise ConfigError(f"robots={robots} learned robots need robot_planner (a planner checkpoint); "
                          "the ORCA robot is a single robot")
    if robot_planner is None:
        env = CrowdNavEnv(batch_size=batch_size, obstacles=obstacles, seed=seed, action_mode="velocity",
                          robot_visible=robot_visible)
        policy = OrcaPolicy(dt=env.dt)
    else:
        from ..models.checkpoints import load_planner
        from ..planning.lookahead import LookaheadPolicy

        env = CrowdNavEnv(batch_size=batch_size, obstacles=obstacles, seed=seed, action_mode="discrete",
                          robot_visible=robot_visible, **({"num_robots": robots} if robots > 1 else {}))
        policy = LookaheadPolicy(load_planner(robot_planner)[0])
    keep_trajectories = robot_planner is None
    transforms = make_sensing(sensing, seed=data_sensing_seed(seed))
    sensed = transforms is not None
    if sensed:
        from torchrl.envs import TransformedEnv

        env = TransformedEnv(env, transforms)
    cols: dict[str, list[torch.Tensor]] = {"p_prev": [], "v_prev": [], "p": [], "episode": []}
    if sensed:
        cols.update(s_p_prev=[], s_v_prev=[], s_p=[])
    trajectories: list[torch.Tensor] = []
    sensed_trajectories: list[torch.Tensor] = []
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
            cols["episode"].append(ep.reshape(*ep.shape, *([1] * (mask.dim() - 2))).expand(mask.shape)[mask])
            if sensed:  # received at t-1 (the frame's root observation) and at t (its next observation)
                cols["s_p_prev"].append(td.get(keys.OBS_POS)[mask])
                cols["s_v_prev"].append(td.get(keys.OBS_VEL)[mask])
                cols["s_p"].append(nxt.get(keys.OBS_POS)[mask])
            total += int(mask.sum())
            if not keep_trajectories:
                continue
            trajectories.extend(_trajectories(td, done))
            if sensed:
                sensed_trajectories.extend(_trajectories(td, done, keys.OBS_POS, keys.OBS_VEL))
    data = {k: torch.cat(v) for k, v in cols.items()}
    out = OrcaData(data["p_prev"].float(), data["v_prev"].float(), data["p"].float(), data["episode"],
                   trajectories, episode_base, seed)
    if sensed:
        out.sensing = sensing
        out.sensed_p_prev, out.sensed_v_prev = data["s_p_prev"].float(), data["s_v_prev"].float()
        out.sensed_p = data["s_p"].float()
        out.sensed_trajectories = sensed_trajectories
    return out


def _trajectories(td, done: torch.Tensor, pos_key: str = keys.TRUE_POS,
                  vel_key: str = keys.TRUE_VEL) -> list[torch.Tensor]:
    """Per-(episode, obstacle) (p, v) sequences of ``pos_key``/``vel_key`` from one rollout chunk ``[B, T]``."""
    out = []
    B, T = done.shape
    root_pos, root_vel = td.get(pos_key), td.get(vel_key)
    nxt = td.get("next")
    next_pos, next_vel = nxt.get(pos_key), nxt.get(vel_key)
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
