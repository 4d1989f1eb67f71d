"""``CrowdNavEnv``: a batched CrowdNav-style crowd-navigation env as a TorchRL ``EnvBase``.

Semantics follow CrowdNav (Sec. VII-A; the rules are listed in docs/crowdnav-equivalence.md):

* dt = 0.25 s; timeout when ``time >= time_limit - 1`` (25 s limit -> at most 97
  steps), checked before collision and goal;
* each step: the robots' commanded velocities and the obstacles' ORCA velocities
  are computed from the current state; then collision (closest distance along
  the relative-motion segment, with the robot's commanded velocity and each
  obstacle's *current* velocity), goal (``|p + a dt - g| < radius``) and timeout
  are checked; then every agent moves, terminal step included;
* the reward is the paper's (``torchrl_daecrit.reward``).

Layout: ``batch_size = [B]``. With ``num_robots = K > 1`` (the paper's Algorithm
2) every per-robot key carries a robot dim after the batch dim (observations
``[B, K, N, ...]``, action ``[B, K]``, reward ``[B, K, 1]``); ``done`` stays
``[B, 1]`` and becomes True when every robot has finished (reached, collided or
timed out). A finished robot is parked where it stopped (velocity 0) and stays
visible to the other robots; its later actions are ignored. A finished episode
is frozen: further steps change nothing until the row is reset.

Each robot sees the other robots first, then the ORCA obstacles (``N = K - 1 +
n_max`` rows, padded, ``OBS_MASK`` marks the real ones). The truth is written
under ``TRUE_*`` keys for attacks, oracle defenses and metrics; planners must not
read them.
"""
from __future__ import annotations

import collections
import math
from typing import Iterable, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .. import keys as K
from ..errors import ConfigError
from ..geometry import min_distance_over_step
from ..actions import holonomic_action_set
from ..reward import REWARD_FORMS, RewardConfig, step_reward
from .orca import ObstacleOrca, check_orca_backend, preferred_velocity
from .scenarios import CASE_MODES, SCENARIOS, Scenario, crowdnav_case, training_case

__all__ = ["CrowdNavEnv", "ACTION_MODES", "MAX_OBSTACLES"]

ACTION_MODES = ("discrete", "velocity")
MAX_OBSTACLES = 64
ROBOT_RADIUS = 0.3
V_PREF = 1.0


def _as_range(obstacles) -> tuple[int, int]:
    if isinstance(obstacles, int) and not isinstance(obstacles, bool):
        return obstacles, obstacles
    try:
        lo, hi = obstacles
        lo_i, hi_i = int(lo), int(hi)
    except (TypeError, ValueError):
        raise ConfigError(f"obstacles must be an int or a (lo, hi) pair, got {obstacles!r}") from None
    if lo_i != lo or hi_i != hi:
        raise ConfigError(f"obstacles must be whole numbers, got {obstacles!r}")
    return lo_i, hi_i


def _as_batch(batch_size) -> int:
    """The number of parallel episodes B from ``B``, ``[B]``, ``(B,)`` or ``torch.Size([B])``."""
    b = batch_size
    if isinstance(b, (list, tuple, torch.Size)):
        if len(b) != 1:
            extra = " (the robots are not a batch dim: pass num_robots=K)" if len(b) == 2 else ""
            raise ConfigError(f"batch_size must be B or [B] (one dim), got {batch_size!r}{extra}")
        b = b[0]
    if isinstance(b, torch.Tensor) and b.dim() == 0 and not b.is_floating_point():
        b = int(b)
    if not isinstance(b, (int, np.integer)) or isinstance(b, (bool, np.bool_)) or b < 1:
        raise ConfigError(f"batch_size must be a positive int B or [B], got {batch_size!r}")
    return int(b)


class CrowdNavEnv(EnvBase):
    """Batched crowd navigation among ORCA obstacles (circle or square crossing).

    Args:
        batch_size: number of parallel episodes B: an int ``B``, or TorchRL's ``[B]``,
            ``(B,)`` or ``torch.Size([B])``. The env's ``batch_size`` is always ``[B]``;
            with ``num_robots = K > 1`` the robot dim is not a batch dim (pass
            ``num_robots``, not ``batch_size=[B, K]``).
        obstacles: obstacle count per episode, an int or an inclusive ``(lo, hi)``
            range drawn uniformly per episode (default 1..10).
        n_max: padded obstacle slots (default ``hi``); at most ``MAX_OBSTACLES``.
        scenario: ``"circle_crossing"`` (radius 4) or ``"square_crossing"`` (width 10).
        num_robots: K learned robots (1 = the paper's single robot).
        robot_visible: whether ORCA obstacles see and avoid the robots (default
            False, as in the paper's simulator).
        action_mode: ``"discrete"`` (index into the 81-action set) or
            ``"velocity"`` (a velocity ``[.., 2]``, for ORCA and other baselines).
        include_stop: 81 actions (True) or 80 (False).
        reward_form: ``"paper"`` or ``"crowdnav"`` discomfort term.
        case_mode: how episodes without a queued case are drawn: ``"ours"``
            (seeded ``training_case`` stream) or ``"crowdnav"`` (CrowdNav's test
            case i = 0, 1, ... with legacy seed 1000 + i).
        time_limit, dt: CrowdNav's 25 s and 0.25 s.
        seed: seed of the episode stream (``set_seed`` changes it).
        orca_backend: the obstacles' ORCA: ``"pyrvo"`` (RVO2 C++, one simulator
            per row; default) or ``"torch"`` (the same algorithm in float64, all
            rows at once; see docs/env.md).

    Examples:
        >>> env = CrowdNavEnv(batch_size=4, obstacles=(1, 5), seed=0)
        >>> td = env.rollout(10, break_when_any_done=False)
        >>> td["next", "reward"].shape
        torch.Size([4, 10, 1])
    """

    def __init__(
        self,
        batch_size: int | Sequence[int] | torch.Size = 1,
        obstacles: int | tuple[int, int] = (1, 10),
        n_max: int | None = None,
        scenario: str = "circle_crossing",
        num_robots: int = 1,
        robot_visible: bool = False,
        action_mode: str = "discrete",
        include_stop: bool = True,
        reward_form: str = "paper",
        case_mode: str = "ours",
        time_limit: float = 25.0,
        dt: float = 0.25,
        seed: int | None = None,
        device: str | torch.device = "cpu",
        orca_backend: str = "pyrvo",
    ):
        check_orca_backend(orca_backend)
        lo, hi = _as_range(obstacles)
        if lo < 0 or hi < lo:
            raise ConfigError(f"obstacle range ({lo}, {hi}) is invalid: need 0 <= lo <= hi")
        n_max = hi if n_max is None else int(n_max)
        if n_max < hi or n_max > MAX_OBSTACLES:
            raise ConfigError(f"n_max={n_max} must be within [{hi}, {MAX_OBSTACLES}] for obstacles ({lo}, {hi})")
        batch_size = _as_batch(batch_size)
        if not isinstance(num_robots, int) or isinstance(num_robots, bool) or num_robots < 1:
            raise ConfigError(f"num_robots must be a positive int, got {num_robots!r}")
        if scenario not in SCENARIOS:
            raise ConfigError(f"unknown scenario {scenario!r}; valid: {', '.join(SCENARIOS)}")
        if action_mode not in ACTION_MODES:
            raise ConfigError(f"unknown action_mode {action_mode!r}; valid: {', '.join(ACTION_MODES)}")
        if reward_form not in REWARD_FORMS:
            raise ConfigError(f"unknown reward_form {reward_form!r}; valid: {', '.join(REWARD_FORMS)}")
        if case_mode not in CASE_MODES:
            raise ConfigError(f"unknown case_mode {case_mode!r}; valid: {', '.join(CASE_MODES)}")
        if not (dt > 0 and math.isfinite(dt)) or not (time_limit > 0 and math.isfinite(time_limit)):
            raise ConfigError(f"dt={dt!r} and time_limit={time_limit!r} must be positive and finite")
        super().__init__(batch_size=torch.Size([batch_size]), device=device)
        self.B, self.K, self.M = batch_size, num_robots, n_max
        self.N = num_robots - 1 + n_max
        self.obstacle_range = (lo, hi)
        self.scenario = scenario
        self.robot_visible = bool(robot_visible)
        self.action_mode = action_mode
        self.case_mode = case_mode
        self.dt = float(dt)
        self.time_limit = float(time_limit)
        self.reward_cfg = RewardConfig(form=reward_form)
        self.action_set = holonomic_action_set(V_PREF, include_stop, dtype=torch.float64)
        self.num_actions = int(self.action_set.shape[0])
        # Step index at which CrowdNav declares a timeout (global_time >= limit - 1).
        self.timeout_step = math.ceil((self.time_limit - 1.0) / self.dt - 1e-9)
        self._queue: collections.deque[Scenario] = collections.deque()
        self._seed = 0 if seed is None else int(seed)
        self._episode_counter = 0
        self.orca_backend = orca_backend
        self._orca = ObstacleOrca(
            batch_size, self.dt, backend=orca_backend, n_max=self.M, num_robots=self.K if self.robot_visible else 0
        )
        # Others-index: for robot i, the agents it sees (robots j != i, then obstacles).
        idx = [[j for j in range(self.K) if j != i] + list(range(self.K, self.K + self.M)) for i in range(self.K)]
        self._view_idx = torch.tensor(idx, dtype=torch.long).reshape(self.K, self.N)
        self._alloc_state()
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _rshape(self, *tail: int) -> tuple[int, ...]:
        """Shape of a per-robot key: [B, *tail] (K = 1) or [B, K, *tail]."""
        return (self.B, *tail) if self.K == 1 else (self.B, self.K, *tail)

    def _make_specs(self) -> None:
        B, N = self.B, self.N
        flag = lambda: Categorical(2, shape=self._rshape(1), dtype=torch.bool)  # noqa: E731
        obs = dict(
            {
                K.ROBOT_STATE: Unbounded(shape=self._rshape(9)),
                K.OBS_POS: Unbounded(shape=self._rshape(N, 2)),
                K.OBS_VEL: Unbounded(shape=self._rshape(N, 2)),
                K.OBS_RADIUS: Unbounded(shape=self._rshape(N)),
                K.OBS_MASK: Binary(n=N, shape=self._rshape(N), dtype=torch.bool),
                K.STEP_COUNT: Unbounded(shape=self._rshape(1), dtype=torch.int64),
                K.EPISODE_TIME: Unbounded(shape=self._rshape(1)),
                K.D_MIN: Unbounded(shape=self._rshape(1)),
                K.SUCCESS: flag(),
                K.COLLISION: flag(),
                K.TIMEOUT: flag(),
            },
            **{k: Unbounded(shape=self._rshape(N, 2)) for k in K.TRUTH_KEYS},
        )
        self.observation_spec = Composite(obs, shape=(B,))
        if self.action_mode == "discrete":
            self.action_spec = Categorical(self.num_actions, shape=self._rshape(), dtype=torch.int64)
        else:
            self.action_spec = Bounded(low=-V_PREF, high=V_PREF, shape=self._rshape(2))
        self.reward_spec = Unbounded(shape=self._rshape(1))
        self.done_spec = Composite(
            {
                K.DONE: Categorical(2, shape=(B, 1), dtype=torch.bool),
                K.TERMINATED: Categorical(2, shape=(B, 1), dtype=torch.bool),
                K.TRUNCATED: Categorical(2, shape=(B, 1), dtype=torch.bool),
            },
            shape=(B,),
        )

    # ------------------------------------------------------------------ state
    def _alloc_state(self) -> None:
        B, Kr, M = self.B, self.K, self.M
        f64 = dict(dtype=torch.float64)
        self._robot_pos = torch.zeros(B, Kr, 2, **f64)
        self._robot_vel = torch.zeros(B, Kr, 2, **f64)
        self._robot_goal = torch.zeros(B, Kr, 2, **f64)
        self._robot_prev_pos = torch.zeros(B, Kr, 2, **f64)
        self._robot_prev_vel = torch.zeros(B, Kr, 2, **f64)
        self._obs_pos_np = np.zeros((B, M, 2))
        self._obs_vel_np = np.zeros((B, M, 2))
        self._obs_pos = torch.from_numpy(self._obs_pos_np)
        self._obs_vel = torch.from_numpy(self._obs_vel_np)
        self._obs_goal = torch.zeros(B, M, 2, **f64)
        self._obs_prev_pos = torch.zeros(B, M, 2, **f64)
        self._obs_prev_vel = torch.zeros(B, M, 2, **f64)
        self._obs_mask = torch.zeros(B, M, dtype=torch.bool)
        self._step_count = torch.zeros(B, dtype=torch.int64)
        self._robot_done = torch.zeros(B, Kr, dtype=torch.bool)
        self._success = torch.zeros(B, Kr, dtype=torch.bool)
        self._collision = torch.zeros(B, Kr, dtype=torch.bool)
        self._timeout = torch.zeros(B, Kr, dtype=torch.bool)
        self._d_min = torch.full((B, Kr), math.inf, **f64)
        self._radius = ROBOT_RADIUS

    # ------------------------------------------------------------------ cases
    def queue_cases(self, cases: Iterable[Scenario]) -> None:
        """Queue scenarios: the next row resets (in row order) take them first.

        Each case must have ``num_robots`` robots and at most ``n_max`` obstacles.
        """
        cases = list(cases)
        for c in cases:
            if c.num_robots != self.K:
                raise ConfigError(f"case has {c.num_robots} robots, env has num_robots={self.K}")
            if c.num_obstacles > self.M:
                raise ConfigError(f"case has {c.num_obstacles} obstacles, more than n_max={self.M}")
        self._queue.extend(cases)

    def clear_queue(self) -> None:
        self._queue.clear()

    def _next_case(self) -> Scenario:
        if self._queue:
            return self._queue.popleft()
        e = self._episode_counter
        self._episode_counter += 1
        lo, hi = self.obstacle_range
        if self.case_mode == "crowdnav":
            count = hi if lo == hi else int(np.random.default_rng([self._seed, e]).integers(lo, hi + 1))
            return crowdnav_case(e, count, self.K, self.scenario)
        return training_case(self._seed, e, self.obstacle_range, self.K, self.scenario)

    def _set_seed(self, seed: int | None) -> None:
        self._seed = 0 if seed is None else int(seed)
        self._episode_counter = 0

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            rows = tensordict.get("_reset").reshape(self.B, -1).any(-1).nonzero().flatten().tolist()
        else:
            rows = list(range(self.B))
        for b in rows:
            self._reset_row(b, self._next_case())
        return self._observation(reset=True)

    def _reset_row(self, b: int, case: Scenario) -> None:
        m = case.num_obstacles
        rp = torch.from_numpy(case.robot_pos)
        self._robot_pos[b] = rp
        self._robot_prev_pos[b] = rp
        self._robot_goal[b] = torch.from_numpy(case.robot_goal)
        self._robot_vel[b] = 0.0
        self._robot_prev_vel[b] = 0.0
        self._obs_pos_np[b] = 0.0
        self._obs_pos_np[b, :m] = case.obstacle_pos
        self._obs_vel_np[b] = 0.0
        self._obs_goal[b] = 0.0
        self._obs_goal[b, :m] = torch.from_numpy(case.obstacle_goal)
        self._obs_prev_pos[b] = self._obs_pos[b]
        self._obs_prev_vel[b] = 0.0
        self._obs_mask[b] = False
        self._obs_mask[b, :m] = True
        self._step_count[b] = 0
        self._robot_done[b] = False
        self._success[b] = False
        self._collision[b] = False
        self._timeout[b] = False
        self._d_min[b] = math.inf
        self._orca.reset_row(b, case.obstacle_pos, case.robot_pos if self.robot_visible else None)

    # ------------------------------------------------------------------ step
    def _action_velocity(self, action: torch.Tensor) -> torch.Tensor:
        """Validate the action and map it to velocities ``[B, K, 2]`` (float64)."""
        if self.action_mode == "discrete":
            expected = self._rshape()
            if tuple(action.shape) != expected:
                raise ValueError(f"action has shape {tuple(action.shape)}, expected {expected}")
            if action.is_floating_point():
                if not torch.isfinite(action).all() or (action != action.round()).any():
                    bad = action[~torch.isfinite(action) | (action != action.round())].flatten()[0].item()
                    raise ValueError(f"action index {bad!r} is not an integer in [0, {self.num_actions - 1}]")
            a = action.long()
            if (a < 0).any() or (a >= self.num_actions).any():
                bad = a[(a < 0) | (a >= self.num_actions)].flatten()[0].item()
                raise ValueError(f"action index {bad} is out of range [0, {self.num_actions - 1}]")
            vel = self.action_set[a.reshape(self.B, self.K)]
        else:
            expected = self._rshape(2)
            if tuple(action.shape) != expected:
                raise ValueError(f"velocity action has shape {tuple(action.shape)}, expected {expected}")
            if not torch.isfinite(action).all():
                bad = action[~torch.isfinite(action)].flatten()[0].item()
                raise ValueError(f"velocity action contains a non-finite value {bad!r}")
            vel = action.to(torch.float64).reshape(self.B, self.K, 2)
            speed = torch.linalg.vector_norm(vel, dim=-1, keepdim=True)
            too_fast = speed > V_PREF * (1 + 1e-6)
            vel = torch.where(too_fast, vel * (V_PREF / speed.clamp_min(1e-12)), vel)
        return vel

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        vel = self._action_velocity(tensordict.get(K.ACTION))  # validates before any change
        active_env = ~self._robot_done.all(-1)  # [B]
        active = ~self._robot_done  # [B, K]
        vel = torch.where(active.unsqueeze(-1), vel, torch.zeros_like(vel))
        rows = active_env.nonzero().flatten().tolist()

        # 1. Obstacles' ORCA velocities from the current state (applied after the checks).
        new_pos_np = self._obs_pos_np.copy()
        new_vel_np = self._obs_vel_np.copy()
        if rows and self.M:
            pref = preferred_velocity(self._obs_pos, self._obs_goal)
            rp = self._robot_pos if self.robot_visible else None
            rv = vel if self.robot_visible else None
            self._orca.step(rows, pref, rp, rv, new_pos_np, new_vel_np)

        # 2. Collision and discomfort along the step (commanded robot velocity,
        #    obstacles' current velocity), goal and timeout.
        r_sum = 2 * self._radius
        rel_pos = self._obs_pos.unsqueeze(1) - self._robot_pos.unsqueeze(2)  # [B, K, M, 2]
        rel_vel = self._obs_vel.unsqueeze(1) - vel.unsqueeze(2)
        d = min_distance_over_step(rel_pos, rel_vel, self.dt) - r_sum
        d = torch.where(self._obs_mask.unsqueeze(1), d, torch.full_like(d, math.inf))
        d_min = d.min(-1).values if self.M else torch.full((self.B, self.K), math.inf, dtype=torch.float64)
        if self.K > 1:
            rr_pos = self._robot_pos.unsqueeze(1) - self._robot_pos.unsqueeze(2)  # [B, K(self), K(other), 2]
            rr_vel = vel.unsqueeze(1) - vel.unsqueeze(2)
            drr = min_distance_over_step(rr_pos, rr_vel, self.dt) - r_sum
            eye = torch.eye(self.K, dtype=torch.bool)
            drr = torch.where(eye, torch.full_like(drr, math.inf), drr)
            d_min = torch.minimum(d_min, drr.min(-1).values)
        collided = d_min < 0
        reached = torch.linalg.vector_norm(self._robot_pos + vel * self.dt - self._robot_goal, dim=-1) < self._radius
        timed_out = (self._step_count >= self.timeout_step).unsqueeze(-1).expand(self.B, self.K)

        reward = step_reward(reached, collided, d_min, self.dt, self.reward_cfg)
        reward = torch.where(timed_out | ~active, torch.zeros_like(reward), reward)
        new_timeout = timed_out & active
        new_collision = collided & active & ~timed_out
        new_success = reached & active & ~timed_out & ~collided

        # 3. Move everyone (the terminal step moves too, as in CrowdNav).
        act3 = active.unsqueeze(-1)
        self._robot_prev_pos = torch.where(act3, self._robot_pos, self._robot_prev_pos)
        self._robot_prev_vel = torch.where(act3, self._robot_vel, self._robot_prev_vel)
        self._robot_pos = torch.where(act3, self._robot_pos + vel * self.dt, self._robot_pos)
        self._robot_vel = torch.where(act3, vel, self._robot_vel)
        if rows:
            self._obs_prev_pos[rows] = self._obs_pos[rows]
            self._obs_prev_vel[rows] = self._obs_vel[rows]
            self._obs_pos_np[rows] = new_pos_np[rows]
            self._obs_vel_np[rows] = new_vel_np[rows]
        self._step_count = self._step_count + active_env.long()
        self._d_min = torch.where(active, d_min, self._d_min)
        self._success |= new_success
        self._collision |= new_collision
        self._timeout |= new_timeout
        finished = new_success | new_collision | new_timeout
        self._robot_done |= finished
        # Parked robots keep zero velocity.
        self._robot_vel = torch.where(self._robot_done.unsqueeze(-1), torch.zeros_like(self._robot_vel), self._robot_vel)

        out = self._observation(reset=False)
        out.set(K.REWARD, reward.reshape(self._rshape(1)))
        return out

    # ------------------------------------------------------------------ obs
    def _observation(self, reset: bool) -> TensorDictBase:
        B, Kr, N = self.B, self.K, self.N
        f32 = torch.float32
        radius = torch.full((B, Kr), self._radius, dtype=torch.float64)
        v_pref = torch.full((B, Kr), V_PREF, dtype=torch.float64)
        theta = torch.full((B, Kr), math.pi / 2, dtype=torch.float64)
        robot_state = torch.cat(
            [self._robot_pos, self._robot_vel, radius.unsqueeze(-1), self._robot_goal, v_pref.unsqueeze(-1), theta.unsqueeze(-1)],
            dim=-1,
        )
        idx = self._view_idx

        def view(robot_part: torch.Tensor, obs_part: torch.Tensor) -> torch.Tensor:
            agents = torch.cat([robot_part, obs_part], dim=1)  # [B, K + M, ...]
            return agents[:, idx]  # [B, K, N, ...]

        pos = view(self._robot_pos, self._obs_pos)
        vel = view(self._robot_vel, self._obs_vel)
        prev_pos = view(self._robot_prev_pos, self._obs_prev_pos)
        prev_vel = view(self._robot_prev_vel, self._obs_prev_vel)
        mask = view(torch.ones(B, Kr, dtype=torch.bool), self._obs_mask)
        radii = torch.full((B, Kr, N), self._radius, dtype=f32)
        step = self._step_count.reshape(B, 1, 1).expand(B, Kr, 1)
        done = self._robot_done.all(-1, keepdim=True)
        truncated = done & self._timeout.any(-1, keepdim=True)
        sq = (lambda t: t.squeeze(1)) if Kr == 1 else (lambda t: t)  # noqa: E731
        pos32 = pos.to(f32)
        vel32 = vel.to(f32)
        data = {
            K.ROBOT_STATE: sq(robot_state.to(f32)),
            K.OBS_POS: sq(pos32),
            K.OBS_VEL: sq(vel32),
            K.OBS_RADIUS: sq(radii),
            K.OBS_MASK: sq(mask),
            K.STEP_COUNT: sq(step.clone()),
            K.EPISODE_TIME: sq((step * self.dt).to(f32)),
            K.D_MIN: sq(self._d_min.unsqueeze(-1).to(f32)),
            K.SUCCESS: sq(self._success.unsqueeze(-1).clone()),
            K.COLLISION: sq(self._collision.unsqueeze(-1).clone()),
            K.TIMEOUT: sq(self._timeout.unsqueeze(-1).clone()),
            K.TRUE_POS: sq(pos32.clone()),
            K.TRUE_VEL: sq(vel32.clone()),
            K.TRUE_PREV_POS: sq(prev_pos.to(f32)),
            K.TRUE_PREV_VEL: sq(prev_vel.to(f32)),
            K.DONE: done.clone(),
            K.TERMINATED: done & ~truncated,
            K.TRUNCATED: truncated,
        }
        return TensorDict(data, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ helpers
    @property
    def num_obstacles(self) -> torch.Tensor:
        """Real obstacle count per row ``[B]``."""
        return self._obs_mask.sum(-1)

    def true_state(self) -> dict[str, torch.Tensor]:
        """A copy of the world state (float64): for rendering and tests."""
        return {
            "robot_pos": self._robot_pos.clone(),
            "robot_vel": self._robot_vel.clone(),
            "robot_goal": self._robot_goal.clone(),
            "obstacle_pos": self._obs_pos.clone(),
            "obstacle_vel": self._obs_vel.clone(),
            "obstacle_goal": self._obs_goal.clone(),
            "obstacle_mask": self._obs_mask.clone(),
            "step_count": self._step_count.clone(),
        }
