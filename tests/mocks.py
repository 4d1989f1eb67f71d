"""A tiny batched env for the transform tests (attacks, defenses, the deployable defense).

Obstacles move in uniform motion, p_t = p_0 + t dt v, so p_t = p_{t-1} + dt v_t holds exactly;
padding rows hold ``pad`` everywhere, so any write to them shows. It writes the ground-truth keys
like the real env (``TRUE_PREV_*`` equal to t at reset; ``TRUE_PREV_VEL`` is 0 there).
"""
from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_daecrit import keys as K

__all__ = ["LinearMockCrowd", "feed_frames"]


class LinearMockCrowd(EnvBase):
    """Batched mock crowd; observation leading dims ``[B]`` (``num_robots=1``) or ``[B, R]``.

    Args:
        batch_size, n: rows and obstacle slots per row.
        num_robots: robots per row (each sees the same obstacles).
        lengths: per-row episode lengths (steps until done); None: never done.
        seed: scene generator seed (positions in [-4, 4]^2, velocities in [-1, 1]^2).
        pad: value of every padding-row entry.
        min_padding: padding slots at least (the real-obstacle count is drawn in 1..n - min_padding).
        dt: time step.
        reward: reward of every step.
    """

    def __init__(self, batch_size: int = 4, n: int = 4, num_robots: int = 1, lengths=None, seed: int = 0,
                 pad: float = 77.0, min_padding: int = 1, dt: float = 0.25, reward: float = 0.0):
        super().__init__(batch_size=torch.Size([batch_size]))
        self.n, self.R, self.dt, self.pad, self.reward = n, num_robots, dt, float(pad), float(reward)
        self.min_padding = min_padding
        self.b = b = (batch_size,) if num_robots == 1 else (batch_size, num_robots)
        self.lengths = None if lengths is None else torch.tensor(lengths)
        self.rng = torch.Generator().manual_seed(seed)
        self.p0 = torch.zeros(*b, n, 2)
        self.v = torch.zeros(*b, n, 2)
        self.mask = torch.zeros(*b, n, dtype=torch.bool)
        self.t = torch.zeros(batch_size, dtype=torch.int64)
        obs = {
            K.ROBOT_STATE: Unbounded(shape=(*b, 9)),
            K.OBS_POS: Unbounded(shape=(*b, n, 2)),
            K.OBS_VEL: Unbounded(shape=(*b, n, 2)),
            K.OBS_RADIUS: Unbounded(shape=(*b, n)),
            K.OBS_MASK: Binary(n=n, shape=(*b, n), dtype=torch.bool),
            K.STEP_COUNT: Unbounded(shape=(*b, 1), dtype=torch.int64),
            **{k: Unbounded(shape=(*b, n, 2)) for k in K.TRUTH_KEYS},
        }
        self.observation_spec = Composite(obs, shape=self.batch_size)
        self.action_spec = Unbounded(shape=(*b, 2))
        self.reward_spec = Unbounded(shape=(*b, 1))
        self.done_spec = Composite(
            {k: Categorical(2, shape=(batch_size, 1), dtype=torch.bool) for k in (K.DONE, K.TERMINATED, K.TRUNCATED)},
            shape=self.batch_size,
        )

    def _set_seed(self, seed):
        self.rng = torch.Generator().manual_seed(0 if seed is None else int(seed))

    def _bcast(self, x: torch.Tensor, extra: int = 2) -> torch.Tensor:
        """``[B]`` -> ``[B, (1,) ..., 1 x extra]`` against the leading dims."""
        return x.reshape(-1, *([1] * (len(self.b) - 1 + extra)))

    def _obs(self) -> TensorDict:
        t, m3 = self._bcast(self.t).float(), self.mask.unsqueeze(-1)
        pos = self.p0 + self.v * t * self.dt
        prev = self.p0 + self.v * (t - 1).clamp_min(0) * self.dt
        vel = self.v
        prev_vel = torch.where(t > 0, vel, torch.zeros_like(vel))
        pad = lambda x: torch.where(m3, x, torch.full_like(x, self.pad))  # noqa: E731
        step = self._bcast(self.t, 0).expand(*self.b).unsqueeze(-1).clone()
        robot = torch.zeros(*self.b, 9)
        robot[..., K.RS_PY] = -4.0 + self._bcast(self.t, 0).float() * 0.25
        if self.lengths is None:
            done = torch.zeros(self.batch_size[0], 1, dtype=torch.bool)
        else:
            done = (self.t >= self.lengths).unsqueeze(-1)
        return TensorDict(
            {
                K.ROBOT_STATE: robot,
                K.OBS_POS: pad(pos), K.OBS_VEL: pad(vel), K.OBS_RADIUS: torch.full((*self.b, self.n), 0.3),
                K.OBS_MASK: self.mask.clone(), K.STEP_COUNT: step,
                K.TRUE_POS: pad(pos), K.TRUE_VEL: pad(vel), K.TRUE_PREV_POS: pad(prev), K.TRUE_PREV_VEL: pad(prev_vel),
                K.DONE: done, K.TERMINATED: done.clone(), K.TRUNCATED: torch.zeros_like(done),
            },
            batch_size=self.batch_size,
        )

    def _reset(self, td, **kw):
        rows = torch.ones(self.batch_size[0], dtype=torch.bool)
        if td is not None and "_reset" in td.keys():
            rows = td.get("_reset").reshape(-1)
        for r in rows.nonzero().flatten().tolist():
            self.p0[r] = torch.rand(self.p0[r].shape, generator=self.rng) * 8 - 4
            self.v[r] = torch.rand(self.v[r].shape, generator=self.rng) * 2 - 1
            count = int(torch.randint(1, self.n + 1 - self.min_padding, (1,), generator=self.rng))
            self.mask[r] = False
            self.mask[r][..., :count] = True
            self.t[r] = 0
        return self._obs()

    def _step(self, td):
        self.t = self.t + 1
        out = self._obs()
        out.set(K.REWARD, torch.full((*self.b, 1), self.reward))
        return out


def feed_frames(defense, frames: list) -> list:
    """Run ``defense`` over observation frames offline: reset on the first, steps after; the outputs."""
    out, state = [], None
    for i, td in enumerate(frames):
        td = td.clone()
        res = defense._reset(td.empty(), td) if i == 0 else defense._step(state, td)
        out.append(res.clone())
        state = res
    return out
