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
timed out). A finished robot reports the velocity it moved with on its terminal
step, then is parked where it stopped (velocity 0 from its next step on) and stays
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
from ..actions import holonomic_action_set
from ..reward import REWARD_FORMS, RewardConfig, step_reward
from .orca import ObstacleOrca, check_orca_backend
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
        expose_next_state: PRIVILEGED (reads ground truth): also write the obstacles' true
            next state ``TRUE_NEXT_POS`` / ``TRUE_NEXT_VEL``, the simulator's own next ORCA step,
            for the privileged lookahead modes (docs/planner.md "Lookahead modes"). That step is
            taken when the observation is built and reused by the next ``step`` (each simulator
            still steps once per env step: the same trajectories). Needs obstacles blind to the
            robot (``robot_visible=False``) and one robot, so that the step does not depend on
            the robots' actions.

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
        expose_next_state: bool = False,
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
        self._action_set_np = self.action_set.numpy()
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
        self._view_idx = np.asarray(idx, dtype=np.int64).reshape(self.K, self.N)
        self._on_cpu = self.device is None or self.device.type == "cpu"
        self._alloc_state()
        self.expose_next_state = bool(expose_next_state)
        if self.expose_next_state and (self.robot_visible or self.K > 1):
            raise ConfigError(
                f"expose_next_state=True needs robot_visible=False and num_robots=1 (got robot_visible="
                f"{self.robot_visible}, num_robots={self.K}): the obstacles' next step would depend on the robots' actions"
            )
        # The next ORCA step of every row ([B, M, 2] float64) and which rows must (re)take it.
        self._next = {"pos": np.zeros((batch_size, n_max, 2)), "vel": np.zeros((batch_size, n_max, 2)),
                      "stale": np.ones(batch_size, dtype=bool)}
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
        if self.expose_next_state:
            obs.update({k: Unbounded(shape=self._rshape(N, 2)) for k in K.NEXT_TRUTH_KEYS})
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
        """The world state: numpy arrays (float64 unless noted), one row per episode.

        Every step computes in numpy except the Euclidean norms, which go through
        ``torch.linalg.vector_norm`` (its kernel rounds differently from a numpy
        ``sqrt(x*x + y*y)``); the arithmetic and its order are those of the torch
        implementation this replaced, so trajectories are bit for bit the same.
        """
        B, Kr, M = self.B, self.K, self.M
        # A plain holder: assigning attributes of an EnvBase (an nn.Module) is slow.
        self._w = w = _World()
        w.robot_pos = np.zeros((B, Kr, 2))
        w.robot_vel = np.zeros((B, Kr, 2))
        w.robot_goal = np.zeros((B, Kr, 2))
        w.robot_prev_pos = np.zeros((B, Kr, 2))
        w.robot_prev_vel = np.zeros((B, Kr, 2))
        w.obs_pos = np.zeros((B, M, 2))
        w.obs_vel = np.zeros((B, M, 2))
        w.obs_goal = np.zeros((B, M, 2))
        w.obs_prev_pos = np.zeros((B, M, 2))
        w.obs_prev_vel = np.zeros((B, M, 2))
        w.obs_mask = np.zeros((B, M), dtype=bool)
        w.step_count = np.zeros(B, dtype=np.int64)
        w.robot_done = np.zeros((B, Kr), dtype=bool)
        w.success = np.zeros((B, Kr), dtype=bool)
        w.collision = np.zeros((B, Kr), dtype=bool)
        w.timeout = np.zeros((B, Kr), dtype=bool)
        w.d_min = np.full((B, Kr), math.inf)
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
        self._reset_rows(rows)
        return self._observation()

    def _reset_rows(self, rows: Iterable[int]) -> None:
        """Start a new episode (the next queued or drawn case) in each of ``rows``, in order."""
        for b in rows:
            self._reset_row(b, self._next_case())

    def _reset_row(self, b: int, case: Scenario) -> None:
        w = self._w
        m = case.num_obstacles
        w.robot_pos[b] = case.robot_pos
        w.robot_prev_pos[b] = case.robot_pos
        w.robot_goal[b] = case.robot_goal
        w.robot_vel[b] = 0.0
        w.robot_prev_vel[b] = 0.0
        w.obs_pos[b] = 0.0
        w.obs_pos[b, :m] = case.obstacle_pos
        w.obs_vel[b] = 0.0
        w.obs_goal[b] = 0.0
        w.obs_goal[b, :m] = case.obstacle_goal
        w.obs_prev_pos[b] = w.obs_pos[b]
        w.obs_prev_vel[b] = 0.0
        w.obs_mask[b] = False
        w.obs_mask[b, :m] = True
        w.step_count[b] = 0
        w.robot_done[b] = False
        w.success[b] = False
        w.collision[b] = False
        w.timeout[b] = False
        w.d_min[b] = math.inf
        self._orca.reset_row(b, case.obstacle_pos, case.robot_pos if self.robot_visible else None)
        self._next["stale"][b] = True

    # ------------------------------------------------------------------ step
    def _action_velocity(self, action: torch.Tensor) -> np.ndarray:
        """Validate the action and map it to velocities ``[B, K, 2]`` (a new float64 array)."""
        if self.action_mode == "discrete":
            expected = self._rshape()
            if tuple(action.shape) != expected:
                raise ValueError(f"action has shape {tuple(action.shape)}, expected {expected}")
            if action.is_floating_point():
                if not torch.isfinite(action).all() or (action != action.round()).any():
                    bad = action[~torch.isfinite(action) | (action != action.round())].flatten()[0].item()
                    raise ValueError(f"action index {bad!r} is not an integer in [0, {self.num_actions - 1}]")
            a = action.detach().long().reshape(-1).cpu().numpy()
            if a.min() < 0 or a.max() >= self.num_actions:
                bad = a[(a < 0) | (a >= self.num_actions)][0].item()
                raise ValueError(f"action index {bad} is out of range [0, {self.num_actions - 1}]")
            return self._action_set_np[a].reshape(self.B, self.K, 2)
        expected = self._rshape(2)
        if tuple(action.shape) != expected:
            raise ValueError(f"velocity action has shape {tuple(action.shape)}, expected {expected}")
        if not torch.isfinite(action).all():
            bad = action[~torch.isfinite(action)].flatten()[0].item()
            raise ValueError(f"velocity action contains a non-finite value {bad!r}")
        vel = action.detach().cpu().to(torch.float64).reshape(self.B, self.K, 2)
        speed = torch.linalg.vector_norm(vel, dim=-1, keepdim=True)
        too_fast = speed > V_PREF * (1 + 1e-6)
        return torch.where(too_fast, vel * (V_PREF / speed.clamp_min(1e-12)), vel).numpy()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        reward = self._advance(self._action_velocity(tensordict.get(K.ACTION)))  # validates before any change
        arrays = self._observation_arrays()
        arrays[K.REWARD] = reward.reshape(self._rshape(1))
        return self._to_tensordict(arrays)

    def _advance(self, vel: np.ndarray) -> np.ndarray:
        """One simulator step with the robots' velocities ``vel [B, K, 2]``; the reward ``[B, K]`` (float32).

        ``vel`` is owned by the env from here on (``_action_velocity`` returns a new array).
        """
        B, Kr, M, dt, w = self.B, self.K, self.M, self.dt, self._w
        active = ~w.robot_done  # [B, K]
        all_active = active.all()
        if not all_active:
            vel = np.where(active[..., None], vel, 0.0)
        rows = list(range(B)) if all_active else np.flatnonzero(active.any(-1)).tolist()

        # 1. Obstacles' ORCA velocities from the current state (applied after the checks).
        new_pos = w.obs_pos.copy()
        new_vel = w.obs_vel.copy()
        if self.expose_next_state:  # the step taken when the observation was built (_next_arrays)
            new_pos, new_vel = self._take_next()
        elif rows and M:
            pref = torch.from_numpy(_preferred_velocity(w.obs_pos, w.obs_goal))
            rp = torch.from_numpy(w.robot_pos) if self.robot_visible else None
            rv = torch.from_numpy(vel) if self.robot_visible else None
            self._orca.step(rows, pref, rp, rv, new_pos, new_vel)

        # 2. Collision and discomfort along the step (commanded robot velocity,
        #    obstacles' current velocity), goal and timeout.
        d_min, drr = step_gaps(w, vel, dt, 2 * self._radius)
        if drr is not None:
            d_min = np.minimum(d_min, drr.min(-1))
        collided = d_min < 0
        moved = w.robot_pos + vel * dt
        reached = _norm(moved - w.robot_goal) < self._radius
        timed_out = (w.step_count >= self.timeout_step)[:, None]  # [B, 1]: every robot of the row

        reward = _step_reward(reached, collided, d_min, dt, self.reward_cfg)
        if all_active and not timed_out.any():  # the usual step: no flag to mask
            new_collision, new_success = collided, reached & ~collided
            finished = reached | collided
        else:
            reward = np.where(timed_out | ~active, np.float32(0.0), reward)
            new_timeout = timed_out & active
            new_collision = collided & active & ~timed_out
            new_success = reached & active & ~timed_out & ~collided
            finished = new_success | new_collision | new_timeout
            w.timeout |= new_timeout

        # 3. Move everyone (the terminal step moves too, as in CrowdNav).
        if all_active:
            w.robot_prev_pos, w.robot_prev_vel = w.robot_pos, w.robot_vel
            w.robot_pos, w.robot_vel = moved, vel
        else:
            # A robot parked at an earlier step stays where it is with v = 0 (``vel`` is 0
            # there): its previous state becomes the one it parked with, so that
            # p_t = p_{t-1} + dt v_t holds for parked robots too.
            # A finished episode (no active robot in its row) stays frozen.
            act3, row3 = active[..., None], active.any(-1)[:, None, None]
            w.robot_prev_pos = np.where(row3, w.robot_pos, w.robot_prev_pos)
            w.robot_prev_vel = np.where(row3, w.robot_vel, w.robot_prev_vel)
            w.robot_pos = np.where(act3, moved, w.robot_pos)
            w.robot_vel = np.where(row3, vel, w.robot_vel)
        if len(rows) == B:
            w.obs_prev_pos, w.obs_prev_vel = w.obs_pos, w.obs_vel
            w.obs_pos, w.obs_vel = new_pos, new_vel
        elif rows:
            w.obs_prev_pos[rows] = w.obs_pos[rows]
            w.obs_prev_vel[rows] = w.obs_vel[rows]
            w.obs_pos[rows] = new_pos[rows]
            w.obs_vel[rows] = new_vel[rows]
        w.step_count = w.step_count + (active.any(-1) if not all_active else 1)
        w.d_min = d_min if all_active else np.where(active, d_min, w.d_min)
        w.success |= new_success
        w.collision |= new_collision
        w.robot_done |= finished
        # A robot that finishes on this step reports the velocity it moved with; it parks
        # (v = 0, same position) from its next step on, in the branch above.
        return reward

    # ------------------------------------------------------------------ obs
    def _observation_arrays(self) -> dict[str, np.ndarray]:
        """The observation of the current state, one new numpy array per key (spec shapes and dtypes).

        Nothing returned aliases the env's state or an earlier observation: TorchRL's
        rollout stacks the step outputs, and transforms may write into them.
        """
        B, Kr, N, w = self.B, self.K, self.N, self._w
        f32 = np.float32
        rs = np.empty((B, Kr, 9), dtype=f32)
        rs[..., 0:2] = w.robot_pos
        rs[..., 2:4] = w.robot_vel
        rs[..., 4] = self._radius
        rs[..., 5:7] = w.robot_goal
        rs[..., 7] = V_PREF
        rs[..., 8] = math.pi / 2
        if Kr == 1:  # the robot sees the obstacles only: no gather, no robot dim
            pos, vel = w.obs_pos.astype(f32), w.obs_vel.astype(f32)
            prev_pos, prev_vel = w.obs_prev_pos.astype(f32), w.obs_prev_vel.astype(f32)
            mask = w.obs_mask.copy()
            rs = rs.reshape(B, 9)
            flag_shape = (B, 1)
        else:
            idx = self._view_idx

            def view(robot_part: np.ndarray, obs_part: np.ndarray, dtype=f32) -> np.ndarray:
                agents = np.concatenate([robot_part, obs_part], axis=1)  # [B, K + M, ...]
                return agents[:, idx].astype(dtype, copy=False)  # [B, K, N, ...] (a new array)

            pos = view(w.robot_pos, w.obs_pos)
            vel = view(w.robot_vel, w.obs_vel)
            prev_pos = view(w.robot_prev_pos, w.obs_prev_pos)
            prev_vel = view(w.robot_prev_vel, w.obs_prev_vel)
            mask = view(np.ones((B, Kr), dtype=bool), w.obs_mask, dtype=bool)
            flag_shape = (B, Kr, 1)
        step = w.step_count.reshape(B, 1).copy() if Kr == 1 else np.repeat(w.step_count.reshape(B, 1, 1), Kr, axis=1)
        done = w.robot_done.all(-1, keepdims=True)
        truncated = done & w.timeout.any(-1, keepdims=True)
        nxt = self._next_arrays() if self.expose_next_state else {}
        return {
            K.ROBOT_STATE: rs,
            K.OBS_POS: pos,
            K.OBS_VEL: vel,
            K.OBS_RADIUS: np.full(pos.shape[:-1], self._radius, dtype=f32),
            K.OBS_MASK: mask,
            K.STEP_COUNT: step,
            # int64 * a Python float is float32 arithmetic in torch: the same here.
            K.EPISODE_TIME: step.astype(f32) * f32(self.dt),
            K.D_MIN: w.d_min.astype(f32).reshape(flag_shape),
            K.SUCCESS: w.success.reshape(flag_shape).copy(),
            K.COLLISION: w.collision.reshape(flag_shape).copy(),
            K.TIMEOUT: w.timeout.reshape(flag_shape).copy(),
            K.TRUE_POS: pos.copy(),
            K.TRUE_VEL: vel.copy(),
            K.TRUE_PREV_POS: prev_pos,
            K.TRUE_PREV_VEL: prev_vel,
            K.DONE: done,
            K.TERMINATED: done & ~truncated,
            K.TRUNCATED: truncated,
            **nxt,
        }

    # ------------------------------------------------- privileged next state
    def _fill_next(self) -> None:
        """Take the next ORCA step of the stale rows (those with an active robot; the others stay)."""
        nx, w = self._next, self._w
        stale = nx["stale"]
        if not stale.any():
            return
        nx["pos"][stale] = w.obs_pos[stale]
        nx["vel"][stale] = w.obs_vel[stale]
        rows = np.flatnonzero(stale & (~w.robot_done).any(-1)).tolist()
        if rows and self.M:
            pref = torch.from_numpy(_preferred_velocity(w.obs_pos, w.obs_goal))
            self._orca.step(rows, pref, None, None, nx["pos"], nx["vel"])
        stale[:] = False

    def _next_arrays(self) -> dict[str, np.ndarray]:
        """``TRUE_NEXT_POS`` / ``TRUE_NEXT_VEL`` (float32 copies) of the next ORCA step."""
        self._fill_next()
        return {K.TRUE_NEXT_POS: self._next["pos"].astype(np.float32),
                K.TRUE_NEXT_VEL: self._next["vel"].astype(np.float32)}

    def _take_next(self) -> tuple[np.ndarray, np.ndarray]:
        """The obstacles' new positions / velocities for ``_advance`` (copies); every row is stale afterwards."""
        self._fill_next()
        nx = self._next
        nx["stale"][:] = True
        return nx["pos"].copy(), nx["vel"].copy()

    def _observation(self) -> TensorDictBase:
        return self._to_tensordict(self._observation_arrays())

    def _to_tensordict(self, arrays: dict[str, np.ndarray]) -> TensorDictBase:
        data = {k: torch.from_numpy(v) for k, v in arrays.items()}
        if not self._on_cpu:
            data = {k: v.to(self.device) for k, v in data.items()}
        # Shapes and dtypes are the specs' by construction: skip TensorDict's per-entry checks
        # (TorchRL's own GymLikeEnv builds its step output the same way).
        return TensorDict._new_unsafe(data, batch_size=self.batch_size, device=self.device)

    # ------------------------------------------------------------------ helpers
    @property
    def num_obstacles(self) -> torch.Tensor:
        """Real obstacle count per row ``[B]``."""
        w = self._w
        return torch.from_numpy(w.obs_mask.sum(-1))

    def true_state(self) -> dict[str, torch.Tensor]:
        """A copy of the world state (float64): for rendering and tests."""
        w = self._w
        return {
            "robot_pos": torch.from_numpy(w.robot_pos.copy()),
            "robot_vel": torch.from_numpy(w.robot_vel.copy()),
            "robot_goal": torch.from_numpy(w.robot_goal.copy()),
            "obstacle_pos": torch.from_numpy(w.obs_pos.copy()),
            "obstacle_vel": torch.from_numpy(w.obs_vel.copy()),
            "obstacle_goal": torch.from_numpy(w.obs_goal.copy()),
            "obstacle_mask": torch.from_numpy(w.obs_mask.copy()),
            "step_count": torch.from_numpy(w.step_count.copy()),
        }


class _World:
    """The world state of every row (numpy; see ``CrowdNavEnv._alloc_state``)."""

    __slots__ = (
        "robot_pos", "robot_vel", "robot_goal", "robot_prev_pos", "robot_prev_vel",
        "obs_pos", "obs_vel", "obs_goal", "obs_prev_pos", "obs_prev_vel", "obs_mask",
        "step_count", "robot_done", "success", "collision", "timeout", "d_min",
    )


def _norm(x: np.ndarray) -> np.ndarray:
    """``torch.linalg.vector_norm(x, dim=-1)`` of a float64 array (its rounding, not numpy's)."""
    return torch.linalg.vector_norm(torch.from_numpy(x), dim=-1).numpy()


def _preferred_velocity(pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """:func:`.orca.preferred_velocity` on float64 arrays, the same arithmetic."""
    d = goal - pos
    n = _norm(d)[..., None]
    return np.where(n > 1.0, d / np.maximum(n, 1e-12), d)


def _step_reward(reached: np.ndarray, collided: np.ndarray, d_min: np.ndarray, dt: float, cfg: RewardConfig) -> np.ndarray:
    """:func:`torchrl_daecrit.reward.step_reward` on arrays (float32 out), the same arithmetic.

    Only the forms written out here are computed in numpy; any other goes through the torch function.
    """
    if cfg.form == "paper":
        discomfort = -0.1 + cfg.discomfort_factor * d_min
    elif cfg.form == "crowdnav":
        discomfort = (d_min - cfg.discomfort_dist) * cfg.discomfort_factor * dt
    else:
        t = torch.from_numpy
        return step_reward(t(reached), t(collided), t(d_min), dt, cfg).numpy()
    in_danger = (d_min >= 0) & (d_min < cfg.discomfort_dist)
    r = np.where(in_danger, discomfort, 0.0)
    r = np.where(reached, cfg.success, r)
    r = np.where(collided, cfg.collision, r)
    return r.astype(np.float32)


def step_gaps(w, vel: np.ndarray, dt: float, r_sum: float) -> tuple[np.ndarray, np.ndarray | None]:
    """The env's collision rule for one step: closest gaps (distance minus ``r_sum``) over the step.

    ``w`` is the env's world state (robots' and obstacles' current positions, obstacles' current
    velocities and mask), ``vel [B, K, 2]`` the robots' commanded velocities. Returns the gap to the
    nearest real obstacle ``[B, K]`` (inf without one) and, with ``K > 1`` robots, the robot-robot
    gaps ``[B, K(self), K(other)]`` (inf on the diagonal), else ``None``.
    """
    B, Kr = vel.shape[:2]
    if w.obs_pos.shape[1]:
        rel_pos = w.obs_pos[:, None] - w.robot_pos[:, :, None]  # [B, K, M, 2]
        rel_vel = w.obs_vel[:, None] - vel[:, :, None]
        d = _min_distance_over_step(rel_pos, rel_vel, dt) - r_sum
        d_obs = np.where(w.obs_mask[:, None], d, math.inf).min(-1)
    else:
        d_obs = np.full((B, Kr), math.inf)
    if Kr == 1:
        return d_obs, None
    rr_pos = w.robot_pos[:, None] - w.robot_pos[:, :, None]  # [B, K(self), K(other), 2]
    rr_vel = vel[:, None] - vel[:, :, None]
    drr = _min_distance_over_step(rr_pos, rr_vel, dt) - r_sum
    drr[:, np.arange(Kr), np.arange(Kr)] = math.inf
    return d_obs, drr


def _min_distance_over_step(rel_pos: np.ndarray, rel_vel: np.ndarray, dt: float) -> np.ndarray:
    """:func:`torchrl_daecrit.geometry.min_distance_over_step` on float64 arrays, the same arithmetic."""
    seg = rel_vel * dt
    seg_len2 = (seg * seg).sum(-1)
    u = -(rel_pos * seg).sum(-1) / np.maximum(seg_len2, 1e-12)
    u = np.where(seg_len2 > 0, np.minimum(np.maximum(u, 0.0), 1.0), 0.0)  # torch's clamp(0, 1)
    return _norm(rel_pos + u[..., None] * seg)
